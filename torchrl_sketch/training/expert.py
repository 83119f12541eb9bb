"""A scripted expert that retraces each reference's own strokes with the environment's 242 actions.

The plan of a reference is computed once, when references are built
(:func:`with_expert_actions` adds ``"expert_actions"`` int64 ``[K, total_strokes]``). A
:class:`~torchrl_sketch.envs.SketchEnv` created with ``carry_keys=("expert_actions",)`` copies the
chosen reference's plan into every observation, so the policy (:func:`expert_policy`) stays
stateless: it reads the plan and ``"step_count"`` and works with partial resets, collectors and
replay buffers unchanged.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule

from torchrl_sketch import canvas
from torchrl_sketch.envs.sketch_env import SketchEnv

EXPERT_KEY = "expert_actions"
PEN_UP_STAY = SketchEnv.PEN_UP_STAY


def expert_plan(strokes: Sequence[np.ndarray], total_strokes: int) -> np.ndarray:
    """Actions int64 ``[total_strokes]`` that retrace integer canvas strokes from their first point.

    The plan follows :func:`torchrl_sketch.canvas.trace_waypoints`; once it ends the pen stays up in
    place, and a plan longer than the budget is cut at ``total_strokes``.
    """
    actions = canvas.waypoints_to_actions(canvas.trace_waypoints(strokes))[:total_strokes]
    plan = np.full(total_strokes, PEN_UP_STAY, dtype=np.int64)
    plan[: len(actions)] = actions
    return plan


def expert_actions(
    drawings: Sequence, total_strokes: int, canvas_size: int = canvas.CANVAS_SIZE
) -> torch.Tensor:
    """Plans int64 ``[K, total_strokes]`` of ``K`` drawings.

    Each item is either a :class:`torchrl_sketch.data.Drawing` (its float strokes are fitted to the
    canvas as the references are) or a list of integer canvas strokes ``[n, 2]``.
    """
    return torch.from_numpy(
        np.stack([expert_plan(_canvas_strokes(item, canvas_size), total_strokes) for item in drawings])
    )


def _canvas_strokes(item, canvas_size: int) -> Sequence[np.ndarray]:
    if hasattr(item, "strokes"):
        return canvas.fit_to_canvas(item.strokes, canvas_size)
    return item


def plan_length(strokes: Sequence[np.ndarray]) -> int:
    """Moves the expert needs to retrace all strokes (compare with the step budget)."""
    return len(canvas.trace_waypoints(strokes)) - 1


def with_expert_actions(
    references: TensorDictBase, drawings: Sequence, total_strokes: int, canvas_size: int = canvas.CANVAS_SIZE
) -> TensorDictBase:
    """``references`` with ``"expert_actions"`` added; ``drawings[i]`` must be reference ``i``'s drawing."""
    if len(drawings) != len(references):
        raise ValueError(f"got {len(drawings)} drawings for {len(references)} references")
    plans = expert_actions(drawings, total_strokes, canvas_size).to(references.device)
    return references.clone(False).set(EXPERT_KEY, plans)


class ExpertActor(torch.nn.Module):
    """Picks ``plan[step_count]`` per environment; the pen-up stay once the budget is spent."""

    def forward(self, plan: torch.Tensor, step_count: torch.Tensor) -> torch.Tensor:
        step = step_count.clamp(max=plan.shape[-1] - 1)
        action = plan.gather(-1, step).squeeze(-1)
        return torch.where(step_count.squeeze(-1) < plan.shape[-1], action, PEN_UP_STAY)


def expert_policy() -> TensorDictModule:
    """Policy for ``env.rollout`` reading ``"expert_actions"`` and ``"step_count"``, writing ``"action"``."""
    return TensorDictModule(ExpertActor(), in_keys=[EXPERT_KEY, "step_count"], out_keys=["action"])


@torch.no_grad()
def expert_samples(references: TensorDictBase, total_strokes: int) -> TensorDict:
    """Demonstrations: ``(observation, expert action)`` pairs of the expert retracing each reference.

    ``references`` must carry ``"expert_actions"``. Every reference is redrawn once, in one batched
    environment for ``total_strokes`` steps, including the pen-up stays once a plan has ended (the
    expert's answer to a finished sketch). The keys are those of the
    random-stroke samples (:data:`torchrl_sketch.training.random_strokes.SAMPLE_KEYS`), so both feed
    the same supervised pre-training.
    """
    from torchrl_sketch.training.random_strokes import SAMPLE_KEYS

    count = len(references)
    env = SketchEnv(references, batch_size=count, device=references.device, pixel_strokes=total_strokes,
                    total_strokes=total_strokes, carry_keys=(EXPERT_KEY,))
    start = env.reset(TensorDict(reference_index=torch.arange(count, device=env.device), batch_size=[count],
                                 device=env.device))
    rollout = env.rollout(total_strokes, expert_policy(), auto_reset=False, tensordict=start)
    return rollout.reshape(-1).select(*SAMPLE_KEYS)

