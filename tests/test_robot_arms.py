"""Every arm of conf/arm/: composition and its checks, reach and collisions on its board, board=auto."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from hydra.errors import ConfigCompositionException

from torchrl_sketch.config import ConfigError, compose_config, group_options
from torchrl_sketch.robot.board import BoardPlacementError
from torchrl_sketch.robot.scene import DrawingScene
from torchrl_sketch.robot.setup import build
from torchrl_sketch.robot.tracking import execution_metrics

torch.set_num_threads(1)
ARMS = ["teo", "panda", "xarm_lite6"]
SQUARE = {"canvas_size": 84, "waypoints": [[20, 20, 0], [60, 20, 1], [60, 60, 1], [20, 60, 1], [20, 20, 1], [40, 40, 0]]}


def test_the_arm_group_holds_the_three_arms():
    assert group_options("arm") == sorted(ARMS)


def test_an_unknown_arm_fails_at_composition_naming_the_arms_there_are():
    with pytest.raises(ConfigCompositionException) as error:
        compose_config("execute", ["arm=ur5"])
    message = str(error.value)
    assert "arm/ur5" in message and all(arm in message for arm in ARMS)


def test_an_arm_config_that_disagrees_with_its_urdf_fails_at_composition():
    with pytest.raises(ConfigError) as error:
        compose_config("execute", ["arm=panda", "arm.flange_link=fer_gripper", "arm.collision.fixed_links=[fer_base]"])
    message = str(error.value)
    assert "arm=panda: arm.flange_link='fer_gripper' is not a link of robots/panda/panda.urdf" in message
    assert "'fer_base' is not a link" in message
    with pytest.raises(ConfigError) as error:
        compose_config("execute", ["arm=xarm_lite6", "arm.home_deg=[0,0,0]", "arm.joints.upper_deg=[180,150,300,180,124,400]"])
    message = str(error.value)
    assert "arm.home_deg has 3 values, expected 6 (joint1, joint2, joint3, joint4, joint5, joint6)" in message
    with pytest.raises(ConfigError, match=r"joint joint6: limits \[-180.0, 400.0\] deg exceed the URDF's"):
        compose_config("execute", ["arm=xarm_lite6", "arm.joints.upper_deg=[180,150,300,180,124,400]"])


@pytest.mark.parametrize("arm", ARMS)
def test_every_arm_draws_a_square_with_the_kinematic_backend(arm, tmp_path):
    from torchrl_sketch.execute import run

    source = tmp_path / "square.json"
    source.write_text(json.dumps(SQUARE))
    metrics = run(compose_config("execute", ["robot=kinematic", f"arm={arm}", f"waypoints={source}"]), tmp_path / "run")
    assert metrics["arm"] == arm and metrics["robot"] == "kinematic" and metrics["board"]["placement"] == "arm"
    assert metrics["similarity_to_commanded"] == pytest.approx(1.0)
    assert metrics["trajectory_speed_ratio"] <= 1.0 and metrics["trajectory_acceleration_ratio"] <= 1.0 + 1e-9
    trajectory = json.loads((tmp_path / "run" / "trajectory.json").read_text())
    assert len(trajectory["joint_names"]) == len(trajectory["points"][0]["positions"])
    assert json.loads((tmp_path / "run" / "board.json").read_text())["centre"] == metrics["board"]["centre"]


TEO_CORNERS = pytest.mark.xfail(
    strict=True, reason="TEO's board (the paper's pose) is reached everywhere, but along the edge nearest the body the "
    "elbow grazes the torso (0.1 mm) and the marker body the board: sketches keep off that edge")


@pytest.mark.parametrize("arm", [pytest.param("teo", marks=TEO_CORNERS), "panda", "xarm_lite6"])
def test_every_arm_reaches_the_corners_of_its_board_without_collisions(arm):
    """IK to the four corners of the drawing area (pen down between them), then SAPIEN physics on that path."""
    setup = build(compose_config("execute", ["robot=sapien", f"arm={arm}", "robot.sim.render=off"]))
    last = setup.gridmap.canvas_size - 1
    corners = np.array([[0, 0, 0], [last, 0, 1], [last, last, 1], [0, last, 1], [0, 0, 1]])
    plan = setup.plan(corners)
    assert bool(plan.ik.reachable.all()) and plan.ik.max_position_error < 1e-3
    xy, height = setup.gridmap.to_canvas(plan.reached[: plan.drawn])
    on_board = plan.states[: plan.drawn, 2] == 1
    assert np.abs(xy[on_board] - plan.states[: plan.drawn][on_board, :2]).max() < 0.34  # 1 mm at 3 mm per pixel
    assert np.abs(height[on_board]).max() < 1e-3
    scene = DrawingScene(setup.gridmap, setup.sim, setup.spec)
    execution = scene.execute(plan.trajectory)
    metrics = execution_metrics(execution, plan.targets, setup.on_board(plan.targets), setup.gridmap, setup.ink_threshold,
                                setup.spec.max_speed_deg_s)
    assert metrics["collisions"] == 0, metrics["collision_pairs"]
    assert metrics["tracking_error_max_mm"] <= 1.5 and metrics["pen_contact_ratio"] >= 0.99


@pytest.mark.parametrize("arm", ARMS)
def test_board_auto_places_a_board_whose_drawing_area_the_arm_reaches(arm):
    setup = build(compose_config("execute", ["robot=kinematic", f"arm={arm}", "board=auto"]))
    board = setup.board
    assert board["placement"] == "auto" and board["orientation"] in ("vertical", "horizontal")
    assert board["feasible"] >= 1 and board["centre"] == list(setup.gridmap.board.centre)
    last = setup.gridmap.canvas_size - 1
    plan = setup.plan(np.array([[0, 0, 0], [last, 0, 1], [last, last, 1], [0, last, 1], [0, 0, 1]]))
    assert bool(plan.ik.reachable.all())


def test_an_explicit_board_pose_wins_over_board_auto():
    setup = build(compose_config("execute", ["robot=kinematic", "arm=panda", "board=auto", "board.centre=[0.45,0.05,0.02]",
                                             "board.normal=[0,0,1]", "board.up=[1,0,0]"]))
    assert setup.board["placement"] == "explicit" and setup.gridmap.board.centre == (0.45, 0.05, 0.02)
    with pytest.raises(ConfigError, match="expected all three"):
        compose_config("execute", ["board=auto", "board.centre=[0.5,0,0.2]"])


def test_a_board_that_cannot_be_placed_says_which_points_are_out_of_reach_by_how_much():
    """A 0.67 m drawing area is more than the xArm Lite 6 (0.44 m reach) can cover anywhere."""
    with pytest.raises(BoardPlacementError) as error:
        build(compose_config("execute", ["robot=kinematic", "arm=xarm_lite6", "board=auto", "robot.gridmap.cell_size=0.008"]))
    message = str(error.value)
    assert "no board pose lets the UFactory xArm Lite 6 reach the whole drawing area (712 mm square" in message
    assert "The closest, a" in message and "corner by" in message and " mm" in message
    assert "robot.gridmap.cell_size" in message
