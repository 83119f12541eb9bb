"""Greedy episodes on a fixed list of references, recorded move by move.

All references of an evaluation run side by side in one batched :class:`SketchEnv` (environment
``i`` redraws reference ``i``), one full episode each. Besides the rewards and the final canvases,
every step's pen position and pen state are kept, giving each sketch its waypoints in the format
of :func:`torchrl_sketch.canvas.trace_waypoints`: row 0 is the start, row ``k`` the pen position
after step ``k`` with whether that step drew. That is what the figures plot and the robot executes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import step_mdp

from torchrl_sketch import canvas
from torchrl_sketch.envs import episode_metrics
from torchrl_sketch.envs.sketch_env import SketchEnv


@dataclass
class Episodes:
    """One finished episode per reference: ``B`` references, ``T`` steps, ``M x M`` canvases."""

    waypoints: torch.Tensor
    """int64 ``[B, T + 1, 3]``: ``(x, y, pen_down)``, row 0 the start (pen up)."""
    canvas: torch.Tensor
    """uint8 ``[B, M, M]``: the final canvases."""
    reference: torch.Tensor
    """uint8 ``[B, M, M]``: the reference each environment redrew."""
    rewards: torch.Tensor
    """float32 ``[B, T]``: the reward of every step."""
    similarity_trace: torch.Tensor
    """float32 ``[B, T]``: the canvas's similarity after every step."""
    pixel_strokes: int
    """Steps rewarded by pixel similarity; the later ones by the classifier (``Theta``)."""

    @property
    def similarity(self) -> torch.Tensor:
        """Blank-normalised similarity of the final canvases, ``[B]``."""
        return canvas.similarity(self.canvas, self.reference)

    @property
    def pen_up_loop(self) -> torch.Tensor:
        """Whether each episode ends in a pen-up loop with ink left, ``[B]`` (:mod:`~torchrl_sketch.envs.episode_metrics`)."""
        return episode_metrics.pen_up_loop(self.waypoints, self.canvas, self.reference)

    @property
    def unfinished(self) -> torch.Tensor:
        """Whether each episode ends with reference ink left undrawn, ``[B]`` (:mod:`~torchrl_sketch.envs.episode_metrics`)."""
        return episode_metrics.unfinished(self.canvas, self.reference)

    @property
    def moves_to_completion(self) -> torch.Tensor:
        """The first move after which each episode's similarity never rises, ``[B]``."""
        return episode_metrics.moves_to_completion(self.similarity_trace)

    @property
    def mse_similarity(self) -> torch.Tensor:
        """``1 - MSE`` of the final canvases, ``[B]``."""
        return canvas.mse_similarity(self.canvas, self.reference)

    @property
    def blank_mse_similarity(self) -> torch.Tensor:
        """``1 - MSE`` an empty canvas scores against each reference, ``[B]``."""
        return canvas.mse_similarity(torch.zeros_like(self.reference), self.reference)

    @property
    def total_reward(self) -> torch.Tensor:
        """Summed episode reward, ``[B]`` (the paper's "DQN Rew.")."""
        return self.rewards.sum(-1)

    @property
    def pixel_reward(self) -> torch.Tensor:
        """Reward of the pixel phase (Eq. 5), ``[B]``."""
        return self.rewards[:, : self.pixel_strokes].sum(-1)

    @property
    def theta_reward(self) -> torch.Tensor:
        """Reward of the classifier phase (Eq. 4, ``Theta``), ``[B]``."""
        return self.rewards[:, self.pixel_strokes :].sum(-1)


@torch.no_grad()
def run_episodes(env: SketchEnv, policy: TensorDictModuleBase) -> Episodes:
    """Run one episode per reference of ``env`` (``env.batch_size == len(env.references)``).

    ``policy`` reads the observation and writes ``"action"``; a ``QValueActor`` acts greedily
    (argmax Q). The episodes last ``env.total_strokes`` steps.
    """
    num_envs = env.batch_size[0]
    if num_envs != len(env.references):
        raise ValueError(
            f"run_episodes redraws every reference once: the env needs batch_size {len(env.references)} "
            f"(one per reference), got {num_envs}"
        )
    index = torch.arange(num_envs, device=env.device)
    td: TensorDictBase = env.reset(TensorDict({"reference_index": index}, batch_size=env.batch_size,
                                              device=env.device))
    positions, pen_states, rewards, similarities = [td["pen"]], [], [], []
    for _ in range(env.total_strokes):
        td = env.step(policy(td))
        positions.append(td["next", "pen"])
        pen_states.append(td["action"].reshape(num_envs) >= canvas.NUM_MOVES)
        rewards.append(td["next", "reward"].reshape(num_envs))
        similarities.append(td["next", "similarity"].reshape(num_envs))
        td = step_mdp(td, exclude_action=True)
    start_pen = torch.zeros(num_envs, dtype=torch.bool, device=env.device)
    pen_column = torch.stack([start_pen, *pen_states], dim=1).unsqueeze(-1).to(torch.int64)
    waypoints = torch.cat([torch.stack(positions, dim=1), pen_column], dim=-1)
    return Episodes(
        waypoints=waypoints.cpu(),
        canvas=canvas.unpack_canvas(td["canvas"], env.canvas_size).cpu(),
        reference=canvas.unpack_canvas(env.references["reference"], env.canvas_size).cpu(),
        rewards=torch.stack(rewards, dim=1).float().cpu(),
        similarity_trace=torch.stack(similarities, dim=1).float().cpu(),
        pixel_strokes=env.pixel_strokes,
    )
