"""``board=auto``: a whiteboard pose in front of the arm where the whole drawing area is reachable.

Candidates are board centres on a grid (``board.search.step``) in the arm's search region of each
orientation it allows (``arm.board.search_regions``): ``vertical`` boards stand facing the arm
(normal -X, canvas up +Z), ``horizontal`` ones lie flat (normal +Z, canvas up +X, away from the base). A candidate whose board would come nearer the base's
vertical axis than ``arm.board.base_clearance`` is dropped before any IK. For the others the checked
points are the corners, edge midpoints and centre of the drawing area grown by ``board.search.margin``,
the corners lifted by the pen lift, and the retreat point; all are solved in one batch from the
candidate's centre solution (itself the best of ``board.search.restarts`` starts), with the marker
inside the IK tilt cone narrowed by ``board.search.tilt_margin_deg`` (candidates whose centre is out
of reach are dropped first). Orientations are tried in the order the arm lists them; in the first
with a candidate where every point is met, the candidate deepest inside the reachable set wins
(farthest, up to two grid steps, from a candidate that fails), then the one nearest the middle of the
search region. When no candidate fits, the error names the one that came closest and which of its
points it missed by how much.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import torch

from torchrl_sketch.robot.gridmap import Whiteboard
from torchrl_sketch.robot.kinematics import Arm, IKConfig, _evaluate, _lm_iterations

ORIENTATIONS = {  # normal, canvas up
    "vertical": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "horizontal": ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
}
CORNERS = {"top-left": (-1, -1), "top": (0, -1), "top-right": (1, -1), "left": (-1, 0), "centre": (0, 0),
           "right": (1, 0), "bottom-left": (-1, 1), "bottom": (0, 1), "bottom-right": (1, 1)}


class BoardPlacementError(ValueError):
    """No candidate board pose lets the arm reach the whole drawing area."""


@dataclass
class BoardPlacement:
    """The pose found, how comfortably the arm reaches it and what the search cost."""

    board: Whiteboard
    orientation: str
    joint_margin: float
    candidates: int
    feasible: int
    seconds: float

    def record(self) -> dict:
        return {"orientation": self.orientation, "joint_limit_margin": round(self.joint_margin, 4),
                "candidates": self.candidates, "feasible": self.feasible, "search_seconds": round(self.seconds, 3)}

    def describe(self) -> str:
        return (f"{self.orientation} board, centre {np.round(self.board.centre, 3).tolist()} m, normal "
                f"{list(self.board.normal)}, up {list(self.board.up)} ({self.feasible} of {self.candidates} candidates "
                f"reachable, joint-limit margin {self.joint_margin:.2f}, {self.seconds:.1f} s)")


def check_points(board: Whiteboard, half: float, pen_lift: float, retreat: float) -> tuple[list[str], np.ndarray]:
    """Names and positions ``[P, 3]`` of the points a board must offer the marker (half side ``half``)."""
    right, down, normal = board.axes()
    centre = np.asarray(board.centre)
    names, points = [], []
    for name, (x, y) in CORNERS.items():
        names.append(f"{name} corner" if "-" in name else ("centre" if name == "centre" else f"{name} edge"))
        points.append(centre + half * (x * right + y * down))
    for name, (x, y) in CORNERS.items():
        if "-" in name:
            names.append(f"{name} corner lifted")
            points.append(centre + half * (x * right + y * down) + pen_lift * normal)
    if retreat > 0:
        names.append("retreat point")
        points.append(centre + retreat * normal)
    return names, np.asarray(points)


def candidate_boards(region: dict, orientation: str, size: tuple[float, float], thickness: float, step: float,
                     base_clearance: float) -> list[tuple[Whiteboard, np.ndarray]]:
    """The board poses of one search grid that keep ``base_clearance`` from the base's vertical axis.

    Each comes with its integer grid cell (for the distance to failing neighbours).
    """
    normal, up = ORIENTATIONS[orientation]
    low, high = np.asarray(region["min"], float), np.asarray(region["max"], float)
    counts = np.floor((high - low) / step + 1e-9).astype(int) + 1
    boards = []
    for cell in np.stack(np.meshgrid(*[np.arange(n) for n in counts], indexing="ij"), -1).reshape(-1, 3):
        board = Whiteboard(tuple(np.round(low + cell * step, 6).tolist()), normal, up, tuple(size), thickness)
        if _distance_to_base_axis(board) >= base_clearance:
            boards.append((board, cell))
    return boards


def _distance_to_base_axis(board: Whiteboard) -> float:
    """Horizontal distance from the base's vertical axis (x = y = 0) to the nearest point of the board."""
    right, down, _ = board.axes()
    corners = [np.asarray(board.centre) + sx * board.size[0] / 2 * right + sy * board.size[1] / 2 * down
               for sx in (-1, 1) for sy in (-1, 1)]
    xy = np.asarray(corners)[:, :2]
    # the board's footprint is a segment (vertical board) or a rectangle (horizontal): nearest point to the origin
    if abs(board.axes()[2][2]) > 0.5:  # flat: inside the rectangle -> 0
        lo, hi = xy.min(0), xy.max(0)
        return float(np.linalg.norm(np.clip(np.zeros(2), lo, hi)))
    a, b = xy.min(0), xy.max(0)
    t = np.clip(-(a @ (b - a)) / max(float((b - a) @ (b - a)), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(a + t * (b - a)))


def place_board(arm: Arm, arm_board: dict, board: dict, ik: IKConfig, retreat: float, cell_size: float,
                pen_lift: float, canvas_size: int) -> BoardPlacement:
    """Search a board pose for ``arm`` (see the module docstring); raises :class:`BoardPlacementError`."""
    start = time.perf_counter()
    search = board["search"]
    half = canvas_size * cell_size / 2 + search["margin"]
    config = dataclasses.replace(ik, iterations=int(search["iterations"]),
                                 max_tilt_deg=ik.max_tilt_deg - search["tilt_margin_deg"])
    tried, closest = 0, None
    for orientation, region in arm_board["search_regions"].items():
        boards = candidate_boards(region, orientation, board["size"], board["thickness"], search["step"],
                                  arm_board["base_clearance"])
        if not boards:
            continue
        tried += len(boards)
        names, error, excess, reachable, margin = _check_boards(arm, [b for b, _ in boards], half, pen_lift, retreat,
                                                                config, int(search["restarts"]), ik.seed)
        feasible = reachable.all(1)
        if not bool(feasible.any()):
            misses = (~reachable).sum(1) * 1e3 + error.amax(1)  # fewest missed points, then the smallest miss
            c = int(misses.argmin())
            if closest is None or float(misses[c]) < closest[0]:
                closest = (float(misses[c]), orientation, boards[c][0], names, error[c], excess[c])
            continue
        cells = np.stack([cell for _, cell in boards])
        failing = cells[~feasible.numpy()]
        depth = np.full(len(boards), 2.0)
        if len(failing):
            depth = np.minimum(depth, np.linalg.norm(cells[:, None] - failing[None], axis=-1).min(1))
        middle = (np.asarray(region["min"]) + np.asarray(region["max"])) / 2
        offset = np.linalg.norm(np.asarray([b.centre for b, _ in boards]) - middle, axis=1)
        best = max(np.flatnonzero(feasible.numpy()), key=lambda c: (depth[c], -offset[c]))
        return BoardPlacement(boards[best][0], orientation, float(margin[best]), tried, int(feasible.sum()),
                              time.perf_counter() - start)
    if closest is None:
        raise BoardPlacementError(
            f"board=auto for arm={arm.name}: no candidate in arm.board.search_regions keeps "
            f"arm.board.base_clearance={arm_board['base_clearance']} m from the base")
    raise BoardPlacementError(_unplaceable(arm, tried, closest, half, search, config))


def _check_boards(arm: Arm, boards: list[Whiteboard], half: float, pen_lift: float, retreat: float,
                  config: IKConfig, restarts: int, seed: int):
    """IK of every checked point of every board: names, miss (m), tilt excess (deg), reached ``[C, P]``, joint margin ``[C]``."""
    names, points = zip(*(check_points(b, half, pen_lift, retreat) for b in boards))
    names = names[0]
    points = torch.as_tensor(np.stack(points), dtype=arm.dtype)  # [C, P, 3]
    approach = torch.as_tensor(np.stack([-b.axes()[2] for b in boards]), dtype=arm.dtype)  # [C, 3]
    count, per_board = points.shape[:2]

    # 1. every candidate's centre from several starts: the home posture and random postures
    generator = torch.Generator().manual_seed(seed)
    starts = arm.lower + (arm.upper - arm.lower) * torch.rand(restarts, arm.dof, generator=generator, dtype=arm.dtype)
    starts[0] = arm.home
    centre_targets = points[:, names.index("centre")].repeat_interleave(restarts, 0)
    centre_approach = approach.repeat_interleave(restarts, 0)
    q0, _ = _lm_iterations(arm, starts.repeat(count, 1), centre_targets, centre_approach, config,
                           torch.ones(count * restarts, dtype=torch.bool))
    _, _, _, reached = _evaluate(arm, q0, centre_targets, centre_approach, config)
    score = torch.where(reached, _joint_margin(arm, q0), -1.0).reshape(count, restarts)
    centre_q = q0.reshape(count, restarts, arm.dof)[torch.arange(count), score.argmax(1)]  # [C, dof]

    # 2. all checked points of the candidates whose centre is reachable, from that centre solution
    q = centre_q.repeat_interleave(per_board, 0)
    targets, approaches = points.reshape(-1, 3), approach.repeat_interleave(per_board, 0)
    centre_reached = reached.reshape(count, restarts).any(1)
    q, _ = _lm_iterations(arm, q, targets, approaches, config, centre_reached.repeat_interleave(per_board), posture=q.clone())
    error, _, excess, reachable = _evaluate(arm, q, targets, approaches, config)
    error, excess, reachable = (t.reshape(count, per_board) for t in (error, excess, reachable))
    reachable = reachable & centre_reached.unsqueeze(1)
    return names, error, excess, reachable, _joint_margin(arm, q).reshape(count, per_board).amin(1)


def _joint_margin(arm: Arm, q: torch.Tensor) -> torch.Tensor:
    """Per row, the smallest distance of any joint to its nearer limit, as a fraction of its range."""
    return torch.minimum(q - arm.lower, arm.upper - q).div(arm.upper - arm.lower).amin(-1)


def _unplaceable(arm: Arm, tried: int, closest: tuple, half: float, search: dict, config: IKConfig) -> str:
    """Why no board fits: the closest candidate and the points it misses, by how much."""
    _, orientation, board, names, error, excess = closest
    misses = [f"{names[p]} by {float(error[p]) * 1e3:.1f} mm"
              + (f" (marker {float(excess[p]):.1f} deg outside the tilt cone)" if float(excess[p]) > config.tilt_tolerance_deg else "")
              for p in range(len(names))
              if float(error[p]) > config.position_tolerance or float(excess[p]) > config.tilt_tolerance_deg]
    return (f"board=auto: no board pose lets {arm.spec.description} reach the whole drawing area "
            f"({2 * half * 1e3:.0f} mm square including the {search['margin'] * 1e3:.0f} mm margin, marker within "
            f"{config.max_tilt_deg:g} deg of the normal) among {tried} candidates of arm.board.search_regions. "
            f"The closest, a {orientation} board centred at {np.round(board.centre, 3).tolist()} m, is out of reach at: "
            f"{', '.join(misses)}. Widen arm.board.search_regions, allow another orientation, or shrink the drawing "
            "(robot.gridmap.cell_size).")
