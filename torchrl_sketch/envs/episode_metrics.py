"""How an episode ends: the pen-up loop with ink left, and the moves the drawing took.

The shipped agents' commonest failure is a pen-up loop: from some move on, the pen travels back and
forth between a few points without drawing while reference strokes are still missing. Two numbers
per episode measure it, decided here once:

* ``pen_up_loop``: the last :data:`LOOP_WINDOW` moves are all pen-up and visit at most
  ``LOOP_WINDOW // 2`` distinct positions (the pen revisits), *and* ink is left: more than
  :data:`MIN_INK_LEFT` of the reference's pixels lie farther than one pixel from any drawn ink. A
  finished drawing followed by idle or wandering pen-up moves is no loop (no ink left).
* ``unfinished``: ink is left at the end (the same test as above), however the episode ends. An
  agent that follows the revisit mask (``model.avoid_revisits``) cannot end in a pen-up loop, so for
  it this is the measure of drawings left incomplete;
* ``moves_to_completion``: the first move after which the similarity never rises again (0 for an
  episode that never improves on the blank canvas).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

LOOP_WINDOW = 10
"""Moves at the end of an episode that a loop must fill."""
MIN_INK_LEFT = 0.05
"""Share of reference pixels farther than 1 px from the ink above which the drawing is unfinished."""


def ink_left(canvas: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Share of reference pixels with no ink within one pixel (8-neighbourhood), ``[B]`` from ``[B, M, M]``."""
    near_ink = F.max_pool2d(canvas.float().unsqueeze(1), 3, stride=1, padding=1).squeeze(1) > 0
    ink = reference > 0
    missing = (ink & ~near_ink).sum((-2, -1)).float()
    return missing / ink.sum((-2, -1)).clamp_min(1).float()


def ends_in_pen_up_cycle(waypoints: torch.Tensor, window: int = LOOP_WINDOW) -> torch.Tensor:
    """Whether the last ``window`` moves of each ``[B, T + 1, 3]`` waypoint sequence are a pen-up cycle, ``[B]``."""
    tail = waypoints[:, -window:]
    pen_up = (tail[..., 2] == 0).all(-1)
    positions = waypoints[:, -window - 1 :, :2]
    distinct = torch.tensor([len({tuple(p) for p in row.tolist()}) for row in positions])
    return pen_up & (distinct <= window // 2)


def pen_up_loop(waypoints: torch.Tensor, canvas: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """The module docstring's ``pen_up_loop`` per episode, ``[B]`` bool."""
    return ends_in_pen_up_cycle(waypoints) & unfinished(canvas, reference)


def unfinished(canvas: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """The module docstring's ``unfinished`` per episode, ``[B]`` bool."""
    return ink_left(canvas, reference) > MIN_INK_LEFT


def moves_to_completion(similarity_trace: torch.Tensor) -> torch.Tensor:
    """First move after which similarity never rises, ``[B]`` int64, from the similarity after every move ``[B, T]``."""
    trace = torch.cat([torch.zeros_like(similarity_trace[:, :1]), similarity_trace], dim=1)  # move 0: blank
    suffix_best = trace.flip(1).cummax(1).values.flip(1)
    done = trace >= suffix_best
    return done.to(torch.int64).argmax(1)
