"""IK for a whole sketch: batched solver vs pytorch-kinematics' PseudoInverseIK one waypoint at a time.

``python -m torchrl_sketch.bench ik [--json FILE] [--arm teo] [--category flower] [--index 0] [--waypoints 150]``

A real Quick, Draw! drawing is traced (``canvas.fit_to_canvas`` + ``canvas.trace_waypoints``), turned
into the marker's path (``gridmap.pen_path``: pen lifts and touch-downs in place), mapped onto the
arm's whiteboard and cut or padded (last point repeated) to ``--waypoints`` targets. The batched
solver (:func:`solve_path`, seed included) solves them all at once; the baseline runs
``pk.PseudoInverseIK`` with its default settings on each target in turn, warm-started from the previous
solution, with the marker held exactly perpendicular to the board (a fixed goal orientation).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pytorch_kinematics as pk
import torch

from torchrl_sketch import canvas as cv
from torchrl_sketch.robot.gridmap import pen_path
from torchrl_sketch.robot.kinematics import solve_path


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m torchrl_sketch.bench ik", description=__doc__)
    p.add_argument("--category", default="flower", help="Quick, Draw! category of the drawing")
    p.add_argument("--index", type=int, default=0, help="drawing index in the category file")
    p.add_argument("--arm", default="teo", help="the arm of conf/arm/")
    p.add_argument("--waypoints", type=int, default=150, help="number of marker targets solved")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    p.add_argument("--repeats", type=int, default=3, help="batched timing: best of this many runs")
    return p


def _sketch_targets(arm: str, category: str, index: int, count: int):
    from torchrl_sketch.config import compose_config
    from torchrl_sketch.data import load_category
    from torchrl_sketch.robot.setup import build

    cfg = compose_config("execute", ["robot=kinematic", f"arm={arm}"])
    drawing = load_category(cfg.data.root, category, limit=index + 1)[index]
    path = pen_path(cv.trace_waypoints(cv.fit_to_canvas(drawing.strokes)))
    path = np.concatenate([path[:count], np.repeat(path[-1:], max(0, count - len(path)), axis=0)])
    setup = build(cfg)
    return setup, setup.gridmap.targets(path), f"{category} #{index} ({drawing.key_id})"


def _perpendicular_rotation(rotation: torch.Tensor, approach: torch.Tensor) -> torch.Tensor:
    """``rotation`` turned minimally so its z axis equals ``approach``."""
    z = approach / approach.norm()
    x = rotation[:, 0] - (rotation[:, 0] @ z) * z
    x = x / x.norm()
    return torch.stack([x, torch.linalg.cross(z, x), z], dim=1)


def run(args) -> dict:
    torch.set_num_threads(args.threads)
    setup, targets, label = _sketch_targets(args.arm, args.category, args.index, args.waypoints)
    arm, gridmap, ik_config = setup.arm, setup.gridmap, setup.ik
    targets_t = torch.as_tensor(targets)
    approach = torch.as_tensor(gridmap.approach)

    solve_path(arm, targets_t[:4], approach, ik_config)  # warm-up (allocations, caches)
    batched_s = float("inf")
    for _ in range(args.repeats):
        start = time.perf_counter()
        result = solve_path(arm, targets_t, approach, ik_config)
        batched_s = min(batched_s, time.perf_counter() - start)

    goal = torch.eye(4, dtype=arm.dtype).repeat(len(targets_t), 1, 1)
    goal[:, :3, :3] = _perpendicular_rotation(arm.forward(result.q[:1])[0, :3, :3], approach)
    goal[:, :3, 3] = targets_t
    limits = torch.stack([arm.lower, arm.upper], dim=1)
    q_previous = result.q[:1].clone()
    sequential_q = []
    start = time.perf_counter()
    for k in range(len(targets_t)):
        solver = pk.PseudoInverseIK(arm.chain, retry_configs=q_previous, joint_limits=limits)
        solution = solver.solve(pk.Transform3d(matrix=goal[k : k + 1], dtype=arm.dtype))
        q_previous = solution.solutions[0, :1]
        sequential_q.append(q_previous[0])
    sequential_s = time.perf_counter() - start
    sequential_q = torch.stack(sequential_q)
    sequential_error = (arm.forward(sequential_q)[:, :3, 3] - targets_t).norm(dim=-1)
    sequential_step = float(torch.rad2deg((sequential_q[1:] - sequential_q[:-1]).abs().max()))

    figures = {
        "ik": {
            "arm": arm.name,
            "sketch": label,
            "waypoints": len(targets_t),
            "batched_s": batched_s,
            "sequential_s": sequential_s,
            "speedup": sequential_s / batched_s,
            "max_err_m": result.max_position_error,
            "within_1mm": int((result.position_error <= 1e-3).sum()),
            "max_tilt_deg": float(result.tilt_deg.max()),
            "max_joint_step_deg": result.max_joint_step_deg,
            "sequential_max_err_m": float(sequential_error.max()),
            "sequential_within_1mm": int((sequential_error <= 1e-3).sum()),
            "sequential_max_joint_step_deg": sequential_step,
            "threads": args.threads,
        }
    }
    f = figures["ik"]
    print(f"IK ({arm.name}) on {label}: {f['waypoints']} marker targets")
    print(f"  batched     {f['batched_s'] * 1e3:8.1f} ms  max error {f['max_err_m'] * 1e3:.3f} mm  "
          f"within 1 mm {f['within_1mm']}/{f['waypoints']}  max joint step {f['max_joint_step_deg']:.2f} deg  max tilt {f['max_tilt_deg']:.1f} deg")
    print(f"  sequential  {f['sequential_s'] * 1e3:8.1f} ms  max error {f['sequential_max_err_m'] * 1e3:.3f} mm  "
          f"within 1 mm {f['sequential_within_1mm']}/{f['waypoints']}  max joint step {f['sequential_max_joint_step_deg']:.2f} deg  (PseudoInverseIK, perpendicular)")
    print(f"  speedup     {f['speedup']:.1f}x")
    return figures
