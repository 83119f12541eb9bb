"""The robot cartesian gridmap (paper Eq. 7): canvas pen positions -> marker-tip targets on a whiteboard.

The paper centres an ``11 x 11 x 2`` grid of cells ``l1 x l1 x l2`` on the current end-effector
position and moves by ``P_cartesian = P_current + p_agent * l1``; the second layer (pen up) sits
``l2`` off the surface. Summing those relative moves from the start point equals mapping every
absolute canvas position through one affine map, which is what :meth:`Gridmap.targets` does (and
:meth:`Gridmap.step` is Eq. 7 literally).

Orientation (the arm's base frame, e.g. X forward, Y left, Z up). The drawing is read by someone
looking at the drawn face, the way the robot looks at it: ``right = normalize(up x normal)`` and
``down = right x normal``, with the normal out of the drawn face. For an upright board facing the
robot (normal -X, up +Z) canvas right is the robot's right (-Y) and canvas down is down (-Z); for a
flat board (normal +Z, up +X, away from the robot) canvas down points back towards the robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _unit(vector, name: str) -> np.ndarray:
    vector = np.asarray(vector, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(vector))
    if norm < 1e-9:
        raise ValueError(f"{name} must be a non-zero 3-vector, got {vector.tolist()}")
    return vector / norm


@dataclass(frozen=True)
class Whiteboard:
    """A flat board in the arm's base frame.

    ``centre`` is the centre of the drawing area on the drawn surface; ``normal`` points out of the
    drawn face (towards the robot); ``up`` fixes the board's roll (canvas up); ``size`` (width,
    height) and ``thickness`` are the physical board in metres. The values are the composed ``board``
    node (``conf/board/``: the arm's own pose, or one that ``board=auto`` found).
    """

    centre: tuple[float, float, float]
    normal: tuple[float, float, float]
    up: tuple[float, float, float]
    size: tuple[float, float]
    thickness: float

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit vectors ``(right, down, normal)`` of the drawn face, as seen by a viewer facing it."""
        normal = _unit(self.normal, "board.normal")
        right = np.cross(_unit(self.up, "board.up"), normal)
        if np.linalg.norm(right) < 1e-6:
            raise ValueError(f"board.up {list(self.up)} must not be parallel to board.normal {list(self.normal)}")
        right /= np.linalg.norm(right)
        return right, np.cross(right, normal), normal


@dataclass(frozen=True)
class Gridmap:
    """Eq. 7 on a whiteboard: ``cell_size`` is l1 (m per canvas pixel), ``pen_lift`` is l2 (m).

    The canvas centre ``((M - 1) / 2, (M - 1) / 2)`` maps to ``board.centre``; the drawing area is
    ``M * cell_size`` square. The values are ``robot.gridmap`` of ``conf/robot/kinematic.yaml``.
    """

    board: Whiteboard
    cell_size: float
    pen_lift: float
    canvas_size: int

    def __post_init__(self):
        if self.cell_size <= 0 or self.pen_lift <= 0:
            raise ValueError(f"gridmap cell_size (l1) and pen_lift (l2) must be > 0, got {self.cell_size}, {self.pen_lift}")

    @property
    def drawing_size(self) -> float:
        """Side of the square drawing area on the board, metres."""
        return self.canvas_size * self.cell_size

    @property
    def approach(self) -> np.ndarray:
        """Direction the marker points when drawing: into the board."""
        return -self.board.axes()[2]

    def targets(self, pen_states: np.ndarray) -> np.ndarray:
        """Tip targets ``[N, 3]`` for rows ``(x, y, on_board)``: on the surface, or ``l2`` off it."""
        pen_states = np.asarray(pen_states, dtype=np.float64).reshape(-1, 3)
        right, down, normal = self.board.axes()
        centre = (self.canvas_size - 1) / 2.0
        offset_x = (pen_states[:, 0:1] - centre) * self.cell_size
        offset_y = (pen_states[:, 1:2] - centre) * self.cell_size
        lift = (1.0 - pen_states[:, 2:3]) * self.pen_lift
        return np.asarray(self.board.centre) + offset_x * right + offset_y * down + lift * normal

    def step(self, current: np.ndarray, dx: int, dy: int, pen_down: int) -> np.ndarray:
        """Eq. 7: the target after one agent move ``(dx, dy, pen_down)`` from the tip at ``current``."""
        right, down, normal = self.board.axes()
        on_plane = np.asarray(current, dtype=np.float64) - np.dot(np.asarray(current) - self.board.centre, normal) * normal
        return on_plane + (dx * right + dy * down) * self.cell_size + (0 if pen_down else self.pen_lift) * normal

    def to_canvas(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inverse map: continuous canvas ``(x, y)`` ``[N, 2]`` and signed height above the surface ``[N]``."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        right, down, normal = self.board.axes()
        relative = points - np.asarray(self.board.centre)
        centre = (self.canvas_size - 1) / 2.0
        xy = np.stack([relative @ right, relative @ down], axis=1) / self.cell_size + centre
        return xy, relative @ normal


def pen_path(waypoints: np.ndarray) -> np.ndarray:
    """The marker's path for canvas waypoints: rows ``(x, y, on_board)`` with vertical pen lifts.

    ``waypoints`` rows ``(x, y, pen_down)`` say whether the move *into* a row draws. A drawing move
    must start with the marker on the board, and a pen-up move must lift first, so a change of pen
    state inserts a row at the previous position with the new state (lift or touch down in place).
    Row 0 (the start) is lifted.
    """
    waypoints = np.asarray(waypoints, dtype=np.int64).reshape(-1, 3)
    if len(waypoints) == 0:
        raise ValueError("waypoints must have at least one row (x, y, pen_down)")
    rows = [(int(waypoints[0, 0]), int(waypoints[0, 1]), 0)]
    for x, y, pen_down in waypoints[1:]:
        if int(pen_down) != rows[-1][2]:
            rows.append((rows[-1][0], rows[-1][1], int(pen_down)))
        rows.append((int(x), int(y), int(pen_down)))
    return np.asarray(rows, dtype=np.int64)

