"""Readers for the three Quick, Draw! file formats: simplified ndjson, raw ndjson and sketch-rnn npz.

All of them yield :class:`~torchrl_sketch.data.drawing.Drawing` objects one at a time, so a
100,000-drawing category file is never held in memory just to take its first few sketches.

Bad input policy: a record that cannot be a drawing (bad JSON, no ``drawing``/``key_id``, strokes
that are not ``[[x...], [y...]]`` / ``[[x...], [y...], [t...]]``, ``x``/``y``/``t`` of different
lengths, non-finite values) is skipped and counted, and so is a drawing without points; one warning
per file names the skipped lines. A simplified drawing with coordinates outside 0..255 is not
skippable noise but a wrong file (e.g. raw data passed as simplified), so it raises.
"""

from __future__ import annotations

import itertools
import json
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from torchrl_sketch.data.drawing import Drawing

SIMPLIFIED_RANGE = (0.0, 255.0)
NPZ_SPLITS = ("train", "valid", "test")
_WARN_LISTED = 20


class MalformedDataWarning(UserWarning):
    """Records of a Quick, Draw! file were skipped because they are not valid drawings."""


class _Malformed(Exception):
    """Internal: the record at hand is skipped; the message says why."""


@dataclass
class IterStats:
    """What a reader saw in one file: filled in while :func:`iter_drawings` runs.

    ``malformed`` and ``empty`` hold the positions of skipped records: 1-based line numbers for
    ndjson files, 0-based entry indices of the split for npz files.
    """

    path: Path | None = None
    records_read: int = 0
    valid: int = 0
    malformed: list[tuple[int, str]] = field(default_factory=list)
    empty: list[int] = field(default_factory=list)

    @property
    def num_malformed(self) -> int:
        return len(self.malformed)

    @property
    def num_empty(self) -> int:
        return len(self.empty)

    def warn_if_skipped(self, unit: str) -> None:
        """Emit one :class:`MalformedDataWarning` naming the file and the skipped positions."""
        if not self.malformed and not self.empty:
            return
        parts = []
        if self.malformed:
            listed = ", ".join(f"{pos} ({why})" for pos, why in self.malformed[:_WARN_LISTED])
            more = "" if self.num_malformed <= _WARN_LISTED else f", ... ({self.num_malformed} in all)"
            parts.append(f"skipped {self.num_malformed} malformed {unit}(s): {listed}{more}")
        if self.empty:
            listed = ", ".join(str(pos) for pos in self.empty[:_WARN_LISTED])
            more = "" if self.num_empty <= _WARN_LISTED else f", ... ({self.num_empty} in all)"
            parts.append(f"skipped {self.num_empty} empty drawing(s) at {unit}(s) {listed}{more}")
        warnings.warn(f"{self.path}: " + "; ".join(parts), MalformedDataWarning, stacklevel=3)


def iter_drawings(
    path: str | Path,
    limit: int | None = None,
    stats: IterStats | None = None,
    category: str | None = None,
    split: str = "train",
) -> Iterator[Drawing]:
    """Stream the drawings of one file, stopping after ``limit`` valid ones.

    ``.ndjson`` files may be simplified or raw (told apart per drawing by the ``[t...]`` array);
    ``.npz`` files are sketch-rnn stroke-3 files, of which ``split`` is read. ``category`` overrides
    the ``word`` field (ndjson) or the file name (npz). Pass an :class:`IterStats` to get the counts
    of what was read and skipped.
    """
    path = Path(path)
    stats = stats if stats is not None else IterStats()
    stats.path = path
    if limit is not None and limit < 0:
        raise ValueError(f"limit must be >= 0 or None, got {limit}")
    if path.suffix == ".npz":
        yield from _iter_npz(path, limit, stats, category, split)
    else:
        yield from _iter_ndjson(path, limit, stats, category)


def _iter_ndjson(path: Path, limit: int | None, stats: IterStats, category: str | None) -> Iterator[Drawing]:
    if limit == 0:
        return
    try:
        with path.open("r", encoding="utf-8") as lines:
            for line_number, line in enumerate(lines, start=1):
                if not line.strip():
                    continue
                stats.records_read += 1
                try:
                    drawing = _parse_record(line, category, path.stem)
                except _Malformed as why:
                    stats.malformed.append((line_number, str(why)))
                    continue
                if drawing is None:
                    stats.empty.append(line_number)
                    continue
                if drawing.times is None:
                    _check_simplified_range(drawing, f"{path}, line {line_number}")
                stats.valid += 1
                yield drawing
                if limit is not None and stats.valid >= limit:
                    return
    finally:
        stats.warn_if_skipped("line")


def _parse_record(line: str, category: str | None, file_stem: str) -> Drawing | None:
    """A :class:`Drawing` from one ndjson line, ``None`` if it has no points.

    The category is ``category`` if given, else the record's ``word``, else the file name.
    """
    try:
        record = json.loads(line)
    except json.JSONDecodeError as error:
        raise _Malformed(f"bad JSON: {error.msg}") from None
    if not isinstance(record, dict):
        raise _Malformed("not a JSON object")
    if "drawing" not in record:
        raise _Malformed("missing 'drawing'")
    if "key_id" not in record:
        raise _Malformed("missing 'key_id'")
    strokes, times = _parse_strokes(record["drawing"])
    if not strokes:
        return None
    if category is None:
        category = str(record["word"]) if record.get("word") is not None else file_stem
    return Drawing(
        strokes=strokes,
        category=category,
        key_id=str(record["key_id"]),
        times=times,
        recognized=record.get("recognized"),
        countrycode=record.get("countrycode"),
        timestamp=record.get("timestamp"),
    )


