"""Arms executing strokes in SAPIEN 3: the timed trajectory, ink, tracking in millimetres, collisions, camera views."""

from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np
import pytest
import torch

from torchrl_sketch import canvas as cv
from torchrl_sketch.config import compose_config
from torchrl_sketch.execute import commanded_canvas
from torchrl_sketch.robot.scene import DrawingScene, render_device_available
from torchrl_sketch.robot.setup import build
from torchrl_sketch.robot.tracking import execution_metrics
from torchrl_sketch.robot.trajectory import JointTrajectory, rest_to_rest, time_from_start

torch.set_num_threads(1)


@functools.cache
def _setup(arm: str = "teo"):
    """The robot setup of ``execute robot=sapien arm=<arm>``, rendering off."""
    return build(compose_config("execute", ["robot=sapien", f"arm={arm}", "robot.sim.render=off"]))


SETUP = _setup()
GRIDMAP, SIM_OFF = SETUP.gridmap, SETUP.sim


def _plan(waypoints: np.ndarray, setup=SETUP):
    return setup.plan(waypoints)


def _metrics(execution, targets, scene, setup=SETUP):
    return execution_metrics(execution, targets, setup.on_board(targets), scene.gridmap, SIM_OFF.ink_threshold,
                             setup.spec.max_speed_deg_s)


def test_trajectory_keeps_every_joint_within_its_speed_and_acceleration_limits(tmp_path):
    q = np.deg2rad([[0, 0, 0, 0, 0, 0], [-30, 5, 0, -20, 10, 0], [-31, 5, 0, -20, 10, 0], [-31, 5, 0, -20, 10, 0],
                    [-31, 5, 2, -20, 10, 0]])
    speed, acceleration = np.deg2rad([50, 40, 50, 50, 60, 50]), np.deg2rad([100, 80, 100, 100, 120, 100])
    trajectory = rest_to_rest(q, speed, acceleration, np.array([0.0, 0.5, 0.0, 0.0]), tuple("abcdef"))
    assert np.all(np.abs(trajectory.velocities) <= speed * (1 + 1e-9))
    assert np.all(np.abs(trajectory.accelerations) <= acceleration * (1 + 1e-9))
    # each path point is reached at rest, in order; the slow segment takes at least its minimum duration
    ends = [np.flatnonzero(np.all(np.isclose(trajectory.positions, row), axis=1)) for row in q]
    assert all(len(found) for found in ends)
    assert np.all(np.abs(trajectory.velocities[[found[-1] for found in ends]]) < 1e-12)
    second = trajectory.segments == 1
    assert (trajectory.times[1:][second] - trajectory.times[:-1][second]).sum() >= 0.5 - 1e-9
    # finely sampled, the curve is continuous and its finite differences stay within the limits
    times = np.arange(0, trajectory.duration, 1e-3)
    positions, velocities, _ = trajectory.sample(times)
    assert np.all(np.abs(np.diff(positions, axis=0)) / 1e-3 <= speed * 1.001)
    assert np.all(np.abs(np.diff(velocities, axis=0)) / 1e-3 <= acceleration * 1.001)
    # the file is a ROS 2 JointTrajectory: names, points with positions/velocities and rising time_from_start
    trajectory.write_json(tmp_path / "trajectory.json")
    message = json.loads((tmp_path / "trajectory.json").read_text())
    assert message["joint_names"] == list("abcdef")
    stamps = [time_from_start(point) for point in message["points"]]
    assert stamps[0] == 0.0 and np.all(np.diff(stamps) >= 0) and stamps[-1] == pytest.approx(trajectory.duration, abs=1e-9)
    assert all(len(point["positions"]) == len(point["velocities"]) == 6 for point in message["points"])
    assert all(0 <= point["time_from_start"]["nanosec"] < 1_000_000_000 for point in message["points"])
    replayed = JointTrajectory.from_ros(message)
    assert np.allclose(replayed.sample(times)[0], positions, atol=1e-7)


def test_simulated_execution_follows_the_trajectorys_timing():
    waypoints = cv.trace_waypoints([np.array([[30, 40], [50, 44]])])
    plan = _plan(waypoints)
    execution = DrawingScene(GRIDMAP, SIM_OFF, SETUP.spec).execute(plan.trajectory)
    positions, _, _ = plan.trajectory.sample(execution.times)
    assert np.allclose(execution.q_command, positions)
    assert execution.duration == pytest.approx(plan.trajectory.duration + SIM_OFF.settle_time, abs=2 * SIM_OFF.timestep)
    assert np.abs(np.rad2deg(execution.q_actual - positions)).max() < 0.2
    assert np.all(np.abs(execution.qvel) <= SETUP.spec.max_speed * 1.05)


def test_straight_stroke_is_tracked_within_1_5_mm_with_the_pen_on_the_board():
    waypoints = cv.trace_waypoints([np.array([[25, 42], [55, 42]])])
    plan = _plan(waypoints)
    scene = DrawingScene(GRIDMAP, SIM_OFF, SETUP.spec)
    execution = scene.execute(plan.trajectory)
    metrics = _metrics(execution, plan.targets, scene)
    assert metrics["tracking_error_max_mm"] <= 1.5
    assert metrics["pen_contact_ratio"] >= 0.99
    assert metrics["max_penetration_mm"] < 2.0
    assert metrics["joint_speed_ratio"] <= 1.0
    assert metrics["collisions"] == 0 and metrics["min_clearance_board_mm"] > 0
    commanded = commanded_canvas(waypoints, cv.CANVAS_SIZE)
    assert float(cv.similarity(torch.from_numpy(execution.canvas), torch.from_numpy(commanded))) >= 0.9
    rows, columns = np.nonzero(execution.canvas)
    assert set(rows.tolist()) <= {41, 42, 43}
    assert columns.min() <= 26 and columns.max() >= 54


