"""TEO's URDF and marker mount, the whiteboard gridmap (Eq. 7) and the batched IK solver."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import torch

from torchrl_sketch import canvas as cv
from torchrl_sketch.config import compose_config
from torchrl_sketch.robot.arm import ArmSpec
from torchrl_sketch.robot.gridmap import Gridmap, pen_path
from torchrl_sketch.robot.kinematics import Arm, IKConfig, UnreachableWaypointsError, solve_path
from torchrl_sketch.robot.setup import build
from torchrl_sketch.runs import REPO_ROOT

torch.set_num_threads(1)
TEO_URDF = REPO_ROOT / "robots" / "teo" / "teo.urdf"
TCP_LINK = "RightArmTCP_link"
TEO = ArmSpec.from_config(compose_config("execute", ["robot=kinematic"]).arm)
SOFT_LIMITS_DEG = [(-98.1, 106.0), (-75.5, 22.4), (-80.1, 57.0), (-99.6, 98.4), (-80.4, 99.6), (-115.1, 44.7)]


@pytest.fixture(scope="module")
def arm() -> Arm:
    return Arm(TEO)


@pytest.fixture(scope="module")
def setup():
    return build(compose_config("execute", ["robot=kinematic"]))


@pytest.fixture(scope="module")
def gridmap(setup) -> Gridmap:
    return setup.gridmap


@pytest.fixture(scope="module")
def ik_config(setup) -> IKConfig:
    return setup.ik


# ------------------------------------------------------------------------------------------ URDF
@pytest.mark.parametrize(
    "q_deg, position",
    [
        ([0, 0, 0, 0, 0, 0], [0.000, -0.3469, -0.2333]),
        ([-45, -10, 20, -60, 30, -20], [0.5867, -0.2765, 0.3831]),
    ],
)
def test_tcp_forward_kinematics_matches_teo_check_values(q_deg, position):
    tcp = Arm(TEO, end_link=TCP_LINK)
    pose = tcp.forward(torch.tensor(q_deg, dtype=torch.float64).deg2rad())[0]
    assert torch.allclose(pose[:3, 3], torch.tensor(position, dtype=torch.float64), atol=1e-4)
    if not any(q_deg):
        assert torch.allclose(pose[:3, :3], torch.diag(torch.tensor([-1.0, 1.0, -1.0], dtype=torch.float64)), atol=1e-6)


def test_marker_tip_is_ten_centimetres_along_tcp_z(arm):
    tcp = Arm(TEO, end_link=TCP_LINK)
    q = torch.tensor([[-45, -10, 20, -60, 30, -20]], dtype=torch.float64).deg2rad()
    tcp_pose, tip_pose = tcp.forward(q)[0], arm.forward(q)[0]
    assert torch.allclose(tip_pose[:3, 3], tcp_pose[:3, 3] + 0.10 * tcp_pose[:3, 2], atol=1e-9)


def test_urdf_joint_limits_and_speed_are_teos(arm):
    assert torch.allclose(torch.rad2deg(arm.lower), torch.tensor([lo for lo, _ in SOFT_LIMITS_DEG], dtype=torch.float64), atol=1e-3)
    assert torch.allclose(torch.rad2deg(arm.upper), torch.tensor([hi for _, hi in SOFT_LIMITS_DEG], dtype=torch.float64), atol=1e-3)
    limits = ET.parse(TEO_URDF).getroot().findall("joint/limit")
    assert len(limits) == 6
    assert all(math.isclose(float(limit.get("velocity")), math.radians(50.0), rel_tol=1e-5) for limit in limits)


def test_urdf_header_credits_sources_and_licence():
    header = TEO_URDF.read_text()[:3000]
    for name in ("teo-configuration-files", "teo-gz-sim-models", "LGPL-2.1"):
        assert name in header


# ---------------------------------------------------------------------------------------- gridmap
def test_canvas_right_is_robots_right_and_canvas_down_is_down(gridmap):
    """A viewer facing the drawn face looks along the board's inward direction (+X here)."""
    start, right_end, down_end = gridmap.targets(np.array([[40, 40, 1], [50, 40, 1], [40, 50, 1]]))
    view = -np.asarray(gridmap.board.axes()[2])  # viewing direction: into the drawn face
    assert np.allclose(view, [1.0, 0.0, 0.0])
    viewer_right = np.cross(view, [0.0, 0.0, 1.0])  # right of someone looking along `view` with Z up
    stroke = right_end - start
    assert np.dot(stroke, viewer_right) == pytest.approx(10 * gridmap.cell_size)
    assert stroke[1] < 0  # the robot's right is -Y
    assert (down_end - start)[2] == pytest.approx(-10 * gridmap.cell_size)  # canvas down goes down


