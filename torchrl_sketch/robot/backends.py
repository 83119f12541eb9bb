"""Execution backends: a backend takes the robot setup, the waypoints and the output directory.

``robot=kinematic`` plans (IK and timing) and inks where forward kinematics puts the tip;
``robot=sapien`` plans the same way and follows the timed trajectory in SAPIEN. Both write the
arm's files into the output directory (``trajectory.json`` in the layout of ROS 2
``trajectory_msgs/JointTrajectory``, ``joint_trajectory.csv``, ``end_effector_path.csv``,
``board.json``; SAPIEN adds ``execution.npz`` and the videos) and return what ``execute`` compares
with the commanded canvas: the executed canvas, its high-resolution image and the metrics.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchrl_sketch.robot import outputs
from torchrl_sketch.robot.gridmap import Gridmap
from torchrl_sketch.robot.setup import Plan, RobotSetup

log = logging.getLogger(__name__)


@dataclass
class BackendResult:
    """``canvas`` uint8 ``[M, M]`` executed sketch, ``image`` uint8 ``[S, S]`` (255 = ink), ``metrics``."""

    canvas: np.ndarray
    image: np.ndarray
    metrics: dict


def kinematic_ink(tips: np.ndarray, gridmap: Gridmap, threshold: float) -> list[np.ndarray]:
    """Ink polylines (canvas units) of a tip path: runs of consecutive points within ``threshold`` of the board."""
    xy, height = gridmap.to_canvas(tips)
    strokes, current = [], []
    for point, touching in zip(xy, height < threshold):
        if touching:
            current.append(point)
        elif current:
            strokes.append(np.asarray(current))
            current = []
    if current:
        strokes.append(np.asarray(current))
    return strokes


def plan_and_record(setup: RobotSetup, waypoints: np.ndarray, out_dir: Path) -> tuple[Plan, dict]:
    """Plan the waypoints, write the plan's files and return it with its metrics."""
    plan = setup.plan(waypoints)
    ik, trajectory = plan.ik, plan.trajectory
    log.info("IK (%s): %d targets in %.3f s, max error %.3f mm, max joint step along the sketch %.2f deg; "
             "trajectory %.1f s", setup.spec.name, len(plan.targets), plan.ik_seconds, ik.max_position_error * 1e3,
             plan.joint_step_deg, trajectory.duration)
    trajectory.write_json(out_dir / "trajectory.json")
    outputs.write_end_effector_csv(out_dir / "end_effector_path.csv", plan.states, plan.targets, plan.reached, setup.gridmap)
    outputs.write_joint_csv(out_dir / "joint_trajectory.csv", ik.q.detach().numpy(), setup.arm.joint_names)
    (out_dir / "board.json").write_text(json.dumps(setup.board, indent=2))
    speed = np.abs(trajectory.velocities).max(0)
    acceleration = np.abs(trajectory.accelerations).max(0)
    metrics = {
        "path_points": int(len(plan.targets)),
        "ik_seconds": plan.ik_seconds,
        "ik_max_error_m": ik.max_position_error,
        "ik_max_tilt_deg": float(ik.tilt_deg.max()),
        "ik_max_joint_step_deg": plan.joint_step_deg,  # between neighbouring targets of the sketch
        "trajectory_s": trajectory.duration,
        "trajectory_points": int(len(trajectory.times)),
        "trajectory_speed_ratio": float((speed / setup.spec.max_speed).max()),
        "trajectory_acceleration_ratio": float((acceleration / setup.spec.max_acceleration).max()),
    }
    return plan, metrics


def kinematic(setup: RobotSetup, waypoints: np.ndarray, out_dir: Path, progress: Callable[[str], None]) -> BackendResult:
    """IK and timing only: the executed sketch is where forward kinematics of the IK solution puts the tip.

    The tip is taken at the path's own points (one per move), not at those split into long moves,
    so that a move is inked as the canvas draws it.
    """
    from torchrl_sketch.robot.scene import rasterize_ink, rasterize_ink_image

    plan, metrics = plan_and_record(setup, waypoints, out_dir)
    progress("kinematics")
    ink = kinematic_ink(plan.reached[~plan.split], setup.gridmap, setup.ink_threshold)
    size = setup.gridmap.canvas_size
    return BackendResult(rasterize_ink(ink, size, tolerance=0.0), rasterize_ink_image(ink, size, setup.image_size), metrics)


def sapien(setup: RobotSetup, waypoints: np.ndarray, out_dir: Path, progress: Callable[[str], None]) -> BackendResult:
    """The timed trajectory followed in SAPIEN: ink, tracking, contacts, collisions and (with Vulkan) the video."""
    from torchrl_sketch.robot.scene import DrawingScene
    from torchrl_sketch.robot.tracking import execution_metrics

    plan, metrics = plan_and_record(setup, waypoints, out_dir)
    progress("simulating")
    scene = DrawingScene(setup.gridmap, setup.sim, setup.spec)
    log.info("SAPIEN: %s", scene.render_note)
    start = time.perf_counter()
    execution = scene.execute(plan.trajectory)
    metrics["sim_wall_seconds"] = time.perf_counter() - start
    metrics["sim_time_s"] = execution.duration
    metrics["rendered"] = execution.rendered
    metrics["render_note"] = execution.render_note
    metrics.update(execution_metrics(execution, plan.targets, setup.on_board(plan.targets), setup.gridmap,
                                     setup.ink_threshold, setup.spec.max_speed_deg_s))
    np.savez_compressed(
        out_dir / "execution.npz", times=execution.times, q_command=execution.q_command, q_actual=execution.q_actual,
        qvel=execution.qvel, tip=execution.tip, inking=execution.inking, segment=execution.segment,
    )
    if execution.frames:
        start = time.perf_counter()
        metrics.update(outputs.save_video(execution.frames, out_dir, setup.sim.camera_fps))
        metrics["frames"] = len(execution.frames)
        metrics["frame_size"] = list(execution.frames[0].shape[1::-1])
        metrics["render_seconds"] = execution.render_seconds
        metrics["render_ms_per_frame"] = 1e3 * execution.render_seconds / len(execution.frames)
        metrics["video_write_seconds"] = time.perf_counter() - start
    return BackendResult(execution.canvas, execution.image, metrics)


BACKENDS: dict[str, Callable[[RobotSetup, np.ndarray, Path, Callable[[str], None]], BackendResult]] = {
    "kinematic": kinematic,
    "sapien": sapien,
}
"""``robot.name`` -> the backend that executes a run's waypoints."""
