"""A CleanRL-style DQN on the native vector env: ``python docs/cleanrl_dqn_vector.py [--num-envs 64] ...``

One file, top to bottom: arguments, environment, Q-network, replay buffer, then the loop. The only
part that is particular to this environment is ``gymnasium.make_vec("torchrl_sketch/Sketch-v0", ...)``,
which returns one batched environment of ``num_envs`` pens, and its next-step autoreset: the step
after an episode's last one starts new episodes, so that transition is not stored.
This is a starting point, not the paper's agent (``python -m torchrl_sketch.train`` trains that).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

import torchrl_sketch

gym.register_envs(torchrl_sketch)


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--seed", type=int, default=0, help="seed of the environment, the network and exploration")
    p.add_argument("--num-envs", type=int, default=64, help="pens stepped together by one vector env")
    p.add_argument("--total-steps", type=int, default=200_000, help="environment steps over all pens")
    p.add_argument("--total-strokes", type=int, default=50, help="episode length")
    p.add_argument("--drawings", type=int, default=3000, help="reference sketches (the paper's training set size)")
    p.add_argument("--buffer-size", type=int, default=50_000, help="replay buffer capacity in transitions")
    p.add_argument("--learning-rate", type=float, default=1e-4, help="Adam learning rate")
    p.add_argument("--gamma", type=float, default=0.9, help="discount factor")
    p.add_argument("--batch-size", type=int, default=128, help="transitions per gradient step")
    p.add_argument("--epsilon", type=float, default=0.1, help="exploration rate after the warm-up")
    p.add_argument("--learning-starts", type=int, default=5_000, help="random steps before learning")
    p.add_argument("--train-frequency", type=int, default=1, help="vector steps between gradient steps")
    p.add_argument("--target-update", type=int, default=1_000, help="gradient steps between target network copies")
    return p.parse_args()


class QNetwork(nn.Module):
    """Q-values of the 242 moves from the canvas, the reference and a map with a 1 at the pen."""

    def __init__(self, canvas_size: int, num_actions: int):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(3, 16, 5, stride=2), nn.ReLU(), nn.Conv2d(16, 32, 5, stride=2), nn.ReLU(), nn.Flatten()
        )
        features = self.conv(torch.zeros(1, 3, canvas_size, canvas_size)).shape[1]
        self.head = nn.Sequential(nn.Linear(features, 256), nn.ReLU(), nn.Linear(256, num_actions))

    def forward(self, images: torch.Tensor, pen: torch.Tensor) -> torch.Tensor:
        pen_map = torch.zeros_like(images[:, :1])
        pen_map[torch.arange(len(pen)), 0, pen[:, 1], pen[:, 0]] = 1.0
        return self.head(self.conv(torch.cat([images, pen_map], 1)))


def to_tensors(observation: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    images = np.stack([observation["canvas"], observation["reference"]], 1)
    return torch.from_numpy(images).float(), torch.from_numpy(observation["pen"])


class ReplayBuffer:
    """Transitions in NumPy arrays; images stored bit-packed (8 pixels a byte)."""

    def __init__(self, capacity: int, canvas_size: int):
        self.capacity, self.size, self.position, self.canvas_size = capacity, 0, 0, canvas_size
        packed = (2, canvas_size, (canvas_size + 7) // 8)
        self.images, self.next_images = np.zeros((capacity, *packed), np.uint8), np.zeros((capacity, *packed), np.uint8)
        self.pen, self.next_pen = np.zeros((capacity, 2), np.int64), np.zeros((capacity, 2), np.int64)
        self.actions, self.rewards = np.zeros(capacity, np.int64), np.zeros(capacity, np.float32)
        self.dones = np.zeros(capacity, np.float32)

    def add(self, observation, next_observation, actions, rewards, dones) -> None:
        rows = (self.position + np.arange(len(actions))) % self.capacity
        self.images[rows] = np.packbits(np.stack([observation["canvas"], observation["reference"]], 1), axis=-1)
        self.next_images[rows] = np.packbits(np.stack([next_observation["canvas"], next_observation["reference"]], 1), axis=-1)
        self.pen[rows], self.next_pen[rows] = observation["pen"], next_observation["pen"]
        self.actions[rows], self.rewards[rows], self.dones[rows] = actions, rewards, dones
        self.position = (self.position + len(actions)) % self.capacity
        self.size = min(self.size + len(actions), self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator):
        rows = rng.integers(0, self.size, batch_size)
        unpack = lambda packed: torch.from_numpy(np.unpackbits(packed[rows], axis=-1, count=self.canvas_size)).float()
        return (unpack(self.images), torch.from_numpy(self.pen[rows]), torch.from_numpy(self.actions[rows]),
                torch.from_numpy(self.rewards[rows]), unpack(self.next_images), torch.from_numpy(self.next_pen[rows]),
                torch.from_numpy(self.dones[rows]))


def main() -> None:
    args = parse_args()
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)

    envs = gym.make_vec(torchrl_sketch.GYM_ID, num_envs=args.num_envs, total_strokes=args.total_strokes,
                        train_size=args.drawings)
    canvas_size = envs.single_observation_space["canvas"].shape[0]
    num_actions = envs.single_action_space.n
    q_network, target_network = QNetwork(canvas_size, num_actions), QNetwork(canvas_size, num_actions)
    target_network.load_state_dict(q_network.state_dict())
    optimizer = torch.optim.Adam(q_network.parameters(), lr=args.learning_rate)
    buffer = ReplayBuffer(args.buffer_size, canvas_size)

    observation, _ = envs.reset(seed=args.seed)
    autoreset = np.zeros(args.num_envs, dtype=bool)
    episode_return = np.zeros(args.num_envs)
    finished_returns, finished_similarity, gradient_steps, loss = [], [], 0, torch.tensor(0.0)
    start = time.time()
    for vector_step in range(args.total_steps // args.num_envs):
        steps = vector_step * args.num_envs
        if steps < args.learning_starts or rng.random() < args.epsilon:
            actions = envs.action_space.sample()
        else:
            with torch.no_grad():
                actions = q_network(*to_tensors(observation)).argmax(1).numpy()
        next_observation, rewards, terminations, truncations, infos = envs.step(actions)

        keep = ~autoreset  # next-step autoreset: a step that started new episodes is no transition
        if keep.any():
            buffer.add({k: v[keep] for k, v in observation.items()}, {k: v[keep] for k, v in next_observation.items()},
                       actions[keep], rewards[keep], terminations[keep])
        episode_return += rewards
        ended = terminations | truncations
        if ended.any():
            finished_returns.extend(episode_return[ended].tolist())
            finished_similarity.extend(infos["similarity"][ended].tolist())
            episode_return[ended] = 0.0
        autoreset, observation = ended, next_observation

        if steps >= args.learning_starts and vector_step % args.train_frequency == 0:
            images, pen, action, reward, next_images, next_pen, done = buffer.sample(args.batch_size, rng)
            with torch.no_grad():
                target = reward + args.gamma * target_network(next_images, next_pen).max(1).values * (1 - done)
            q_value = q_network(images, pen).gather(1, action.unsqueeze(1)).squeeze(1)
            loss = F.mse_loss(q_value, target)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            gradient_steps += 1
            if gradient_steps % args.target_update == 0:
                target_network.load_state_dict(q_network.state_dict())

        if ended.any():
            print(f"episodes {len(finished_returns)}  steps {steps + args.num_envs}  "
                  f"return {np.mean(finished_returns[-args.num_envs:]):.2f}  "
                  f"similarity {np.mean(finished_similarity[-args.num_envs:]):.3f}  "
                  f"loss {loss.item():.4f}  SPS {int((steps + args.num_envs) / (time.time() - start))}")
    envs.close()


if __name__ == "__main__":
    main()
