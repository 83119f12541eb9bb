"""How well the simulated marker followed the commanded path, in millimetres, and what it touched.

The commanded path is the polyline of the gridmap targets; a segment between two targets on the
board is a drawing segment. While the robot follows a drawing segment (or holds at the end with the
pen down) the pen is down, and the tracking error is the distance from the simulated tip to the
drawing segments near the one being followed (that one and two either side, so that a corner the
tip cuts slightly late is measured against the path it is still on, not against a far-away stroke).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from torchrl_sketch.robot.gridmap import Gridmap
from torchrl_sketch.robot.scene import Execution

NEIGHBOUR_SEGMENTS = 2


def pen_down_steps(execution: Execution, on_board: np.ndarray) -> np.ndarray:
    """Per physics step: is the robot following a drawing segment (or holding on the board at the end)?"""
    drawing = np.append(on_board[:-1] & on_board[1:], on_board[-1])
    return drawing[execution.segment]


def tracking_errors(execution: Execution, targets: np.ndarray, on_board: np.ndarray) -> np.ndarray:
    """Tip-to-commanded-path distance (m) of every pen-down step, in step order."""
    targets = np.asarray(targets, np.float64)
    down = pen_down_steps(execution, on_board)
    drawing = np.flatnonzero(on_board[:-1] & on_board[1:])
    if not down.any():
        return np.zeros(0)
    if len(drawing) == 0:  # a single dot: the tip should stay on that point
        return np.linalg.norm(execution.tip[down] - targets[execution.segment[down]], axis=-1)
    tips, segments = execution.tip[down], execution.segment[down]
    errors = np.empty(len(tips))
    offsets = np.arange(-NEIGHBOUR_SEGMENTS, NEIGHBOUR_SEGMENTS + 1)
    for start in range(0, len(tips), 4096):
        chunk = slice(start, start + 4096)
        # the drawing segments around each step's own segment (clipped to the drawing ones)
        position = np.clip(np.searchsorted(drawing, segments[chunk]), 0, len(drawing) - 1)
        window = drawing[np.clip(position[:, None] + offsets[None], 0, len(drawing) - 1)]
        starts, ends = targets[window], targets[window + 1]
        direction = ends - starts
        length2 = np.maximum((direction**2).sum(-1), 1e-18)
        t = np.clip(((tips[chunk, None] - starts) * direction).sum(-1) / length2, 0.0, 1.0)
        errors[chunk] = np.linalg.norm(tips[chunk, None] - (starts + t[..., None] * direction), axis=-1).min(-1)
    return errors


def execution_metrics(
    execution: Execution, targets: np.ndarray, on_board: np.ndarray, gridmap: Gridmap, ink_threshold: float,
    joint_speed_limit_deg: Sequence[float],
) -> dict:
    """``metrics.json`` figures of one simulated drawing: tracking, contact, penetration, speeds, collisions.

    ``joint_speed_limit_deg`` holds the arm's speed limit of every joint (deg/s).
    """
    errors = tracking_errors(execution, targets, on_board)
    down = pen_down_steps(execution, on_board)
    _, height = gridmap.to_canvas(execution.tip)
    speed = np.rad2deg(np.abs(execution.qvel))
    limits = np.asarray(joint_speed_limit_deg, np.float64)
    board = [c for c in execution.contacts if c.obstacle == "board"]
    fixed = [c for c in execution.contacts if c.obstacle == "fixed links"]
    collisions = [c for c in execution.contacts if c.collides]
    return {
        "tracking_error_max_mm": float(errors.max() * 1e3) if len(errors) else 0.0,
        "tracking_error_mean_mm": float(errors.mean() * 1e3) if len(errors) else 0.0,
        "tracking_error_p99_mm": float(np.percentile(errors, 99) * 1e3) if len(errors) else 0.0,
        "pen_down_seconds": float(down.sum()) * float(execution.times[0]) if len(execution.times) else 0.0,  # times[0] = one timestep
        "pen_contact_ratio": float((height[down] < ink_threshold).mean()) if down.any() else 1.0,
        "max_penetration_mm": float(max(0.0, -height.min()) * 1e3) if len(height) else 0.0,
        "max_joint_speed_deg_s": float(speed.max()) if len(speed) else 0.0,
        "max_joint_speed_per_joint_deg_s": speed.max(0).round(2).tolist() if len(speed) else [],
        "joint_speed_limit_deg_s": limits.round(2).tolist(),
        "joint_speed_ratio": float((speed / limits).max()) if len(speed) else 0.0,
        "collisions": len(collisions),
        "collision_pairs": [f"{c.link} - {c.obstacle} ({c.separation * 1e3:.1f} mm at {c.time:.2f} s)" for c in collisions],
        "min_clearance_board_mm": _clearance_mm(board),
        "min_clearance_board_link": board[0].link if board else None,
        "min_clearance_fixed_links_mm": _clearance_mm(fixed),  # the arm's base / a humanoid's trunk
        "min_clearance_fixed_links_link": fixed[0].link if fixed else None,
    }


def _clearance_mm(contacts) -> float | None:
    """Smallest separation (mm) among reported pairs; ``None`` when none came within the contact offset."""
    return float(min(c.separation for c in contacts) * 1e3) if contacts else None
