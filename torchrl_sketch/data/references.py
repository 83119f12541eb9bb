"""Drawings -> canvas references, through the shared line model of :mod:`torchrl_sketch.canvas`."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_sketch import canvas
from torchrl_sketch.data.drawing import Drawing


def translate_references(references: TensorDict, dx: int, dy: int, canvas_size: int = canvas.CANVAS_SIZE) -> TensorDict:
    """The references moved ``dx`` pixels right and ``dy`` down, their starts with them (every other key
    as it is): the same sketches one or a few pixels away, to tell what a policy does with the sketch
    from what it does with its exact pixels (:mod:`torchrl_sketch.evaluation.advantage_transfer`)."""
    moved = references.clone()
    moved["reference"] = canvas.translate_packed(references["reference"], dx, dy, canvas_size)
    moved["start"] = references["start"] + torch.tensor([dx, dy], dtype=references["start"].dtype)
    return moved


# Every placement within one pixel, in the order a multi-placement evaluation takes its first N
# (``dqn.eval.placements``, ``pretrain.eval.placements``): the sketch as it is, then moved one pixel
# right, left, down and up, then diagonally. ``(dx, dy)``: pixels right and down.
PLACEMENTS = {"unmoved": (0, 0), "right": (1, 0), "left": (-1, 0), "down": (0, 1), "up": (0, -1),
              "down-right": (1, 1), "up-left": (-1, -1), "up-right": (1, -1), "down-left": (-1, 1)}


def placed_references(references: TensorDict, placements: int, canvas_size: int = canvas.CANVAS_SIZE) -> TensorDict:
    """The references at the first ``placements`` of :data:`PLACEMENTS`, placement after placement
    (batch ``[placements * K]``): one greedy redraw of each scores the agent on its sketches rather than on
    their exact pixels, whose one-pixel moves shift a validation mean by up to a point."""
    if not 1 <= placements <= len(PLACEMENTS):
        raise ValueError(f"placements={placements}: expected 1 to {len(PLACEMENTS)} ({', '.join(PLACEMENTS)})")
    offsets = list(PLACEMENTS.values())[:placements]
    return torch.cat([translate_references(references, dx, dy, canvas_size) for dx, dy in offsets])


def drawing_to_canvas(
    drawing: Drawing, canvas_size: int = canvas.CANVAS_SIZE, margin: int = canvas.CANVAS_MARGIN
) -> list[np.ndarray]:
    """The drawing's strokes as integer canvas points (aspect kept, margin, centred)."""
    return canvas.fit_to_canvas(drawing.strokes, canvas_size, margin)


def rasterize(
    drawing: Drawing, canvas_size: int = canvas.CANVAS_SIZE, margin: int = canvas.CANVAS_MARGIN
) -> np.ndarray:
    """The drawing as a binary uint8 ``[M, M]`` image, exactly what the agent can retrace."""
    return canvas.rasterize_strokes(drawing_to_canvas(drawing, canvas_size, margin), canvas_size)


def build_references(
    drawings: Sequence[Drawing],
    categories: Sequence[str],
    canvas_size: int = canvas.CANVAS_SIZE,
    margin: int = canvas.CANVAS_MARGIN,
) -> TensorDict:
    """The environment's reference bank, batch ``[K]``.

    Keys: ``"reference"`` uint8 ``[K, ceil(M*M/8)]`` (bit-packed image), ``"start"`` int64
    ``[K, 2]`` (``(x, y)`` of the first canvas point, where the episode puts the pen) and
    ``"category"`` int64 ``[K]`` (index into ``categories``).
    """
    if not drawings:
        raise ValueError("build_references needs at least one drawing")
    index_of = {name: index for index, name in enumerate(categories)}
    images = np.empty((len(drawings), canvas_size, canvas_size), np.uint8)
    starts = np.empty((len(drawings), 2), np.int64)
    labels = np.empty(len(drawings), np.int64)
    for row, drawing in enumerate(drawings):
        if drawing.category not in index_of:
            raise ValueError(
                f"drawing key_id={drawing.key_id} has category {drawing.category!r}, "
                f"not one of {list(categories)}"
            )
        points = drawing_to_canvas(drawing, canvas_size, margin)
        images[row] = canvas.rasterize_strokes(points, canvas_size)
        starts[row] = points[0][0]
        labels[row] = index_of[drawing.category]
    return TensorDict(
        {
            "reference": canvas.pack_canvas(torch.from_numpy(images)),
            "start": torch.from_numpy(starts),
            "category": torch.from_numpy(labels),
        },
        batch_size=[len(drawings)],
    )
