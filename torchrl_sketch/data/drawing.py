"""The one in-memory type every Quick, Draw! format is read into."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(eq=False)
class Drawing:
    """One sketch: its strokes in source units plus the metadata the files carry.

    ``strokes`` holds float ``[n, 2]`` arrays of ``(x, y)`` points (x right, y down) in the units of
    the source file: 0..255 for the simplified format, screen pixels for the raw format. ``times``
    (raw format only) holds one float array of milliseconds per stroke. ``recognized``,
    ``countrycode`` and ``timestamp`` are ``None`` when the file does not carry them.
    """

    strokes: list[np.ndarray]
    category: str
    key_id: str
    times: list[np.ndarray] | None = None
    recognized: bool | None = None
    countrycode: str | None = None
    timestamp: str | None = None

    @property
    def num_points(self) -> int:
        """Points over all strokes, as stored in the file."""
        return sum(len(stroke) for stroke in self.strokes)

    def __repr__(self) -> str:
        return (
            f"Drawing(category={self.category!r}, key_id={self.key_id!r}, "
            f"strokes={len(self.strokes)}, points={self.num_points})"
        )
