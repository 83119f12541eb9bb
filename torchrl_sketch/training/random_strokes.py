"""Random-stroke references for supervised pre-training (Section 4.2 of the paper).

A random reference is the canvas left by ``n`` random agent moves ("strokes", one environment step
each, as in Zhou et al. 2018), ``n`` uniform in ``1..max_strokes``. The moves are drawn with the
environment's own dynamics: a :class:`~torchrl_sketch.envs.SketchEnv` on blank references steps the
sampled actions, so the reference is exactly what the agent would have drawn. The supervised
samples are the observations of replaying those actions from a blank canvas towards that reference,
each labelled with the action taken there. The dynamics do not depend on the reference, so the
replay is read off the same pass: its canvases, pen positions and pen states are the ones recorded
while drawing, paired with the final canvas as reference.

What the moves look like (:class:`StrokeStyle`): pen-down moves keep their direction for a while
(straight runs, turning with ``turn_probability``) and prefer long moves (weight ``length ** bias``),
so the references look like line drawings rather than noise; with ``lift_probability`` the pen lifts
and jumps to a uniform random point, the jump cut into reachable pen-up moves exactly as
:func:`torchrl_sketch.canvas.split_segment` cuts it. Pen-down moves that would leave the canvas are
mirrored back inside, so every label is the move the environment really made (no clamping).

Everything is batched over references; the only Python loop runs over the ``<= max_strokes`` steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from torchrl_sketch.canvas import CANVAS_MARGIN, CANVAS_SIZE, MAX_STEP, _round_half_up, encode_action, packed_size
from torchrl_sketch.envs import SketchEnv

SAMPLE_KEYS = ("canvas", "reference", "pen", "pen_down", "step_count", "action")
"""Keys of a supervised sample: the network's observation keys, the step index and the target action."""


@dataclass(frozen=True)
class StrokeStyle:
    """How random references look (values: ``pretrain.style`` in ``conf/pretrain/paper.yaml``)."""

    lift_probability: float
    """Chance, per pen-down move, to lift the pen and jump to a new random point."""
    turn_probability: float
    """Chance, per pen-down move, to draw a new direction instead of repeating the previous move."""
    long_move_bias: float
    """A new move ``(dx, dy)`` is drawn with weight ``max(|dx|, |dy|) ** long_move_bias``."""

    def __post_init__(self) -> None:
        for name in ("lift_probability", "turn_probability"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"StrokeStyle.{name} must lie in [0, 1], got {value}")
        if self.long_move_bias < 0:
            raise ValueError(f"StrokeStyle.long_move_bias must be >= 0, got {self.long_move_bias}")


def _move_weights(long_move_bias: float, max_step: int) -> tuple[torch.Tensor, torch.Tensor]:
    """All non-zero moves ``[K, 2]`` and their sampling weights ``[K]``."""
    steps = torch.arange(-max_step, max_step + 1)
    dy, dx = torch.meshgrid(steps, steps, indexing="ij")
    moves = torch.stack([dx.flatten(), dy.flatten()], dim=1)
    length = moves.abs().amax(dim=1)
    moves = moves[length > 0]
    return moves, length[length > 0].double().pow(long_move_bias)


