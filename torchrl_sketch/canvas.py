"""Canvas geometry: the one place that defines pixels, pen moves, actions, lines and similarity.

Every other module (data rasterisation, the environment, the expert tracer, the random-stroke
generator, evaluation, the robot gridmap) uses these definitions, so a reference drawn by the data
layer and the same strokes retraced by the agent give identical pixels.

Conventions (decided once, documented in docs/paper.md):

* Coordinates are ``(x, y)`` in canvas pixels: ``x`` is the column (grows to the right), ``y`` is the
  row (grows downwards), as in the Quick, Draw! files and in image arrays ``canvas[y, x]``.
* A pen move is a displacement ``(dx, dy)`` with ``|dx|, |dy| <= MAX_STEP`` (the local patch is
  ``PATCH_SIZE x PATCH_SIZE`` centred on the pen, ``MAX_STEP = PATCH_SIZE // 2``).
* Action index order: ``action = pen_down * PATCH_SIZE**2 + (dy + MAX_STEP) * PATCH_SIZE + (dx + MAX_STEP)``,
  i.e. the 242 Q-values reshape to ``[2, PATCH_SIZE, PATCH_SIZE]`` = (pen up/down, patch row, patch
  column), aligned with the local patch image. ``pen_down = 0`` moves without drawing.
* Line model: OpenCV ``cv2.line`` with ``LINE_8`` connectivity, integer end points and thickness
  ``LINE_THICKNESS`` = 2 (about 2-3 pixels wide: an empty canvas then scores about 87% on
  ``1 - MSE`` against the paper's sketches, and a pen one pixel off a reference line still overlaps
  it). The environment stamps the exact pixel sets that ``cv2.line`` produces for each of the
  ``PATCH_SIZE**2`` possible moves (a lookup table built from OpenCV itself), clipped to the canvas,
  and references are rasterised by splitting every segment into such moves (:func:`split_segment`)
  and stamping the same pixel sets, so retracing a reference reproduces it pixel for pixel. Both are
  ``cv2.line``'s pixels for every line that does not touch the canvas border, which references
  never do (``CANVAS_MARGIN``).
* Canvases are binary: ink = 1, background = 0. Stored bit-packed (:func:`pack_canvas`), LSB first,
  pixel ``i = y * M + x`` in byte ``i // 8``, bit ``i % 8``.
* Similarity: ``1 - sum((C - R)^2) / sum(R^2)`` (0 for an empty canvas, 1 for a perfect copy);
  ``mse_similarity = 1 - sum((C - R)^2) / M^2`` is reported beside it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import cv2
import numpy as np
import torch

CANVAS_SIZE = 84
PATCH_SIZE = 11
MAX_STEP = PATCH_SIZE // 2
NUM_MOVES = PATCH_SIZE * PATCH_SIZE
NUM_ACTIONS = 2 * NUM_MOVES
LINE_THICKNESS = 2
CANVAS_MARGIN = 4


def packed_size(canvas_size: int = CANVAS_SIZE) -> int:
    """Bytes of a bit-packed ``canvas_size x canvas_size`` canvas."""
    return math.ceil(canvas_size * canvas_size / 8)


# ----------------------------------------------------------------------------------------- actions
def encode_action(dx, dy, pen_down, patch_size: int = PATCH_SIZE):
    """Action index of a move ``(dx, dy)`` with the pen up (0) or down (1); works on ints and tensors."""
    half = patch_size // 2
    return pen_down * patch_size * patch_size + (dy + half) * patch_size + (dx + half)


def decode_action(action, patch_size: int = PATCH_SIZE):
    """Inverse of :func:`encode_action`: returns ``(dx, dy, pen_down)``."""
    half = patch_size // 2
    moves = patch_size * patch_size
    pen_down = action // moves
    move = action % moves
    return move % patch_size - half, move // patch_size - half, pen_down


# ------------------------------------------------------------------------------------- line model
@functools.cache
def stamp_table(patch_size: int = PATCH_SIZE, thickness: int = LINE_THICKNESS):
    """Pixel offsets that ``cv2.line`` inks for each move, relative to the start point.

    Returns ``offsets`` int64 ``[patch_size**2, K, 2]`` (``(x, y)``) and ``valid`` bool
    ``[patch_size**2, K]``, indexed by the move part of the action (``action % patch_size**2``).
    Built by drawing every move with OpenCV on a scratch canvas, so the environment's pixels are
    exactly OpenCV's.
    """
    half = patch_size // 2
    pad = half + thickness + 1
    size = 2 * pad + 1
    pixel_sets = []
    for move in range(patch_size * patch_size):
        dx, dy = move % patch_size - half, move // patch_size - half
        scratch = np.zeros((size, size), np.uint8)
        cv2.line(scratch, (pad, pad), (pad + dx, pad + dy), 1, thickness, cv2.LINE_8)
        ys, xs = np.nonzero(scratch)
        pixel_sets.append(np.stack([xs - pad, ys - pad], axis=1))
    width = max(len(p) for p in pixel_sets)
    offsets = np.zeros((len(pixel_sets), width, 2), np.int64)
    valid = np.zeros((len(pixel_sets), width), bool)
    for move, pixels in enumerate(pixel_sets):
        offsets[move, : len(pixels)] = pixels
        valid[move, : len(pixels)] = True
    return torch.from_numpy(offsets), torch.from_numpy(valid)


def split_segment(start: Sequence[int], end: Sequence[int], max_step: int = MAX_STEP) -> list[tuple[int, int]]:
    """Integer points from ``start`` to ``end`` (both included) whose moves fit in the local patch.

    The segment is cut into ``n = ceil(max(|dx|, |dy|) / max_step)`` near-equal moves. References are
    rasterised through these points and the expert tracer moves through the same ones, so tracing a
    reference reproduces it pixel for pixel.
    """
    (x0, y0), (x1, y1) = (int(start[0]), int(start[1])), (int(end[0]), int(end[1]))
    dx, dy = x1 - x0, y1 - y0
    n = max(1, math.ceil(max(abs(dx), abs(dy)) / max_step))
    return [(x0 + _round_half_up(dx * i, n), y0 + _round_half_up(dy * i, n)) for i in range(n + 1)]


def _round_half_up(numerator: int, denominator: int) -> int:
    """``round(numerator / denominator)`` with halves rounded up, in exact integer arithmetic."""
    return (2 * numerator + denominator) // (2 * denominator)


def _patch_moves(origin: np.ndarray, delta: np.ndarray, max_step: int) -> tuple[np.ndarray, np.ndarray]:
    """Every segment ``origin -> origin + delta`` (int64 ``[S, 2]``) cut as :func:`split_segment` cuts it,
    all at once: the start ``[K, 2]`` and displacement ``[K, 2]`` of each patch-sized move, in order.

    Move ``k`` of a segment cut into ``n`` goes from ``origin + round(delta (k - 1) / n)`` to
    ``origin + round(delta k / n)`` (halves up), so a zero segment is one zero move.
    """
    cuts = np.maximum(1, -(-np.abs(delta).max(axis=1, initial=0) // max_step))  # ceil, at least one move
    segment = np.repeat(np.arange(len(delta)), cuts)
    k = (np.arange(len(segment)) - np.repeat(np.cumsum(cuts) - cuts, cuts) + 1)[:, None]  # 1..n in a segment
    n, d = cuts[segment, None], delta[segment]
    before = (2 * d * (k - 1) + n) // (2 * n)
    return origin[segment] + before, (2 * d * k + n) // (2 * n) - before


def densify_stroke(points: np.ndarray, max_step: int = MAX_STEP) -> np.ndarray:
    """A stroke's integer points with every move cut to at most ``max_step`` pixels per axis."""
    points = np.asarray(points, dtype=np.int64).reshape(-1, 2)
    starts, moves = _patch_moves(points[:-1], np.diff(points, axis=0), max_step)
    return np.concatenate([points[:1], starts + moves])


