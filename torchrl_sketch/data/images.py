"""The user's own sketches as :class:`Drawing`: SVG vector files and PNG/JPEG line drawings.

:func:`read_sketch_file` picks the reader from the file suffix (``.ndjson``: a Quick, Draw! file
entry; ``.svg``; ``.png`` / ``.jpg`` / ``.jpeg``). The strokes keep the file's own units (SVG user
units, image pixels; x right, y down as in Quick, Draw!), and like any reference they are later
fitted to the canvas (:func:`torchrl_sketch.canvas.fit_to_canvas`).

- SVG: every shape (``path``, ``polyline``, ``polygon``, ``line``, ``rect``, ``circle``,
  ``ellipse``) after its transforms, parsed by ``svgelements``; each subpath is one stroke, curves
  sampled about every half a percent of the drawing's size.
- Images: grey levels (transparent pixels count as paper), binarised with Otsu's threshold (the
  minority class is the ink, so light-on-dark drawings work too), thinned to one-pixel lines
  (``skimage.morphology.skeletonize``), traced into polylines between line ends and junctions, and
  simplified (Douglas-Peucker, like the simplified Quick, Draw! files).

A file with nothing to draw is an error naming the file.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from torchrl_sketch.data.drawing import Drawing

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
SKETCH_SUFFIXES = (".ndjson", ".svg", *IMAGE_SUFFIXES)
CURVE_SAMPLES_PER_EXTENT = 200  # curve points per drawing extent (about 2 per canvas pixel after fitting)
MIN_INK_CONTRAST = 32  # grey levels between paper and ink below which an image counts as blank
SIMPLIFY_PER_EXTENT = 1.0 / 255.0  # Douglas-Peucker tolerance per image extent (1 unit of the 0..255 format)
MIN_STROKE_PER_EXTENT = 0.01  # traced pieces shorter than this share of the image extent are specks


class EmptySketchError(ValueError):
    """A sketch file with no strokes to draw."""


def read_sketch_file(path: str | Path, index: int = 0) -> Drawing:
    """The drawing in ``path``: entry ``index`` of an ndjson file, an SVG, or a PNG/JPEG line drawing."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sketch file {path} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".ndjson":
        from torchrl_sketch.data.formats import iter_drawings

        drawings = list(iter_drawings(path, limit=index + 1))
        if len(drawings) <= index:
            raise ValueError(f"{path}: sketch.index={index} but the file has {len(drawings)} valid drawings")
        return drawings[index]
    if suffix == ".svg":
        return read_svg(path)
    if suffix in IMAGE_SUFFIXES:
        return read_line_drawing(path)
    raise ValueError(f"{path}: unknown sketch format {path.suffix!r}; expected one of {', '.join(SKETCH_SUFFIXES)}")


# ---------------------------------------------------------------------------------------------- SVG
def read_svg(path: str | Path) -> Drawing:
    """Every shape's outline in an SVG, one stroke per subpath, in user units after transforms."""
    from svgelements import SVG, Close, Line, Move, Shape
    from svgelements import Path as SvgPath

    path = Path(path)
    try:
        document = SVG.parse(str(path))
    except Exception as error:  # svgelements raises XML and value errors of its own
        raise ValueError(f"{path}: cannot parse SVG ({error})") from error
    shapes = [SvgPath(element) for element in document.elements() if isinstance(element, Shape)]
    shapes = [shape for shape in shapes if len(shape) and shape.bbox() is not None]
    if not shapes:
        raise EmptySketchError(f"{path}: the SVG has no path, polyline, polygon, line or shape to draw")
    boxes = np.array([shape.bbox() for shape in shapes], np.float64)
    extent = max(float(boxes[:, 2].max() - boxes[:, 0].min()), float(boxes[:, 3].max() - boxes[:, 1].min()), 1e-9)
    spacing = extent / CURVE_SAMPLES_PER_EXTENT
    strokes = []
    for shape in shapes:
        for subpath in shape.as_subpaths():
            points: list[tuple[float, float]] = []
            for segment in subpath:
                if isinstance(segment, Move):
                    points = _flush(points, strokes)
                    points.append((segment.end.x, segment.end.y))
                elif isinstance(segment, (Line, Close)):
                    if not points:
                        points.append((segment.start.x, segment.start.y))
                    points.append((segment.end.x, segment.end.y))
                else:  # curves and arcs: sample along their length
                    samples = max(2, math.ceil(segment.length() / spacing))
                    curve = [segment.point(t) for t in np.linspace(0.0, 1.0, samples + 1)]
                    if not points:
                        points.append((curve[0].x, curve[0].y))
                    points.extend((p.x, p.y) for p in curve[1:])
            _flush(points, strokes)
    if not strokes:
        raise EmptySketchError(f"{path}: the SVG's shapes have no points to draw")
    return Drawing(strokes=strokes, category=path.stem, key_id=path.name)


