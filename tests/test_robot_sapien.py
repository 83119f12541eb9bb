"""TEO executing strokes in SAPIEN 3: speed limits, ink, tracking in millimetres, collisions, camera views."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from torchrl_sketch import canvas as cv
from torchrl_sketch.config import compose_config
from torchrl_sketch.execute import commanded_canvas, make_gridmap, make_ik_config, make_sim_config, plan
from torchrl_sketch.robot.kinematics import TeoArm
from torchrl_sketch.robot.scene import DrawingScene, interpolate_trajectory, render_device_available
from torchrl_sketch.robot.tracking import execution_metrics

torch.set_num_threads(1)
ROBOT = compose_config("execute", ["robot=sapien"]).robot
GRIDMAP = make_gridmap(ROBOT)
SIM_OFF = dataclasses.replace(make_sim_config(ROBOT), render="off")


def _plan(waypoints: np.ndarray, gridmap=GRIDMAP):
    _, targets, result = plan(waypoints, gridmap, TeoArm(), make_ik_config(ROBOT), ROBOT.gridmap.retreat)
    return result.q.numpy(), targets


def _metrics(execution, targets, scene):
    return execution_metrics(execution, targets, scene.on_board(targets), scene.gridmap, SIM_OFF.ink_threshold,
                             SIM_OFF.joint_speed_limit_deg)


def test_interpolation_respects_joint_speed_limit():
    q = np.deg2rad([[0, 0, 0, 0, 0, 0], [-30, 5, 0, -20, 10, 0], [-31, 5, 0, -20, 10, 0]])
    timestep, limit = 0.002, math.radians(50)
    targets, velocities, segments = interpolate_trajectory(q, timestep, limit)
    assert np.allclose(targets[-1], q[-1]) and np.allclose(targets[0], q[0])
    assert np.abs(np.diff(targets, axis=0)).max() / timestep <= limit * (1 + 1e-9)
    assert np.abs(velocities).max() <= limit * (1 + 1e-9)
    assert segments[0] == 0 and segments[-1] == 1 and np.all(np.diff(segments) >= 0)


def test_straight_stroke_is_tracked_within_1_5_mm_with_the_pen_on_the_board():
    waypoints = cv.trace_waypoints([np.array([[25, 42], [55, 42]])])
    q, targets = _plan(waypoints)
    scene = DrawingScene(GRIDMAP, SIM_OFF, TeoArm().urdf_path)
    execution = scene.execute(q, targets)
    metrics = _metrics(execution, targets, scene)
    assert metrics["tracking_error_max_mm"] <= 1.5
    assert metrics["pen_contact_ratio"] >= 0.99
    assert metrics["max_penetration_mm"] < 2.0
    assert metrics["max_joint_speed_deg_s"] <= metrics["joint_speed_limit_deg_s"]
    assert metrics["collisions"] == 0 and metrics["min_clearance_board_mm"] > 0
    commanded = commanded_canvas(waypoints, cv.CANVAS_SIZE)
    assert float(cv.similarity(torch.from_numpy(execution.canvas), torch.from_numpy(commanded))) >= 0.9
    rows, columns = np.nonzero(execution.canvas)
    assert set(rows.tolist()) <= {41, 42, 43}
    assert columns.min() <= 26 and columns.max() >= 54


def test_pen_up_move_leaves_no_ink_between_strokes():
    waypoints = cv.trace_waypoints([np.array([[20, 30], [32, 30]]), np.array([[52, 30], [64, 30]])])
    q, targets = _plan(waypoints)
    execution = DrawingScene(GRIDMAP, SIM_OFF, TeoArm().urdf_path).execute(q, targets)
    ink_columns = np.nonzero(execution.canvas.any(axis=0))[0]
    assert not np.any((ink_columns > 34) & (ink_columns < 50))
    assert execution.canvas[:, 20:33].any() and execution.canvas[:, 52:65].any()


def test_a_board_in_the_arms_way_is_reported_as_a_collision():
    """IK for the default board, executed with the board 4 cm nearer: the marker body and hand hit it."""
    waypoints = cv.trace_waypoints([np.array([[40, 40], [44, 40]])])
    q, targets = _plan(waypoints)
    nearer = dataclasses.replace(GRIDMAP.board, centre=tuple(np.asarray(GRIDMAP.board.centre) + [-0.04, 0.0, 0.0]))
    scene = DrawingScene(dataclasses.replace(GRIDMAP, board=nearer), SIM_OFF, TeoArm().urdf_path)
    metrics = _metrics(scene.execute(q, targets), targets, scene)
    assert metrics["collisions"] >= 1
    assert any("board" in pair for pair in metrics["collision_pairs"])


def test_the_arm_swung_into_the_torso_is_reported_as_a_collision():
    """Shoulder roll towards the body (+22 deg) brings the upper arm into the torso's collision box."""
    q = np.deg2rad([[0, 0, 0, 0, 0, 0], [0, 22, 0, 0, 0, 0]])
    arm = TeoArm()
    tips = arm.forward(torch.as_tensor(q))[:, :3, 3].numpy()
    scene = DrawingScene(GRIDMAP, SIM_OFF, arm.urdf_path)
    execution = scene.execute(q, tips)
    trunk = [c for c in execution.contacts if c.obstacle == "trunk" and c.collides]
    assert trunk, [dataclasses.astuple(c) for c in execution.contacts]


def test_camera_views_are_rendered_when_a_vulkan_device_exists(tmp_path):
    if not render_device_available():
        pytest.skip("no Vulkan device for SAPIEN's renderer (install Mesa lavapipe: scripts in README)")
    from torchrl_sketch.robot.outputs import save_video

    waypoints = cv.trace_waypoints([np.array([[40, 40], [46, 40]])])
    q, targets = _plan(waypoints)
    config = dataclasses.replace(SIM_OFF, render="on", camera_width=160, camera_height=120, camera_fps=4.0, settle_time=0.1)
    execution = DrawingScene(GRIDMAP, config, TeoArm().urdf_path).execute(q, targets)
    assert execution.rendered and len(execution.frames) >= 2
    assert execution.frames[0].shape == (120, 160 * len(config.views), 3) and execution.frames[0].dtype == np.uint8
    facing = execution.frames[-1][:, 160:]
    assert (facing[..., 2].astype(int) - facing[..., 0] > 60).any()  # blue ink on the board in the facing view
    files = save_video(execution.frames, tmp_path, config.camera_fps)
    import imageio.v2 as imageio

    with imageio.get_reader(tmp_path / files["video"]) as reader:
        assert reader.get_meta_data()["codec"] == "h264"
        video = [frame for frame in reader]
    assert video[0].shape == (120, 320, 3) and len(video) == len(execution.frames)
    assert (tmp_path / files["contact_sheet"]).is_file() and (tmp_path / files["gif"]).is_file()