def test_pen_up_move_leaves_no_ink_between_strokes():
    waypoints = cv.trace_waypoints([np.array([[20, 30], [32, 30]]), np.array([[52, 30], [64, 30]])])
    execution = DrawingScene(GRIDMAP, SIM_OFF, SETUP.spec).execute(_plan(waypoints).trajectory)
    ink_columns = np.nonzero(execution.canvas.any(axis=0))[0]
    assert not np.any((ink_columns > 34) & (ink_columns < 50))
    assert execution.canvas[:, 20:33].any() and execution.canvas[:, 52:65].any()


def test_a_board_in_the_arms_way_is_reported_as_a_collision():
    """IK for the default board, executed with the board 4 cm nearer: the marker body and hand hit it."""
    waypoints = cv.trace_waypoints([np.array([[40, 40], [44, 40]])])
    plan = _plan(waypoints)
    nearer = dataclasses.replace(GRIDMAP.board, centre=tuple(np.asarray(GRIDMAP.board.centre) + [-0.04, 0.0, 0.0]))
    scene = DrawingScene(dataclasses.replace(GRIDMAP, board=nearer), SIM_OFF, SETUP.spec)
    metrics = _metrics(scene.execute(plan.trajectory), plan.targets, scene)
    assert metrics["collisions"] >= 1
    assert any("board" in pair for pair in metrics["collision_pairs"])


def test_the_arm_swung_into_the_torso_is_reported_as_a_collision():
    """Shoulder roll towards the body (+22 deg) brings the upper arm into the torso's collision box."""
    q = np.deg2rad([[0, 0, 0, 0, 0, 0], [0, 22, 0, 0, 0, 0]])
    trajectory = rest_to_rest(q, SETUP.spec.max_speed, SETUP.spec.max_acceleration)
    execution = DrawingScene(GRIDMAP, SIM_OFF, SETUP.spec).execute(trajectory)
    trunk = [c for c in execution.contacts if c.obstacle == "fixed links" and c.collides]
    assert trunk, [dataclasses.astuple(c) for c in execution.contacts]


def test_camera_views_are_rendered_when_a_vulkan_device_exists(tmp_path):
    if not render_device_available():
        pytest.skip("no Vulkan device for SAPIEN's renderer (install Mesa lavapipe: docs/getting-started.md)")
    from torchrl_sketch.robot.outputs import save_video

    waypoints = cv.trace_waypoints([np.array([[40, 40], [46, 40]])])
    plan = _plan(waypoints)
    config = dataclasses.replace(SIM_OFF, render="on", camera_width=160, camera_height=120, camera_fps=4.0, settle_time=0.1)
    execution = DrawingScene(GRIDMAP, config, SETUP.spec).execute(plan.trajectory)
    assert execution.rendered and len(execution.frames) >= 2
    assert execution.frames[0].shape == (120, 160 * len(SETUP.spec.views), 3) and execution.frames[0].dtype == np.uint8
    facing = execution.frames[-1][:, 160:]
    assert (facing[..., 2].astype(int) - facing[..., 0] > 60).any()  # blue ink on the board in the facing view
    files = save_video(execution.frames, tmp_path, config.camera_fps)
    import imageio.v2 as imageio

    with imageio.get_reader(tmp_path / files["video"]) as reader:
        assert reader.get_meta_data()["codec"] == "h264"
        video = [frame for frame in reader]
    assert video[0].shape == (120, 320, 3) and len(video) == len(execution.frames)
    assert (tmp_path / files["contact_sheet"]).is_file() and (tmp_path / files["gif"]).is_file()


# ------------------------------------------------------------------------------------ other arms
@pytest.mark.parametrize("arm", ["panda", "xarm_lite6"])
def test_other_arms_draw_a_small_house_within_1_5_mm_without_collisions(arm):
    """A square with a roof and a door: strokes in four directions, pen lifts, all on the arm's own board."""
    setup = _setup(arm)
    strokes = [np.array([[30, 50], [54, 50], [54, 70], [30, 70], [30, 50]]), np.array([[30, 50], [42, 36], [54, 50]]),
               np.array([[40, 70], [40, 60], [45, 60], [45, 70]])]
    waypoints = cv.trace_waypoints(strokes)
    plan = setup.plan(waypoints)
    scene = DrawingScene(setup.gridmap, setup.sim, setup.spec)
    execution = scene.execute(plan.trajectory)
    metrics = _metrics(execution, plan.targets, scene, setup)
    assert metrics["tracking_error_max_mm"] <= 1.5
    assert metrics["collisions"] == 0, metrics["collision_pairs"]
    assert metrics["pen_contact_ratio"] >= 0.99
    assert metrics["joint_speed_ratio"] <= 1.0
    commanded = commanded_canvas(waypoints, cv.CANVAS_SIZE)
    assert float(cv.similarity(torch.from_numpy(execution.canvas), torch.from_numpy(commanded))) >= 0.95
