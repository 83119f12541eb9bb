"""How episodes end: pen-up loops with ink left, and the moves to completion."""

from __future__ import annotations

import torch

from torchrl_sketch import canvas
from torchrl_sketch.envs.episode_metrics import LOOP_WINDOW, ink_left, moves_to_completion, pen_up_loop, unfinished

M = canvas.CANVAS_SIZE


def line_canvas(x0: int, x1: int, y: int = 40) -> torch.Tensor:
    image = torch.zeros(M, M, dtype=torch.uint8)
    image[y, x0:x1] = 1
    return image


def waypoints(*rows) -> torch.Tensor:
    return torch.tensor([rows], dtype=torch.int64)


def test_a_pen_up_two_cycle_with_ink_left_is_a_loop():
    reference = line_canvas(10, 70)
    drawn = line_canvas(10, 40)  # half the line, then the pen shuttles between two points
    path = [(10, 40, 0), *((x, 40, 1) for x in range(15, 41, 5))] + [(44 if i % 2 else 40, 40, 0) for i in range(30)]
    assert pen_up_loop(waypoints(*path), drawn[None], reference[None]).tolist() == [True]


def test_a_finished_drawing_followed_by_idle_moves_is_no_loop():
    reference = line_canvas(10, 70)
    path = [(10, 40, 0), *((x, 40, 1) for x in range(15, 71, 5))] + [(70, 40, 0)] * 30
    assert ink_left(reference[None], reference[None]).item() == 0.0
    assert pen_up_loop(waypoints(*path), reference[None], reference[None]).tolist() == [False]


def test_unfinished_drawing_still_travelling_or_drawing_is_no_loop():
    reference, drawn = line_canvas(10, 70), line_canvas(10, 40)
    travelling = [(10, 40, 0)] + [(10 + 5 * i % 70, 20 + i, 0) for i in range(LOOP_WINDOW + 2)]  # new points every move
    drawing_at_the_end = [(10, 40, 0)] + [(44 if i % 2 else 40, 40, 0) for i in range(20)] + [(45, 40, 1)]
    for path in (travelling, drawing_at_the_end):
        assert pen_up_loop(waypoints(*path), drawn[None], reference[None]).tolist() == [False]
    assert unfinished(drawn[None], reference[None]).tolist() == [True], "no loop, but half the line is missing"
    assert unfinished(reference[None], reference[None]).tolist() == [False]


def test_ink_one_pixel_off_the_reference_counts_as_drawn():
    reference = line_canvas(10, 70, y=40)
    assert ink_left(line_canvas(10, 70, y=41)[None], reference[None]).item() == 0.0
    assert ink_left(line_canvas(10, 70, y=43)[None], reference[None]).item() == 1.0


def test_moves_to_completion_is_the_first_move_after_which_similarity_never_rises():
    trace = torch.tensor([[0.1, 0.3, 0.3, 0.2, 0.5, 0.5, 0.4],   # best reached at move 5
                          [-0.1, -0.2, -0.2, -0.3, -0.3, -0.3, -0.4],  # never better than blank
                          [0.2, 0.4, 0.6, 0.8, 0.9, 0.95, 1.0]])  # still rising at the last move
    assert moves_to_completion(trace).tolist() == [5, 0, 7]