def _flush(points: list, strokes: list[np.ndarray]) -> list:
    """Append ``points`` as a stroke (when it has any) and return a fresh list."""
    if points:
        strokes.append(np.asarray(points, dtype=np.float64))
    return []


# ------------------------------------------------------------------------------------------- images
def read_line_drawing(path: str | Path) -> Drawing:
    """A PNG/JPEG line drawing traced into strokes (image pixels, x right, y down)."""
    path = Path(path)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{path}: cannot read the image (expected a PNG or JPEG file)")
    ink = ink_mask(_grey(image), path)
    strokes = trace_strokes(ink)
    if not strokes:
        raise EmptySketchError(f"{path}: no lines found in the image")
    return Drawing(strokes=strokes, category=path.stem, key_id=path.name)


def _grey(image: np.ndarray) -> np.ndarray:
    """uint8 grey levels; transparent pixels become white paper."""
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    if image.ndim == 2:
        return image
    if image.shape[2] == 4:
        alpha = image[..., 3:4].astype(np.float64) / 255.0
        image = (image[..., :3] * alpha + 255.0 * (1.0 - alpha)).astype(np.uint8)
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def ink_mask(grey: np.ndarray, path: Path | str = "image") -> np.ndarray:
    """Boolean ink pixels: Otsu's threshold, the minority class being the ink."""
    if int(grey.max()) - int(grey.min()) < MIN_INK_CONTRAST:
        raise EmptySketchError(f"{path}: the image is blank (grey levels {grey.min()}..{grey.max()}, no lines to trace)")
    _, dark = cv2.threshold(grey, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
    dark = dark > 0
    return dark if dark.mean() <= 0.5 else ~dark


def trace_strokes(ink: np.ndarray) -> list[np.ndarray]:
    """Polylines ``(x, y)`` along the one-pixel skeleton of ``ink``, simplified, specks dropped."""
    from skimage.morphology import skeletonize

    skeleton = skeletonize(ink)
    extent = max(ink.shape)
    tolerance, min_length = SIMPLIFY_PER_EXTENT * extent, MIN_STROKE_PER_EXTENT * extent
    strokes = []
    for pixels in skeleton_paths(skeleton):
        points = pixels[:, ::-1].astype(np.float32)  # (row, column) -> (x, y)
        if len(points) > 1 and np.linalg.norm(np.diff(points, axis=0), axis=1).sum() < min_length:
            continue
        if len(points) == 1 and min_length > 1:
            continue
        simplified = cv2.approxPolyDP(points.reshape(-1, 1, 2), tolerance, False).reshape(-1, 2)
        strokes.append(simplified.astype(np.float64))
    return strokes


_OFFSETS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def skeleton_paths(skeleton: np.ndarray) -> list[np.ndarray]:
    """The skeleton as pixel paths ``[n, 2]`` (row, column): one per run between ends and junctions.

    Pixels are joined to their 8 neighbours, except a diagonal neighbour also reached through an
    orthogonal one (a staircase would otherwise form triangles and false junctions). Every edge is
    walked once: first from line ends and junctions, then around the remaining closed loops.
    """
    on = {(int(r), int(c)) for r, c in zip(*np.nonzero(skeleton))}

    def neighbours(pixel):
        r, c = pixel
        found = []
        for dr, dc in _OFFSETS:
            other = (r + dr, c + dc)
            if other not in on:
                continue
            if dr and dc and ((r + dr, c) in on or (r, c + dc) in on):
                continue
            found.append(other)
        return found

    graph = {pixel: neighbours(pixel) for pixel in sorted(on)}
    walked: set[frozenset] = set()
    paths = []

    def walk(start, step):
        path, previous, current = [start, step], start, step
        walked.add(frozenset((start, step)))
        while len(graph[current]) == 2:
            following = next((n for n in graph[current] if n != previous and frozenset((current, n)) not in walked), None)
            if following is None:
                break
            walked.add(frozenset((current, following)))
            path.append(following)
            previous, current = current, following
        return np.asarray(path)

    for pixel, around in graph.items():
        if not around:
            paths.append(np.asarray([pixel]))
        elif len(around) != 2:
            paths.extend(walk(pixel, n) for n in around if frozenset((pixel, n)) not in walked)
    for pixel, around in graph.items():
        paths.extend(walk(pixel, n) for n in around if frozenset((pixel, n)) not in walked)
    return paths