def _parse_strokes(raw_strokes) -> tuple[list[np.ndarray], list[np.ndarray] | None]:
    """Validate ``[[[x...], [y...](, [t...])], ...]``; strokes without points are dropped."""
    if not isinstance(raw_strokes, list):
        raise _Malformed("'drawing' is not a list of strokes")
    strokes, times, arities = [], [], set()
    for index, stroke in enumerate(raw_strokes):
        if not isinstance(stroke, list) or len(stroke) not in (2, 3):
            raise _Malformed(f"stroke {index} is not [[x...], [y...]] or [[x...], [y...], [t...]]")
        try:
            arrays = [np.asarray(values, dtype=np.float64) for values in stroke]
        except (TypeError, ValueError):
            raise _Malformed(f"stroke {index} has non-numeric values") from None
        if any(array.ndim != 1 for array in arrays):
            raise _Malformed(f"stroke {index} is not a list of flat number lists")
        lengths = [len(array) for array in arrays]
        if len(set(lengths)) != 1:
            names = "/".join("xyt"[: len(arrays)])
            raise _Malformed(f"stroke {index} has {names} lengths {lengths}")
        if not all(np.isfinite(array).all() for array in arrays):
            raise _Malformed(f"stroke {index} has non-finite values")
        arities.add(len(arrays))
        if lengths[0] == 0:
            continue
        strokes.append(np.stack(arrays[:2], axis=1))
        if len(arrays) == 3:
            times.append(arrays[2])
    if len(arities) > 1:
        raise _Malformed("strokes mix the simplified [x, y] and raw [x, y, t] layouts")
    return strokes, (times if arities == {3} else None)


def _check_simplified_range(drawing: Drawing, where: str) -> None:
    low, high = SIMPLIFIED_RANGE
    points = np.concatenate(drawing.strokes)
    if points.min() < low or points.max() > high:
        raise ValueError(
            f"drawing key_id={drawing.key_id} ({where}) has coordinates in "
            f"[{points.min():g}, {points.max():g}]; simplified drawings must lie in 0..255 "
            "(raw drawings carry a [t...] array per stroke)"
        )


# ----------------------------------------------------------------------------- sketch-rnn stroke-3
def drawing_to_stroke3(drawing: Drawing) -> np.ndarray:
    """sketch-rnn stroke-3 rows ``(dx, dy, pen_lift)`` of a drawing, int16 ``[n, 3]``.

    The first row is the first point relative to the origin; ``pen_lift = 1`` marks the last point
    of each stroke. Coordinates are rounded to integers, as in the sketch-rnn files.
    """
    points = np.rint(np.concatenate(drawing.strokes)).astype(np.int64)
    deltas = np.diff(points, axis=0, prepend=np.zeros((1, 2), np.int64))
    info = np.iinfo(np.int16)
    if deltas.min() < info.min or deltas.max() > info.max:
        raise ValueError(f"drawing key_id={drawing.key_id} has moves that do not fit int16 stroke-3 rows")
    lifts = np.zeros((len(points), 1), np.int64)
    lifts[np.cumsum([len(stroke) for stroke in drawing.strokes]) - 1] = 1
    return np.concatenate([deltas, lifts], axis=1).astype(np.int16)


def stroke3_to_drawing(rows: np.ndarray, category: str, key_id: str) -> Drawing | None:
    """Inverse of :func:`drawing_to_stroke3`; ``None`` for an array without rows."""
    rows = np.asarray(rows)
    if rows.ndim != 2 or rows.shape[1] != 3 or not np.issubdtype(rows.dtype, np.number):
        raise _Malformed(f"expected a numeric [n, 3] array, got {rows.dtype} {list(rows.shape)}")
    if len(rows) == 0:
        return None
    points = np.cumsum(rows[:, :2].astype(np.float64), axis=0)
    ends = np.flatnonzero(rows[:, 2] != 0) + 1
    bounds = [0, *ends.tolist()] + ([len(rows)] if not len(ends) or ends[-1] != len(rows) else [])
    strokes = [points[start:end] for start, end in itertools.pairwise(bounds)]
    return Drawing(strokes=strokes, category=category, key_id=key_id)


def save_npz(path: str | Path, splits: Mapping[str, Sequence[Drawing]]) -> None:
    """Write drawings as a sketch-rnn ``.npz`` (one object array of stroke-3 rows per split)."""
    arrays = {}
    for split, drawings in splits.items():
        array = np.empty(len(drawings), dtype=object)
        for index, drawing in enumerate(drawings):
            array[index] = drawing_to_stroke3(drawing)
        arrays[split] = array
    np.savez_compressed(path, **arrays)


def _iter_npz(
    path: Path, limit: int | None, stats: IterStats, category: str | None, split: str
) -> Iterator[Drawing]:
    """sketch-rnn files are pickled object arrays (Python 2 era, hence ``latin1``): load only trusted files."""
    if limit == 0:
        return
    with np.load(path, allow_pickle=True, encoding="latin1") as archive:
        if split not in archive.files:
            raise ValueError(f"{path} has no split {split!r}; it holds {sorted(archive.files)}")
        entries = archive[split]
    category = category or path.stem
    try:
        for index, rows in enumerate(entries):
            stats.records_read += 1
            try:
                drawing = stroke3_to_drawing(rows, category, f"{path.stem}/{split}/{index}")
            except _Malformed as why:
                stats.malformed.append((index, str(why)))
                continue
            if drawing is None:
                stats.empty.append(index)
                continue
            stats.valid += 1
            yield drawing
            if limit is not None and stats.valid >= limit:
                return
    finally:
        stats.warn_if_skipped(f"{split} entry")