def test_pen_up_is_lifted_off_the_surface_towards_the_robot(gridmap):
    down, up = gridmap.targets(np.array([[20, 30, 1], [20, 30, 0]]))
    _, heights = gridmap.to_canvas(np.stack([down, up]))
    assert heights == pytest.approx([0.0, gridmap.pen_lift])
    assert up[0] < down[0]  # lifted towards the robot (-X)


def test_eq7_steps_accumulate_to_the_absolute_map(gridmap):
    waypoints = cv.trace_waypoints([np.array([[10, 10], [30, 14], [22, 40]])])
    current = gridmap.targets(waypoints[:1])[0]
    for (x0, y0, _), (x1, y1, down) in itertools.pairwise(waypoints):
        current = gridmap.step(current, x1 - x0, y1 - y0, down)
    assert np.allclose(current, gridmap.targets(waypoints[-1:])[0])


def test_to_canvas_inverts_targets(gridmap):
    rows = np.array([[0, 0, 1], [83, 0, 0], [41, 77, 1]])
    xy, _ = gridmap.to_canvas(gridmap.targets(rows))
    assert np.allclose(xy, rows[:, :2])


def test_pen_path_touches_down_and_lifts_in_place():
    waypoints = np.array([[5, 5, 0], [10, 5, 1], [15, 5, 1], [20, 8, 0], [22, 8, 1]])
    assert pen_path(waypoints).tolist() == [
        [5, 5, 0], [5, 5, 1], [10, 5, 1], [15, 5, 1], [15, 5, 0], [20, 8, 0], [20, 8, 1], [22, 8, 1]
    ]


def test_board_up_parallel_to_normal_is_rejected(gridmap):
    with pytest.raises(ValueError, match="parallel"):
        dataclasses.replace(gridmap.board, normal=(0, 0, 1), up=(0, 0, 1)).axes()


# --------------------------------------------------------------------------------------------- IK
def test_ik_reaches_sampled_board_targets_within_1mm_and_limits(arm, gridmap, ik_config):
    rng = np.random.default_rng(0)
    rows = np.column_stack([rng.integers(0, 84, (40, 2)), rng.integers(0, 2, 40)])
    targets = torch.as_tensor(gridmap.targets(rows))
    config = ik_config
    result = solve_path(arm, targets, torch.as_tensor(gridmap.approach), config)
    reached = arm.forward(result.q)[:, :3, 3]
    assert (reached - targets).norm(dim=-1).max() < 1e-3
    assert bool(((result.q >= arm.lower - 1e-9) & (result.q <= arm.upper + 1e-9)).all())
    tool_z = arm.forward(result.q)[:, :3, 2]
    tilt = torch.rad2deg(torch.acos((tool_z @ torch.as_tensor(gridmap.approach)).clamp(-1, 1)))
    assert tilt.max() <= config.max_tilt_deg + config.tilt_tolerance_deg


def test_ik_trajectory_of_a_real_sketch_has_no_joint_jumps(arm, gridmap, ik_config):
    from torchrl_sketch.data import default_data_root, load_category

    drawing = load_category(default_data_root(), "sun", limit=1)[0]
    states = pen_path(cv.trace_waypoints(cv.fit_to_canvas(drawing.strokes))[:151])
    result = solve_path(arm, torch.as_tensor(gridmap.targets(states)), torch.as_tensor(gridmap.approach), ik_config)
    assert result.max_position_error < 1e-3
    assert result.max_joint_step_deg < 5.0


def test_ik_is_reproducible(arm, gridmap, ik_config):
    targets = torch.as_tensor(gridmap.targets(np.array([[10, 70, 1], [60, 20, 0]])))
    first = solve_path(arm, targets, torch.as_tensor(gridmap.approach), ik_config)
    second = solve_path(arm, targets, torch.as_tensor(gridmap.approach), ik_config)
    assert torch.equal(first.q, second.q)


def test_unreachable_waypoint_raises_naming_index_and_distance(arm, gridmap, ik_config):
    rows = np.array([[40, 40, 1], [42, 40, 1], [44, 40, 1]])
    targets = torch.as_tensor(gridmap.targets(rows))
    targets[1, 0] += 0.5  # half a metre behind the board: out of TEO's reach
    with pytest.raises(UnreachableWaypointsError) as caught:
        solve_path(arm, targets, torch.as_tensor(gridmap.approach), ik_config)
    assert caught.value.indices == [1]
    assert caught.value.miss_mm[0] > 100
    assert "#1:" in str(caught.value) and "mm" in str(caught.value)