def rasterize_strokes(
    strokes: Sequence[np.ndarray],
    canvas_size: int = CANVAS_SIZE,
    thickness: int = LINE_THICKNESS,
    max_step: int = MAX_STEP,
) -> np.ndarray:
    """Draw strokes of integer canvas points with the environment's line model; uint8 {0, 1}.

    Every segment is cut into patch-sized moves (:func:`split_segment`) and each move inks its
    :func:`stamp_table` pixels, clipped to the canvas: the pixels the environment inks for the same
    moves, and ``cv2.line``'s for every move that stays inside the canvas. A one-point stroke is a dot.
    All moves of all strokes are cut and stamped at once in numpy, so fitting a person's drawing
    costs a fraction of a millisecond.
    """
    canvas = np.zeros((canvas_size, canvas_size), np.uint8)
    strokes = [np.asarray(stroke, dtype=np.int64).reshape(-1, 2) for stroke in strokes]
    strokes = [stroke for stroke in strokes if len(stroke)]
    if not strokes:
        return canvas
    points = np.concatenate(strokes)
    stroke_of = np.repeat(np.arange(len(strokes)), [len(stroke) for stroke in strokes])
    within = stroke_of[1:] == stroke_of[:-1]
    origin, delta = points[:-1][within], np.diff(points, axis=0)[within]
    singles = np.array([len(stroke) == 1 for stroke in strokes])
    origin = np.concatenate([origin, points[np.searchsorted(stroke_of, np.flatnonzero(singles))]])
    delta = np.concatenate([delta, np.zeros((int(singles.sum()), 2), np.int64)])  # a dot: the zero move
    starts, moves = _patch_moves(origin, delta, max_step)
    offsets, valid = (table.numpy() for table in stamp_table(2 * max_step + 1, thickness))
    index = encode_action(moves[:, 0], moves[:, 1], 0, 2 * max_step + 1)
    pixels = (starts[:, None, :] + offsets[index])[valid[index]]
    inside = np.all((pixels >= 0) & (pixels < canvas_size), axis=1)
    canvas[pixels[inside, 1], pixels[inside, 0]] = 1
    return canvas


