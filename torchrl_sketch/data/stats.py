"""Sketch complexity figures of Table 3: strokes, points and stroke velocity.

Definitions (per sketch, in the units of the source file, 0..255 for simplified drawings):

* ``strokes``: number of strokes, as stored in the file;
* ``points``: number of points over all strokes, as stored in the file;
* ``velocity``: total polyline length divided by ``points`` (pixels per point), where the length
  sums the Euclidean distances between consecutive points of each stroke (pen-up jumps between
  strokes are not counted).

A category's figures are the means of its sketches' figures, as in the paper.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from torchrl_sketch.data.drawing import Drawing


def stroke_length(drawing: Drawing) -> float:
    """Summed length of all strokes in source units, pen-up jumps excluded."""
    return float(sum(np.linalg.norm(np.diff(stroke, axis=0), axis=1).sum() for stroke in drawing.strokes))


def sketch_stats(drawing: Drawing) -> dict[str, float]:
    """``{"strokes", "points", "velocity"}`` of one sketch (see the module docstring)."""
    points = drawing.num_points
    return {
        "strokes": len(drawing.strokes),
        "points": points,
        "velocity": stroke_length(drawing) / points,
    }


def category_stats(drawings: Iterable[Drawing]) -> dict[str, float]:
    """Means of :func:`sketch_stats` over the drawings, plus their count under ``"drawings"``."""
    per_sketch = [sketch_stats(drawing) for drawing in drawings]
    if not per_sketch:
        raise ValueError("category_stats needs at least one drawing")
    means = {name: float(np.mean([s[name] for s in per_sketch])) for name in ("strokes", "points", "velocity")}
    return {"drawings": len(per_sketch), **means}