def test_unreachable_waypoint_can_warn_instead(arm, gridmap, ik_config):
    targets = torch.as_tensor(gridmap.targets(np.array([[40, 40, 1], [42, 40, 1]])))
    targets[0, 0] += 0.5
    with pytest.warns(UserWarning, match="#0"):
        result = solve_path(arm, targets, torch.as_tensor(gridmap.approach), dataclasses.replace(ik_config, on_unreachable="warn"))
    assert result.reachable.tolist() == [False, True]


# ------------------------------------------------------------------------------------ entry point
def test_execute_kinematic_writes_outputs(tmp_path):
    from torchrl_sketch.execute import run

    waypoints = {"canvas_size": 84, "waypoints": [[20, 20, 0], [25, 20, 1], [30, 22, 1], [35, 25, 1], [35, 30, 0], [40, 30, 1]]}
    source = tmp_path / "waypoints.json"
    source.write_text(json.dumps(waypoints))
    metrics = run(compose_config("execute", ["robot=kinematic", f"waypoints={source}"]), tmp_path / "run")
    for name in ("run_info.json", "waypoints.png", "executed_84.png", "executed_512.png", "strokes.svg", "end_effector_path.csv",
                 "joint_trajectory.csv", "trajectory.json", "board.json", "metrics.json"):
        assert (tmp_path / "run" / name).is_file(), name
    assert metrics["similarity_to_commanded"] == pytest.approx(1.0)
    assert metrics["ik_max_error_m"] < 1e-3


def test_waypoints_json_outside_canvas_is_rejected(tmp_path):
    from torchrl_sketch.execute import load_waypoints_json

    path = tmp_path / "bad.json"
    path.write_text(json.dumps({"canvas_size": 84, "waypoints": [[1, 1, 0], [90, 1, 1]]}))
    with pytest.raises(ValueError, match=r"waypoint 1 = \[90, 1, 1\]"):
        load_waypoints_json(path)


def test_ik_solution_is_differentiable_in_the_targets(arm, gridmap, ik_config):
    targets = torch.as_tensor(gridmap.targets(np.array([[40, 40, 1], [44, 40, 1], [48, 42, 1]]))).requires_grad_(True)
    result = solve_path(arm, targets, torch.as_tensor(gridmap.approach), ik_config)
    tip = arm.forward(result.q)[:, :3, 3]
    (gradient,) = torch.autograd.grad(tip[1, 2], targets)
    expected = torch.zeros_like(targets)
    expected[1, 2] = 1.0
    assert torch.allclose(gradient, expected, atol=1e-2)


@pytest.mark.parametrize(("candidates", "moves"), [(1, None), (2, None), (2, 10)])
def test_execute_draws_what_the_agent_drew(tmp_path, candidates, moves):
    """policy=agent: the robot's commanded canvas is the agent's own final canvas in the environment,
    greedy or planning (``lookahead_candidates``, at every move or the first ``lookahead_moves``)."""
    from torchrl_sketch.data import build_references, load_category
    from torchrl_sketch.envs import SketchEnv, run_episodes
    from torchrl_sketch.execute import commanded_canvas, run
    from torchrl_sketch.models import load_agent, make_qvalue_actor
    from torchrl_sketch.runs import save_checkpoint
    from torchrl_sketch.training.lookahead import lookahead_policy

    torch.manual_seed(3)
    checkpoint = tmp_path / "agent.pt"
    save_checkpoint(checkpoint, {"actor": make_qvalue_actor().state_dict()})
    cfg = compose_config("execute", [
        "robot=kinematic", "policy=agent", f"checkpoint={checkpoint}", "sketch.category=triangle", "max_moves=30",
        f"lookahead_candidates={candidates}", f"lookahead_moves={'null' if moves is None else moves}",
    ])
    metrics = run(cfg, tmp_path / "run")
    waypoints = np.asarray(json.loads((tmp_path / "run" / "waypoints.json").read_text())["waypoints"])
    assert metrics["moves"] == 30 and len(waypoints) == 31

    drawing = load_category(None, "triangle", limit=1)[0]
    env = SketchEnv(build_references([drawing], ["triangle"]), 1, pixel_strokes=30, total_strokes=30, seed=0)
    episodes = run_episodes(env, lookahead_policy(load_agent(checkpoint), env, candidates, moves))
    assert np.array_equal(waypoints, episodes.waypoints[0].numpy())
    if candidates > 1:  # and the plan is not the greedy agent's, nor with moves the plan of every move
        assert not np.array_equal(waypoints, run_episodes(env, load_agent(checkpoint)).waypoints[0].numpy())
    if moves is not None:
        every_move = run_episodes(env, lookahead_policy(load_agent(checkpoint), env, candidates))
        assert not np.array_equal(waypoints, every_move.waypoints[0].numpy())
    assert np.array_equal(commanded_canvas(waypoints, 84), episodes.canvas[0].numpy())