def fit_to_canvas(
    strokes: Sequence[np.ndarray], canvas_size: int = CANVAS_SIZE, margin: int = CANVAS_MARGIN
) -> list[np.ndarray]:
    """Scale float strokes ``[n, 2]`` (any units) into integer canvas points.

    The drawing's bounding box is scaled uniformly (aspect ratio kept) so its longer side spans
    ``canvas_size - 1 - 2 * margin`` pixels, centred on the canvas; points are rounded to the nearest
    pixel and repeated points are dropped (within a stroke).
    """
    parts = [np.asarray(s, dtype=np.float64).reshape(-1, 2) for s in strokes]
    stacked = np.concatenate(parts)
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    extent = float((high - low).max())
    span = canvas_size - 1 - 2 * margin
    scale = span / extent if extent > 0 else 0.0
    offset = (canvas_size - 1 - (high - low) * scale) / 2.0
    pixels = np.floor((stacked - low) * scale + offset + 0.5).astype(np.int64)
    lengths = np.array([len(part) for part in parts])
    ends = np.cumsum(lengths)
    keep = np.ones(len(pixels), bool)  # a stroke's first point, and every point that moves
    keep[1:] = np.any(pixels[1:] != pixels[:-1], axis=1)
    keep[(ends - lengths)[lengths > 0]] = True
    kept_ends = np.concatenate([[0], np.cumsum(keep)])[ends]
    return np.split(pixels[keep], kept_ends[:-1])


# ---------------------------------------------------------------------------------------- packing
def pack_canvas(canvas: torch.Tensor) -> torch.Tensor:
    """Bit-pack binary canvases ``[..., M, M]`` into uint8 ``[..., ceil(M*M/8)]`` (LSB first)."""
    flat = canvas.reshape(*canvas.shape[:-2], -1).to(torch.uint8)
    pad = (-flat.shape[-1]) % 8
    if pad:
        flat = torch.nn.functional.pad(flat, (0, pad))
    bits = flat.reshape(*flat.shape[:-1], -1, 8)
    weights = torch.tensor([1 << i for i in range(8)], dtype=torch.uint8, device=canvas.device)
    return (bits * weights).sum(-1, dtype=torch.uint8)


def unpack_canvas(packed: torch.Tensor, canvas_size: int = CANVAS_SIZE, dtype: torch.dtype = torch.uint8) -> torch.Tensor:
    """Inverse of :func:`pack_canvas`: ``[..., M, M]`` with values in {0, 1}, in ``dtype`` (uint8 by default).

    Each byte is looked up in a 256 x 8 table of its bits (an embedding lookup, about 2.5x faster
    than shifting and masking on CPU), directly in the dtype the caller computes with.
    """
    table = _bit_table(str(packed.device), dtype)
    flat = torch.nn.functional.embedding(packed.long(), table).reshape(*packed.shape[:-1], -1)
    return flat[..., : canvas_size * canvas_size].reshape(*packed.shape[:-1], canvas_size, canvas_size)


