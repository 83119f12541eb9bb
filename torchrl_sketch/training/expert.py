"""The expert: a closed-loop policy that redraws a reference from any state, in the agent's 242 actions.

It knows each reference's strokes (the Quick, Draw! polylines fitted to the canvas) as a list of
*edges*: the patch-sized moves :func:`torchrl_sketch.canvas.densify_stroke` cuts them into, which are
exactly the moves that rasterised the reference. From any observation (canvas, pen, step count and
``reference_id``, the row of the reference bank) it acts by four rules:

1. **Draw** an edge that starts (or ends) under the pen and still has at least ``min_gain`` of its
   pixels missing from the canvas: the earliest such edge in drawing order, forwards before
   backwards, so on a blank canvas it retraces the human's own stroke order;
2. otherwise, when the pen is off every edge's end points (where a learner's moves leave it),
   **continue on the ink**: the pen-down move that inks the most missing reference pixels, at least
   ``min_gain``, and nothing off the reference;
3. otherwise **travel** with the pen up, one patch-sized move towards the nearest end point of an
   edge that still has ink missing (fewest moves, then shortest distance, then drawing order);
4. otherwise (nothing left) **stay** with the pen up.

So it continues a half-drawn canvas, redraws what a learner drew off the line, and lifts the pen
to reach a separate stroke when the ink around the pen is done. The open-loop tracer (replaying
:func:`expert_plan`, the strokes in file order) is kept as the plan it falls back on: for each
reference whose plan ends with a higher similarity than the closed-loop rules from a blank canvas,
the expert follows the plan while the state is still the plan's own (same step, pen position and
squared-error count). The expert never leaves the canvas: every target is a reference point.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_sketch import canvas
from torchrl_sketch.envs.observation import local_patch
from torchrl_sketch.envs.sketch_env import SketchEnv

PEN_UP_STAY = SketchEnv.PEN_UP_STAY
EXPERT_IN_KEYS = ("canvas", "reference", "pen", "step_count", "reference_id")
"""Observation keys the expert reads."""

_FAR = 1 << 40
_BYTE_POPCOUNT = torch.tensor([value.bit_count() for value in range(256)], dtype=torch.int64)


# --------------------------------------------------------------------------- open-loop tracer
def expert_plan(strokes: Sequence[np.ndarray], total_strokes: int) -> np.ndarray:
    """Actions int64 ``[total_strokes]`` that retrace integer canvas strokes in file order.

    The plan follows :func:`torchrl_sketch.canvas.trace_waypoints` from the first point; once it
    ends the pen stays up in place, and a plan longer than the budget is cut at ``total_strokes``.
    """
    actions = canvas.waypoints_to_actions(canvas.trace_waypoints(strokes))[:total_strokes]
    plan = np.full(total_strokes, PEN_UP_STAY, dtype=np.int64)
    plan[: len(actions)] = actions
    return plan


def plan_length(strokes: Sequence[np.ndarray]) -> int:
    """Moves the open-loop tracer needs to retrace all strokes (compare with the step budget)."""
    return len(canvas.trace_waypoints(strokes)) - 1


def stroke_edges(strokes: Sequence[np.ndarray]) -> np.ndarray:
    """int64 ``[E, 4]`` rows ``(ax, ay, bx, by)``: every patch-sized move of the strokes, in drawing order.

    A one-point stroke is a dot: an edge from the point to itself.
    """
    edges = []
    for stroke in strokes:
        dense = canvas.densify_stroke(stroke)
        if len(dense) == 1:
            edges.append((*dense[0], *dense[0]))
        edges.extend((*start, *end) for start, end in itertools.pairwise(dense))
    return np.asarray(edges, dtype=np.int64).reshape(-1, 4)


# -------------------------------------------------------------------------- closed-loop expert
class SketchExpert(nn.Module):
    """The closed-loop expert over a bank of ``K`` references (see the module docstring).

    ``strokes[i]`` are reference ``i``'s integer canvas strokes (:func:`torchrl_sketch.data.drawing_to_canvas`).
    ``plan_better`` (bool ``[K]``) marks the references on which the open-loop plan is followed; use
    :func:`build_expert` to get it measured. ``forward`` maps observations with batch ``[B]`` to
    actions ``[B]``; wrap it with :func:`expert_policy` for TorchRL rollouts and collectors.
    """

    def __init__(
        self,
        strokes: Sequence[Sequence[np.ndarray]],
        total_strokes: int,
        min_gain: int,
        canvas_size: int = canvas.CANVAS_SIZE,
        plan_better: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        if min_gain < 1:
            raise ValueError(f"min_gain must be >= 1 pixel, got {min_gain}")
        self.canvas_size, self.min_gain, self.total_strokes = canvas_size, int(min_gain), int(total_strokes)
        edge_lists = [stroke_edges(item) for item in strokes]
        width = max(1, max(len(edges) for edges in edge_lists))
        edges = np.zeros((len(edge_lists), width, 4), np.int64)
        valid = np.zeros((len(edge_lists), width), bool)
        for row, item in enumerate(edge_lists):
            edges[row, : len(item)] = item
            valid[row, : len(item)] = True
        plans = np.stack([expert_plan(item, total_strokes) for item in strokes])
        self.register_buffer("edges", torch.from_numpy(edges))
        self.register_buffer("edge_valid", torch.from_numpy(valid))
        self.register_buffer("plan_actions", torch.from_numpy(plans))
        self.register_buffer("plan_pen", torch.zeros(len(strokes), total_strokes, 2, dtype=torch.int64))
        self.register_buffer("plan_error", torch.full((len(strokes), total_strokes), -1, dtype=torch.int64))
        self.register_buffer("plan_better", torch.zeros(len(strokes), dtype=torch.bool) if plan_better is None else plan_better)
        offsets, stamp_valid = canvas.stamp_table()
        self.register_buffer("stamp_offsets", offsets)
        self.register_buffer("stamp_valid", stamp_valid)
        moves = torch.arange(canvas.NUM_MOVES)
        self.register_buffer("move_deltas", torch.stack(canvas.decode_action(moves)[:2], -1))
        self.register_buffer("stamp_masks", _stamp_masks(offsets, stamp_valid))
        self._cached_ids: torch.Tensor | None = None
        self._cached_tables: tuple[torch.Tensor, ...] = ()

    def __len__(self) -> int:
        return len(self.edges)

    # ---------------------------------------------------------------------------------- acting
    @torch.no_grad()
    def forward(self, canvas_packed, reference_packed, pen, step_count, reference_id) -> torch.Tensor:
        ids = reference_id.reshape(-1)
        pen, step = pen.reshape(-1, 2), step_count.reshape(-1)
        packed = canvas_packed.reshape(len(ids), -1)
        edges, valid, byte, bit = self._edge_tables(ids)
        inked = packed.gather(1, byte).view_as(bit) & bit
        missing = (inked != bit).sum(-1, dtype=torch.int32)
        pending = valid & (missing >= self.min_gain)
        action = self._closed_loop(pen, edges, valid, pending, packed, reference_packed.reshape(len(ids), -1))
        return self._follow_plan(action, canvas_packed, reference_packed, pen, step, ids)

    def _edge_tables(self, ids: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """The edges of each environment's reference, trimmed to the longest, and where their pixels are.

        Returns edges ``[B, E, 4]``, their validity ``[B, E]``, and for the pixels each move ``a -> b``
        inks the packed byte index ``[B, E * S]`` and the bit ``[B, E, S]`` (0 for padding). Reused
        while ``ids`` repeat (a rollout over fixed references).
        """
        if self._cached_ids is not None and self._cached_ids.shape == ids.shape and torch.equal(self._cached_ids, ids):
            return self._cached_tables
        width = max(1, int(self.edge_valid[ids].sum(1).max()))
        edges, valid = self.edges[ids, :width], self.edge_valid[ids, :width]
        size, half = self.canvas_size, canvas.MAX_STEP
        move = (edges[..., 3] - edges[..., 1] + half) * canvas.PATCH_SIZE + (edges[..., 2] - edges[..., 0] + half)
        offsets = self.stamp_offsets[move]
        x = edges[..., 0:1] + offsets[..., 0]
        y = edges[..., 1:2] + offsets[..., 1]
        mask = valid.unsqueeze(-1) & self.stamp_valid[move] & (x >= 0) & (x < size) & (y >= 0) & (y < size)
        flat = torch.where(mask, y * size + x, 0)
        bit = torch.where(mask, 1 << (flat & 7), 0).to(torch.uint8)
        self._cached_ids = ids.clone()
        self._cached_tables = (edges, valid, (flat >> 3).flatten(1), bit)
        return self._cached_tables

    def _closed_loop(self, pen, edges, valid, pending, packed, reference) -> torch.Tensor:
        """Rules 1-4 of the module docstring, batched."""
        count = edges.shape[1]
        order = torch.arange(count, device=pen.device)
        starts, ends = edges[..., 0:2], edges[..., 2:4]
        here = pen.unsqueeze(1)
        forward = pending & (starts == here).all(-1)
        backward = pending & (ends == here).all(-1)
        rank = torch.cat([torch.where(forward, order, _FAR), torch.where(backward, order + count, _FAR)], dim=1)
        best, choice = rank.min(1)
        on_edge = best < _FAR
        edge_move = torch.cat([ends, starts], dim=1).gather(1, choice.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1) - pen

        points = torch.cat([starts, ends], dim=1)
        off_vertex = ~((points == here).all(-1) & torch.cat([valid, valid], dim=1)).any(1)
        on_ink = torch.zeros_like(on_edge)
        clean_move = torch.zeros_like(pen)
        rows = off_vertex.nonzero().squeeze(1)
        if len(rows):
            gain, clean_move[rows] = self._clean_moves(pen[rows], packed[rows], reference[rows])
            on_ink[rows] = gain >= self.min_gain

        delta = points - here
        moves = (delta.abs().amax(-1) + canvas.MAX_STEP - 1) // canvas.MAX_STEP
        distance = delta.square().sum(-1)
        key = (moves * (4 * self.canvas_size**2) + distance) * (2 * count) + torch.cat([order, order]).expand_as(moves)
        key = torch.where(torch.cat([pending, pending], dim=1), key, _FAR)
        nearest, target_index = key.min(1)
        travelling = ~on_edge & ~on_ink & (nearest < _FAR)
        travel_to = points.gather(1, target_index.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1)

        move = torch.where(on_edge.unsqueeze(1), edge_move, torch.where(on_ink.unsqueeze(1), clean_move, 0))
        move = torch.where(travelling.unsqueeze(1), _first_move(travel_to - pen), move)
        return canvas.encode_action(move[:, 0], move[:, 1], (on_edge | on_ink).to(torch.int64))

    def _clean_moves(self, pen, packed, reference) -> tuple[torch.Tensor, torch.Tensor]:
        """The best pen-down move that inks reference pixels only: its new pixels ``[B]`` and ``(dx, dy) [B, 2]``.

        Among the 121 moves that stay on the canvas and ink nothing off the reference, the one with
        the most new reference pixels, the longer on ties (0 new pixels when none is clean). Each
        move's pixels are a fixed mask over the window around the pen, so all 121 counts are one
        matrix product of the window's missing and off-reference pixels with the masks.
        """
        size, window = self.canvas_size, self.stamp_masks.shape[-1]
        drawn = local_patch(canvas.unpack_canvas(packed, size).float(), pen, window).flatten(1)
        wanted = local_patch(canvas.unpack_canvas(reference, size).float(), pen, window).flatten(1)
        inside = local_patch(torch.ones(1, size, size, device=pen.device).expand(len(pen), -1, -1), pen, window).flatten(1)
        masks = self.stamp_masks.flatten(1).T
        new = (wanted * (1 - drawn)) @ masks
        off = ((1 - wanted) * (1 - drawn) * inside) @ masks
        target = pen.unsqueeze(1) + self.move_deltas
        clean = (off == 0) & ((target >= 0) & (target < size)).all(-1)
        score = torch.where(clean, new.long() * (canvas.MAX_STEP + 1) + self.move_deltas.abs().amax(-1), -1)
        best, index = score.max(1)
        return torch.where(best >= 0, best // (canvas.MAX_STEP + 1), 0), self.move_deltas[index]

    def _follow_plan(self, action, canvas_packed, reference_packed, pen, step, ids) -> torch.Tensor:
        """The open-loop plan's action where it is the better one and the state is still the plan's own."""
        on_plan = self.plan_better[ids] & (step < self.total_strokes)
        if not bool(on_plan.any()):
            return action
        k = step.clamp(max=self.total_strokes - 1)
        error = squared_error_count(canvas_packed.reshape(len(ids), -1), reference_packed.reshape(len(ids), -1))
        on_plan &= (self.plan_pen[ids, k] == pen).all(-1) & (self.plan_error[ids, k] == error)
        return torch.where(on_plan, self.plan_actions[ids, k], action)

    # -------------------------------------------------------------------------------- planning
    @torch.no_grad()
    def compare_with_plan(self, references: TensorDictBase) -> dict[str, torch.Tensor]:
        """Redraw every reference from blank with the closed-loop rules and with the open-loop plan.

        Records the plan's states (for :meth:`_follow_plan`), sets ``plan_better`` where the plan ends
        with the higher similarity, and returns both final similarities ``[K]``.
        """
        self.plan_better.zero_()
        closed = _rollout(references, self.total_strokes, expert_policy(self))
        plan = _rollout(references, self.total_strokes, _plan_policy(self.plan_actions))
        self.plan_pen.copy_(plan["pen"])
        for step in range(self.total_strokes):  # step by step: the packed canvases of all steps are large
            self.plan_error[:, step] = squared_error_count(plan["canvas"][:, step], plan["reference"][:, step])
        closed_similarity = closed["next", "similarity"][:, -1, 0]
        plan_similarity = plan["next", "similarity"][:, -1, 0]
        self.plan_better.copy_(plan_similarity > closed_similarity)
        return {"closed_loop": closed_similarity, "plan": plan_similarity}


def _stamp_masks(offsets: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """float ``[121, W, W]``: the pixels of each move in the ``W x W`` window centred on the pen."""
    reach = int(offsets.abs().max())
    window = 2 * reach + 1
    masks = torch.zeros(len(offsets), window * window)
    flat = (offsets[..., 1] + reach) * window + offsets[..., 0] + reach
    masks.scatter_(1, torch.where(valid, flat, 0), valid.float())
    return masks.reshape(len(offsets), window, window)


def _first_move(delta: torch.Tensor) -> torch.Tensor:
    """The first patch-sized move of :func:`torchrl_sketch.canvas.split_segment` along ``delta [B, 2]``."""
    n = ((delta.abs().amax(-1, keepdim=True) + canvas.MAX_STEP - 1) // canvas.MAX_STEP).clamp_min(1)
    return torch.div(2 * delta + n, 2 * n, rounding_mode="floor")


def squared_error_count(canvas_packed: torch.Tensor, reference_packed: torch.Tensor) -> torch.Tensor:
    """``sum((C - R)^2)`` of binary packed canvases ``[..., P]`` (pixels that differ), int64 ``[...]``."""
    table = _BYTE_POPCOUNT.to(canvas_packed.device)
    return table[(canvas_packed ^ reference_packed).int()].sum(-1)


def _plan_policy(plans: torch.Tensor) -> TensorDictModule:
    """Replays ``plans[reference_id, step_count]`` (the open-loop tracer)."""

    def act(step_count: torch.Tensor, reference_id: torch.Tensor) -> torch.Tensor:
        step = step_count.reshape(-1).clamp(max=plans.shape[1] - 1)
        return plans[reference_id.reshape(-1), step]

    return TensorDictModule(act, in_keys=["step_count", "reference_id"], out_keys=["action"])


def _rollout(references: TensorDictBase, steps: int, policy, indices: torch.Tensor | None = None) -> TensorDict:
    """One episode of ``steps`` moves per chosen reference (default: each once), blank canvas, pixel reward."""
    indices = torch.arange(len(references)) if indices is None else indices
    env = SketchEnv(references, batch_size=len(indices), device=references.device, pixel_strokes=steps, total_strokes=steps)
    start = env.reset(TensorDict(reference_index=indices.to(env.device), batch_size=[len(indices)], device=env.device))
    return env.rollout(steps, policy, auto_reset=False, tensordict=start)


def expert_policy(expert: SketchExpert) -> TensorDictModule:
    """The expert as a TorchRL policy: reads :data:`EXPERT_IN_KEYS`, writes ``"action"``."""
    return TensorDictModule(expert, in_keys=list(EXPERT_IN_KEYS), out_keys=["action"])


def build_expert(
    references: TensorDictBase, strokes: Sequence[Sequence[np.ndarray]], total_strokes: int, min_gain: int,
    canvas_size: int = canvas.CANVAS_SIZE,
) -> SketchExpert:
    """The expert of ``references`` (reference ``i`` drawn from ``strokes[i]``), its plan fallback measured."""
    if len(strokes) != len(references):
        raise ValueError(f"got strokes of {len(strokes)} drawings for {len(references)} references")
    expert = SketchExpert(strokes, total_strokes, min_gain, canvas_size).to(references.device)
    expert.compare_with_plan(references)
    return expert


@torch.no_grad()
def expert_samples(
    references: TensorDictBase, expert: SketchExpert, total_strokes: int, indices: torch.Tensor | None = None
) -> TensorDict:
    """Demonstrations: ``(observation, expert action)`` pairs of the expert redrawing references from blank.

    ``references`` is the expert's bank; ``indices`` picks the references redrawn (default: each
    once). Every step of the ``total_strokes``-step episode is kept, including the pen-up stays once
    a sketch is done (the expert's answer to a finished canvas). The keys are those of the
    random-stroke samples (:data:`torchrl_sketch.training.random_strokes.SAMPLE_KEYS`), so both feed
    the same loss, and ``"reference_id"``.
    """
    from torchrl_sketch.training.random_strokes import SAMPLE_KEYS

    data = _rollout(references, total_strokes, expert_policy(expert), indices)
    return data.reshape(-1).select(*SAMPLE_KEYS, "reference_id")
