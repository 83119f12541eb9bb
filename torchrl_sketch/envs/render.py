"""RGB pictures of sketching episodes for Gymnasium's ``render_mode="rgb_array"`` and ``"human"``.

One picture shows what the agent sees: the reference in light grey, the ink on the canvas (black
where it lies on the reference, orange where it does not) and the pen as a ring, red while the last
move drew and blue while the pen is up. Canvases are scaled up by an integer factor with nearest
neighbour pixels, so every canvas pixel stays a visible square.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

BACKGROUND = (255, 255, 255)
REFERENCE = (200, 200, 200)
INK_ON_REFERENCE = (0, 0, 0)
INK_OFF_REFERENCE = (230, 120, 0)
PEN_DOWN = (220, 0, 0)
PEN_UP = (0, 90, 230)
GRID_GAP = 2
"""Pixels of background between the pictures of a grid."""


def sketch_frames(
    canvas: np.ndarray, reference: np.ndarray, pen: np.ndarray, pen_down: np.ndarray, scale: int = 4
) -> np.ndarray:
    """Pictures of ``n`` environments: uint8 RGB ``[n, M * scale, M * scale, 3]``.

    ``canvas`` and ``reference`` are 0/1 uint8 ``[n, M, M]`` images (``image[y, x]``), ``pen`` integer
    ``[n, 2]`` ``(x, y)`` and ``pen_down`` ``[n]`` (whether the last move drew).
    """
    if scale < 1:
        raise ValueError(f"render scale must be a positive integer, got {scale}")
    ink, on_reference = canvas.astype(bool), reference.astype(bool)
    frames = np.empty((*canvas.shape, 3), np.uint8)
    frames[:] = BACKGROUND
    frames[on_reference] = REFERENCE
    frames[ink & on_reference] = INK_ON_REFERENCE
    frames[ink & ~on_reference] = INK_OFF_REFERENCE
    frames = frames.repeat(scale, axis=1).repeat(scale, axis=2)
    radius = max(3, 2 * scale)
    for frame, (x, y), down in zip(frames, pen, pen_down):
        centre = (int(x) * scale + scale // 2, int(y) * scale + scale // 2)
        cv2.circle(frame, centre, radius, PEN_DOWN if down else PEN_UP, max(1, scale // 2), cv2.LINE_8)
    return frames


def frame_grid(frames: np.ndarray, columns: int | None = None) -> np.ndarray:
    """Tile pictures ``[n, H, W, 3]`` row by row into one uint8 image, ``columns`` wide (default: about square)."""
    count, height, width, _ = frames.shape
    columns = columns or math.ceil(math.sqrt(count))
    rows = math.ceil(count / columns)
    grid = np.empty((rows * (height + GRID_GAP) - GRID_GAP, columns * (width + GRID_GAP) - GRID_GAP, 3), np.uint8)
    grid[:] = BACKGROUND
    for i, frame in enumerate(frames):
        top, left = (i // columns) * (height + GRID_GAP), (i % columns) * (width + GRID_GAP)
        grid[top : top + height, left : left + width] = frame
    return grid


class HumanWindow:
    """A matplotlib window that shows the latest picture, for ``render_mode="human"``."""

    def __init__(self, title: str, fps: int):
        self.title, self.fps = title, fps
        self.figure = None
        self.image = None

    def show(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self.figure is None or not plt.fignum_exists(self.figure.number):
            self.figure, axes = plt.subplots(num=self.title)
            axes.set_axis_off()
            self.image = axes.imshow(frame)
            plt.show(block=False)
        else:
            self.image.set_data(frame)
        self.figure.canvas.draw_idle()
        plt.pause(1.0 / self.fps)

    def close(self) -> None:
        if self.figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self.figure)
            self.figure = None