def _moved_images(packed: torch.Tensor, dx: int, dy: int, canvas_size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The unpacked canvases ``[B, M, M]`` moved ``dx`` right and ``dy`` down, cut at the edges, and bool
    ``[B]``: whether each kept all its ink."""
    images = unpack_canvas(packed, canvas_size)
    shift = torch.full((len(images),), dx, device=images.device), torch.full((len(images),), dy, device=images.device)
    moved = shift_images(images, *shift)
    return moved, images.sum((1, 2), dtype=torch.int64) == moved.sum((1, 2), dtype=torch.int64)


def shift_images(images: torch.Tensor, dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
    """``images [B, M, M]``, image ``b`` moved ``dx[b]`` pixels right and ``dy[b]`` down, zeros coming in
    and pixels moved past an edge cut."""
    size = images.shape[-1]
    index = torch.arange(size, device=images.device)
    rows, cols = index - dy.unsqueeze(1), index - dx.unsqueeze(1)  # [B, M]: where each pixel comes from
    inside = ((rows >= 0) & (rows < size)).unsqueeze(2) & ((cols >= 0) & (cols < size)).unsqueeze(1)
    batch = torch.arange(len(images), device=images.device).view(-1, 1, 1)
    return images[batch, rows.clamp(0, size - 1).unsqueeze(2), cols.clamp(0, size - 1).unsqueeze(1)] * inside


def keeps_ink(packed: torch.Tensor, dx: int, dy: int, canvas_size: int = CANVAS_SIZE) -> torch.Tensor:
    """bool ``[B]``: whether moving each packed canvas ``dx`` pixels right and ``dy`` down keeps all its ink."""
    return _moved_images(packed, dx, dy, canvas_size)[1]


def translate_packed(packed: torch.Tensor, dx: int, dy: int, canvas_size: int = CANVAS_SIZE) -> torch.Tensor:
    """Packed canvases ``[B, ceil(M*M/8)]`` moved ``dx`` pixels right and ``dy`` down. Refuses, naming the
    rows, canvases whose ink the move would take off the canvas, so a moved canvas holds all of its ink."""
    moved, kept = _moved_images(packed, dx, dy, canvas_size)
    lost = (~kept).nonzero().flatten().tolist()
    if lost:
        raise ValueError(f"moving by ({dx}, {dy}) pixels takes ink off the {canvas_size}x{canvas_size} canvas "
                         f"in rows {lost[:10]}{' ...' if len(lost) > 10 else ''}; expected ink at least "
                         f"{max(abs(dx), abs(dy))} pixels from the edges")
    return pack_canvas(moved)


@functools.cache
def _bit_table(device: str, dtype: torch.dtype) -> torch.Tensor:
    """``[256, 8]``: bit ``i`` (LSB first) of every byte value."""
    values = torch.arange(256, device=device).unsqueeze(1)
    return ((values >> torch.arange(8, device=device)) & 1).to(dtype)


# ------------------------------------------------------------------------------------- similarity
def squared_error(canvas: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """``sum((C - R)^2)`` over the last two dimensions."""
    return (canvas.float() - reference.float()).square().sum((-2, -1))


def similarity(canvas: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Blank-normalised similarity ``1 - sum((C-R)^2) / sum(R^2)`` of ``[..., M, M]`` canvases."""
    ink = reference.float().square().sum((-2, -1)).clamp_min(1.0)
    return 1.0 - squared_error(canvas, reference) / ink


def mse_similarity(canvas: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Plain ``1 - MSE`` similarity, ``1 - sum((C-R)^2) / M^2``."""
    return 1.0 - squared_error(canvas, reference) / (canvas.shape[-1] * canvas.shape[-2])


# ------------------------------------------------------------------------------------- waypoints
def trace_waypoints(
    strokes: Sequence[np.ndarray], start: Sequence[int] | None = None, max_step: int = MAX_STEP
) -> np.ndarray:
    """The pen plan that retraces strokes of integer canvas points with patch-sized moves.

    Returns int64 ``[T, 3]`` rows ``(x, y, pen_down)``: row 0 is the start position (pen up; by
    default the first point of the first stroke), every further row is the pen position after one
    move and whether that move drew. Jumps between strokes are pen-up moves cut like segments.
    This is the waypoint format of evaluation and robot execution (``waypoints.json``).
    """
    first = np.asarray(strokes[0], dtype=np.int64).reshape(-1, 2)[0]
    position = tuple(int(v) for v in (first if start is None else start))
    rows = [(position[0], position[1], 0)]
    for stroke in strokes:
        dense = densify_stroke(stroke, max_step)
        if position != tuple(int(v) for v in dense[0]):
            rows.extend((x, y, 0) for x, y in split_segment(position, dense[0], max_step)[1:])
        if len(dense) == 1:
            rows.append((int(dense[0][0]), int(dense[0][1]), 1))
        rows.extend((int(x), int(y), 1) for x, y in dense[1:])
        position = tuple(int(v) for v in dense[-1])
    return np.asarray(rows, dtype=np.int64)


def waypoints_to_actions(waypoints: np.ndarray, patch_size: int = PATCH_SIZE) -> np.ndarray:
    """Action indices that move the pen along ``waypoints`` (rows ``(x, y, pen_down)``)."""
    waypoints = np.asarray(waypoints, dtype=np.int64)
    dx, dy = np.diff(waypoints[:, 0]), np.diff(waypoints[:, 1])
    half = patch_size // 2
    if len(dx) and (np.abs(dx).max() > half or np.abs(dy).max() > half):
        raise ValueError(f"waypoint moves must stay within +-{half} pixels per axis")
    return encode_action(dx, dy, waypoints[1:, 2], patch_size)
