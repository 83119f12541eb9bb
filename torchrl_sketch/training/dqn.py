"""Double-DQN training of the sketching agent with TorchRL (paper section 4.2, Table 2).

The loop reads top to bottom like TorchRL's ``sota-implementations/dqn``: build the batched
environment and the pre-trained Q-network, wrap it with epsilon-greedy exploration, collect with a
TorchRL ``Collector``, store transitions in a ``TensorDictReplayBuffer``, and for every collected
batch run ``updates_per_batch`` steps of ``DQNLoss(double_dqn=True)`` with a ``HardUpdate`` target
network. Checkpoints are atomic and carry everything needed to resume with the same step count.
"""

from __future__ import annotations

import time
from pathlib import Path

import torch
import tqdm
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer
from torchrl.modules import EGreedyModule
from torchrl.objectives import DQNLoss, HardUpdate

from torchrl_sketch.envs import SketchEnv
from torchrl_sketch.config import to_container
from torchrl_sketch.models import agent_state, load_agent, load_classifier_reward, make_qnetwork, make_qvalue_actor
from torchrl_sketch.runs import load_checkpoint, save_checkpoint
from torchrl_sketch.training.common import make_logger, training_references


def make_env(cfg: DictConfig, references, theta, device: torch.device, seed: int) -> SketchEnv:
    """The batched training environment of ``conf/env``: Double-DQN's pixel and Theta reward phases."""
    return instantiate(cfg.env, references=references, theta=theta, batch_size=cfg.collector.num_envs, device=device, seed=seed)


class _EnvFactory:
    """Picklable constructor, so TorchRL's multi-process collectors can build the env in each worker.

    Worker processes run their environment with one torch thread (the collector's default).
    """

    def __init__(self, cfg: DictConfig, references, categories: list[str], classifier_path: Path, seed: int):
        self.cfg, self.references, self.categories = cfg, references, categories
        self.classifier_path, self.seed = classifier_path, seed

    def __call__(self) -> SketchEnv:
        device = torch.device(self.cfg.device)
        theta = load_classifier_reward(self.classifier_path, env_categories=self.categories, device=device)
        return make_env(self.cfg, self.references, theta, device, self.seed)


def run_dqn(cfg: DictConfig, run_dir: Path, pretrained: Path | None, classifier_path: Path) -> Path:
    """Train with Double-DQN from ``pretrained`` and return the final checkpoint's path."""
    device = torch.device(cfg.device)
    checkpoint_path = run_dir / "checkpoints" / "dqn_last.pt"
    references, categories, _ = training_references(cfg)

    # ---- model: the pre-trained Q-network, then epsilon-greedy exploration around it
    actor = (load_agent(pretrained, device, bf16=cfg.dqn.bf16).train() if pretrained is not None
             else make_qvalue_actor(make_qnetwork(cfg.model, cfg.env), device=device, bf16=cfg.dqn.bf16))
    make_env_fn = _EnvFactory(cfg, references, categories, classifier_path, cfg.seed)
    env = make_env_fn()
    exploration = EGreedyModule(env.action_spec, eps_init=cfg.dqn.epsilon, eps_end=cfg.dqn.epsilon, annealing_num_steps=1)
    policy = TensorDictSequential(actor, exploration)

    # ---- loss, target network and optimiser
    loss_module = DQNLoss(actor, loss_function=cfg.dqn.loss_function, delay_value=True, double_dqn=True,
                          action_space=env.action_spec)
    loss_module.make_value_estimator(gamma=cfg.dqn.gamma)
    target_updater = HardUpdate(loss_module, value_network_update_interval=cfg.dqn.target_update)
    # The fused kernel updates every parameter tensor in one pass (several times faster on CPU).
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr, fused=True)

    # ---- replay buffer (compact observations: a transition is a few kB)
    sampler = PrioritizedSampler(cfg.dqn.buffer_size, alpha=0.6, beta=0.4) if cfg.dqn.prioritized else None
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.dqn.buffer_size, device=device),
        sampler=sampler,
        batch_size=cfg.dqn.batch_size,
        priority_key="td_error",
    )

    # ---- resume
    frames, updates = 0, 0
    if cfg.resume and checkpoint_path.is_file():
        state = load_checkpoint(checkpoint_path, device)
        loss_module.load_state_dict(state["loss"])
        optimizer.load_state_dict(state["optimizer"])
        buffer.load_state_dict(state["buffer"])
        target_updater.counter = state["target_counter"]
        frames, updates = state["frames"], state["updates"]
        torch.set_rng_state(state["rng"])
        print(f"resumed {checkpoint_path} at {frames} frames, {updates} updates")

    remaining = cfg.dqn.max_total_strokes - frames
    if remaining <= 0:
        return checkpoint_path
    workers = cfg.collector.num_workers
    collector = Collector(
        create_env_fn=make_env_fn if workers else env,
        policy=policy,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=remaining - remaining % cfg.collector.frames_per_batch,
        init_random_frames=max(cfg.collector.init_random_frames - frames, 0),
        num_collectors=workers or None,
        backend_options={"num_threads": cfg.threads} if workers else None,
        device=device,
    )
    collector.set_seed(cfg.seed + frames)

    logger = make_logger(cfg, run_dir, "dqn")
    progress = tqdm.tqdm(total=cfg.dqn.max_total_strokes, initial=frames, desc="double-dqn", unit="stroke")
    last_checkpoint, start, start_frames = updates, time.perf_counter(), frames
    for batch_index, data in enumerate(collector):
        data = data.reshape(-1)
        frames += data.numel()
        buffer.extend(data)
        progress.update(data.numel())

        losses = []
        for _ in range(cfg.dqn.updates_per_batch):
            sample = buffer.sample().to(device)
            loss = loss_module(sample)["loss"]
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            target_updater.step()
            if cfg.dqn.prioritized:
                buffer.update_tensordict_priority(sample)
            losses.append(loss.detach())
            updates += 1
        collector.update_policy_weights_()

        if batch_index % cfg.logger.log_interval == 0 and logger is not None:
            episode_end = data["next", "done"].squeeze(-1)
            metrics = {
                "train/loss": torch.stack(losses).mean().item(),
                "train/reward": data["next", "reward"].mean().item(),
                "train/q_value": data["chosen_action_value"].mean().item() if "chosen_action_value" in data.keys() else 0.0,
                "time/strokes_per_s": (frames - start_frames) / (time.perf_counter() - start),
                "time/updates": updates,
            }
            if episode_end.any():
                metrics["train/final_similarity"] = data["next", "similarity"][episode_end].mean().item()
            logger.log_metrics(metrics, step=frames)
        if updates - last_checkpoint >= cfg.dqn.checkpoint_interval:
            _save(checkpoint_path, actor, loss_module, optimizer, buffer, target_updater, frames, updates, categories, cfg)
            last_checkpoint = updates
    collector.shutdown()
    progress.close()
    _save(checkpoint_path, actor, loss_module, optimizer, buffer, target_updater, frames, updates, categories, cfg)
    return checkpoint_path


def _save(path, actor, loss_module, optimizer, buffer, target_updater, frames, updates, categories, cfg) -> None:
    save_checkpoint(path, {
        **agent_state(actor),
        "loss": loss_module.state_dict(),
        "optimizer": optimizer.state_dict(),
        "buffer": buffer.state_dict(),
        "target_counter": target_updater.counter,
        "frames": frames,
        "updates": updates,
        "rng": torch.get_rng_state(),
        "categories": categories,
        "config": to_container(cfg),
    })