def draw_random_references(
    num_references: int,
    generator: torch.Generator,
    max_strokes: int,
    style: StrokeStyle,
    canvas_size: int = CANVAS_SIZE,
    device: torch.device | str = "cpu",
) -> TensorDict:
    """Draw ``num_references`` random references with the environment, all at once.

    Returns a TensorDict with batch ``[B]``: ``"reference"`` uint8 [B, packed] (the final canvas),
    ``"start"`` int64 [B, 2], ``"category"`` int64 [B] (0: no category), ``"num_strokes"`` int64 [B],
    ``"actions"`` int64 [B, T] (``T = max(num_strokes)``; entries past ``num_strokes`` are unused)
    and ``"trajectory"`` [B, T] holding the observation before each action (``"canvas"``, ``"pen"``,
    ``"pen_down"``, ``"step_count"``). ``build_references``-style keys, so the result can be handed to
    a :class:`SketchEnv` directly.
    """
    if num_references < 1 or max_strokes < 1:
        raise ValueError(f"need num_references >= 1 and max_strokes >= 1, got {num_references}, {max_strokes}")
    cpu = torch.device("cpu")
    num_strokes = torch.randint(1, max_strokes + 1, (num_references,), generator=generator)
    horizon = int(num_strokes.max())
    low, high = CANVAS_MARGIN, canvas_size - 1 - CANVAS_MARGIN
    blank = TensorDict(
        reference=torch.zeros(num_references, packed_size(canvas_size), dtype=torch.uint8),
        start=torch.randint(low, high + 1, (num_references, 2), generator=generator),
        category=torch.zeros(num_references, dtype=torch.int64),
        batch_size=[num_references],
    )
    env = SketchEnv(
        blank.to(device),
        batch_size=num_references,
        device=device,
        pixel_strokes=horizon,
        total_strokes=horizon,
        seed=int(torch.randint(0, 2**31 - 1, (), generator=generator)),
    )
    observation = env.reset()
    start = observation["pen"].to(cpu)
    position = start

    moves, weights = _move_weights(style.long_move_bias, MAX_STEP)
    last_move = torch.zeros(num_references, 2, dtype=torch.int64)
    jumping = torch.zeros(num_references, dtype=torch.bool)
    jump_origin = torch.zeros(num_references, 2, dtype=torch.int64)
    jump_delta = torch.zeros(num_references, 2, dtype=torch.int64)
    jump_length = torch.ones(num_references, dtype=torch.int64)
    jump_index = torch.zeros(num_references, dtype=torch.int64)

    actions, trajectory = [], []
    for step in range(horizon):
        trajectory.append(observation.select("canvas", "pen", "pen_down", "step_count").to(cpu))
        lift = (~jumping) & (torch.rand(num_references, generator=generator) < style.lift_probability)
        if step == 0:
            lift.zero_()
        target = torch.randint(low, high + 1, (num_references, 2), generator=generator)
        jump_origin = torch.where(lift[:, None], position, jump_origin)
        jump_delta = torch.where(lift[:, None], target - position, jump_delta)
        jump_length = torch.where(lift, (jump_delta.abs().amax(1) + MAX_STEP - 1).div(MAX_STEP, rounding_mode="floor").clamp_min(1), jump_length)
        jump_index = torch.where(lift, 0, jump_index)
        jumping = jumping | lift

        jump_index = jump_index + jumping.long()
        jump_point = jump_origin + _round_half_up(jump_delta * jump_index[:, None], jump_length[:, None])
        jump_move = jump_point - position

        turn = (torch.rand(num_references, generator=generator) < style.turn_probability) | (last_move == 0).all(1)
        fresh = moves[torch.multinomial(weights, num_references, replacement=True, generator=generator)]
        draw_move = torch.where(turn[:, None], fresh, last_move)
        outside = (position + draw_move < 0) | (position + draw_move > canvas_size - 1)
        draw_move = torch.where(outside, -draw_move, draw_move)
        last_move = torch.where(jumping[:, None], last_move, draw_move)

        move = torch.where(jumping[:, None], jump_move, draw_move)
        pen_down = (~jumping).long()
        jumping = jumping & (jump_index < jump_length)
        action = encode_action(move[:, 0], move[:, 1], pen_down)
        actions.append(action)

        observation["action"] = action.to(device)
        observation = step_mdp(env.step(observation), keep_other=False)
        position = position + move

    trajectory = torch.stack(trajectory, dim=1)
    final_canvas = torch.stack([*trajectory["canvas"].unbind(1), observation["canvas"].to(cpu)], dim=1)
    reference = final_canvas[torch.arange(num_references), num_strokes]
    return TensorDict(
        reference=reference,
        start=start,
        category=torch.zeros(num_references, dtype=torch.int64),
        num_strokes=num_strokes,
        actions=torch.stack(actions, dim=1),
        trajectory=trajectory,
        batch_size=[num_references],
    ).to(device)


def supervised_samples(references: TensorDict) -> TensorDict:
    """Flatten :func:`draw_random_references` into ``(observation, target action)`` samples.

    Returns batch ``[S]`` (``S = sum(num_strokes)``) with :data:`SAMPLE_KEYS`: sample ``k`` of a
    reference is the observation after replaying its first ``k`` actions from a blank canvas, and
    its ``"action"`` is the ``k``-th action.
    """
    horizon = references["actions"].shape[1]
    steps = torch.arange(horizon, device=references.device)
    keep = steps[None, :] < references["num_strokes"][:, None]
    trajectory = references["trajectory"]
    return TensorDict(
        canvas=trajectory["canvas"][keep],
        reference=references["reference"][:, None].expand(-1, horizon, -1)[keep],
        pen=trajectory["pen"][keep],
        pen_down=trajectory["pen_down"][keep],
        step_count=trajectory["step_count"][keep],
        action=references["actions"][keep],
        batch_size=[int(keep.sum())],
    )


def random_stroke_samples(
    num_references: int,
    generator: torch.Generator,
    max_strokes: int,
    style: StrokeStyle,
    device: torch.device | str = "cpu",
) -> TensorDict:
    """Supervised samples of ``num_references`` fresh random references (about ``max_strokes / 2`` each)."""
    return supervised_samples(draw_random_references(num_references, generator, max_strokes, style, device=device))
