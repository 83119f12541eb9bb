"""TEO executing strokes in SAPIEN 3: speed limits, ink on the board, camera frames."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchrl_sketch import canvas as cv
from torchrl_sketch.execute import commanded_canvas
from torchrl_sketch.robot.gridmap import Gridmap, Whiteboard, pen_path
from torchrl_sketch.robot.kinematics import TeoArm, solve_path
from torchrl_sketch.robot.scene import DrawingScene, SimConfig, interpolate_trajectory, render_device_available

torch.set_num_threads(1)
GRIDMAP = Gridmap(Whiteboard(centre=(0.60, -0.40, 0.205)), cell_size=0.003, pen_lift=0.02)


def _plan(waypoints: np.ndarray):
    states = pen_path(waypoints)
    targets = GRIDMAP.targets(states)
    result = solve_path(TeoArm(), torch.as_tensor(targets), torch.as_tensor(GRIDMAP.approach))
    return result.q.numpy(), targets


def test_interpolation_respects_joint_speed_limit():
    q = np.deg2rad([[0, 0, 0, 0, 0, 0], [-30, 5, 0, -20, 10, 0], [-31, 5, 0, -20, 10, 0]])
    timestep, limit = 0.002, math.radians(50)
    targets, velocities = interpolate_trajectory(q, timestep, limit)
    assert np.allclose(targets[-1], q[-1]) and np.allclose(targets[0], q[0])
    assert np.abs(np.diff(targets, axis=0)).max() / timestep <= limit * (1 + 1e-9)
    assert np.abs(velocities).max() <= limit * (1 + 1e-9)


def test_straight_stroke_leaves_ink_along_the_commanded_line():
    waypoints = cv.trace_waypoints([np.array([[25, 42], [55, 42]])])
    q, targets = _plan(waypoints)
    scene = DrawingScene(GRIDMAP, SimConfig(render="off"))
    execution = scene.execute(q, targets)
    commanded = commanded_canvas(waypoints, cv.CANVAS_SIZE)
    assert float(cv.similarity(torch.from_numpy(execution.canvas), torch.from_numpy(commanded))) >= 0.9
    rows, columns = np.nonzero(execution.canvas)
    assert set(rows.tolist()) <= {41, 42, 43}
    assert columns.min() <= 26 and columns.max() >= 54
    # PD tracking keeps the felt tip within a few millimetres of the surface (it has no collision shape)
    _, height = GRIDMAP.to_canvas(execution.tip)
    assert height.min() > -0.005
    assert execution.duration < 5.0


def test_pen_up_move_leaves_no_ink_between_strokes():
    waypoints = cv.trace_waypoints([np.array([[20, 30], [32, 30]]), np.array([[52, 30], [64, 30]])])
    q, targets = _plan(waypoints)
    execution = DrawingScene(GRIDMAP, SimConfig(render="off")).execute(q, targets)
    ink_columns = np.nonzero(execution.canvas.any(axis=0))[0]
    assert not np.any((ink_columns > 34) & (ink_columns < 50))
    assert execution.canvas[:, 20:33].any() and execution.canvas[:, 52:65].any()


def test_camera_frames_are_rendered_when_a_vulkan_device_exists(tmp_path):
    if not render_device_available():
        pytest.skip("no Vulkan device for SAPIEN's renderer (install Mesa lavapipe: scripts in README)")
    from torchrl_sketch.robot.outputs import save_frames

    waypoints = cv.trace_waypoints([np.array([[40, 40], [46, 40]])])
    q, targets = _plan(waypoints)
    config = SimConfig(render="on", camera_width=96, camera_height=72, camera_fps=4.0, settle_time=0.1)
    execution = DrawingScene(GRIDMAP, config).execute(q, targets)
    assert execution.rendered and len(execution.frames) >= 2
    assert execution.frames[0].shape == (72, 96, 3) and execution.frames[0].dtype == np.uint8
    assert execution.frames[-1].std() > 5  # a scene, not a blank image
    gif = save_frames(execution.frames, tmp_path / "frames", config.camera_fps)
    assert gif.is_file() and len(list((tmp_path / "frames").glob("*.png"))) == len(execution.frames)
