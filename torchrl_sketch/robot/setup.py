"""The robot side of a run, built once from the composed config: arm, board, gridmap, IK, timing, simulation.

:func:`build` reads ``cfg.arm`` (conf/arm/), ``cfg.board`` (conf/board/: the arm's pose or a
search) and ``cfg.robot`` (conf/robot/: the backend's gridmap, IK, trajectory and simulation
settings) into a :class:`RobotSetup`. ``execute``, the browser app's robot jobs and the benchmarks
all start here, and a backend (:mod:`torchrl_sketch.robot.backends`) takes the setup, the waypoints
and the output directory.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np
import torch
from omegaconf import DictConfig

from torchrl_sketch import canvas as cv
from torchrl_sketch.config import to_container
from torchrl_sketch.robot.arm import ArmSpec
from torchrl_sketch.robot.gridmap import Gridmap, Whiteboard, pen_path
from torchrl_sketch.robot.kinematics import Arm, IKConfig, IKResult, solve_path
from torchrl_sketch.robot.trajectory import JointTrajectory, rest_to_rest

log = logging.getLogger(__name__)


@dataclass
class Plan:
    """A sketch made ready for the arm.

    ``states`` rows ``(x, y, on_board)`` of the marker path, ``targets`` ``[N, 3]`` its tip targets
    (the last one the retreat in front of the board when ``robot.gridmap.retreat`` > 0), ``split``
    which of them were inserted into long moves, ``ik`` the joint solution, ``reached`` the tips it
    reaches (forward kinematics), ``drawn`` the number of points before the retreat, ``trajectory``
    the timed joint path, ``ik_seconds`` the solver's time.
    """

    states: np.ndarray
    targets: np.ndarray
    split: np.ndarray
    ik: IKResult
    reached: np.ndarray
    drawn: int
    trajectory: JointTrajectory
    ik_seconds: float

    @property
    def joint_step_deg(self) -> float:
        """Largest joint change between neighbouring targets of the sketch (a branch flip shows here)."""
        q = self.ik.q.detach()
        return float(torch.rad2deg((q[1 : self.drawn] - q[: self.drawn - 1]).abs().max())) if self.drawn > 1 else 0.0


@dataclass
class RobotSetup:
    """Everything the robot side of one run needs, from one composed config.

    ``backend`` is ``robot.name``; ``board`` says where the board pose came from (``placement``:
    ``arm``, ``explicit`` or ``auto``, and for ``auto`` the search's record); ``sim`` is ``None``
    for the kinematic backend.
    """

    backend: str
    arm: Arm
    gridmap: Gridmap
    ik: IKConfig
    retreat: float
    max_segment: float
    draw_speed: float
    travel_speed: float
    ink_threshold: float
    image_size: int
    sim: object | None
    board: dict

    @property
    def spec(self) -> ArmSpec:
        return self.arm.spec

    def on_board(self, targets: np.ndarray) -> np.ndarray:
        """Which tip targets lie on the drawn surface (pen down)."""
        _, height = self.gridmap.to_canvas(targets)
        return height < self.ink_threshold

    def plan(self, waypoints: np.ndarray) -> Plan:
        """Marker path, tip targets, IK and timed trajectory of canvas waypoints ``(x, y, pen_down)``.

        After the last waypoint the marker lifts in place, then backs off to ``retreat`` metres in
        front of the board centre (``robot.gridmap.retreat``), leaving the finished drawing in view:
        in front of the centre rather than of the last point, which may lie on the edge of the reach.
        Moves longer than ``robot.gridmap.max_segment`` are split, so that the straight joint-space
        path between two solutions stays on the straight line between their targets.
        """
        states = pen_path(waypoints)
        if states[-1, 2]:
            states = np.vstack([states, [states[-1, 0], states[-1, 1], 0]])
        targets = self.gridmap.targets(states)
        states, targets, split = subdivide(states.astype(np.float64), targets, self.max_segment)
        drawn = len(targets)
        if self.retreat > 0:
            retreat = np.asarray(self.gridmap.board.centre) + self.retreat * self.gridmap.board.axes()[2]
            extra = subdivide(np.vstack([states[-1:], states[-1:]]), np.vstack([targets[-1:], retreat]), self.max_segment)
            states, targets, split = (np.concatenate([a, b[1:]]) for a, b in zip((states, targets, split), extra))
        start = time.perf_counter()
        ik = solve_path(self.arm, torch.as_tensor(targets), torch.as_tensor(self.gridmap.approach), self.ik)
        ik_seconds = time.perf_counter() - start
        reached = self.arm.forward(ik.q)[:, :3, 3].detach().numpy()
        trajectory = self.time(ik.q.detach().numpy(), targets)
        return Plan(states, targets, split, ik, reached, drawn, trajectory, ik_seconds)

    def time(self, q: np.ndarray, targets: np.ndarray) -> JointTrajectory:
        """The joint path ``q`` through ``targets`` timed within the arm's limits and the tip speed caps."""
        on_board = self.on_board(targets)
        drawing = on_board[:-1] & on_board[1:]
        length = np.linalg.norm(np.diff(np.asarray(targets, np.float64), axis=0), axis=1)
        min_durations = length / np.where(drawing, self.draw_speed, self.travel_speed)
        return rest_to_rest(q, self.spec.max_speed, self.spec.max_acceleration, min_durations, tuple(self.arm.joint_names))


def subdivide(states: np.ndarray, targets: np.ndarray, max_segment: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points inserted evenly into every segment of ``targets`` longer than ``max_segment`` (and into ``states``).

    An inserted point is on the board (``states[:, 2]``) only when both ends of its segment are;
    the third array marks the inserted points.
    """
    lengths = np.linalg.norm(np.diff(targets, axis=0), axis=1)
    pieces = np.maximum(1, np.ceil(lengths / max_segment - 1e-9).astype(int))
    out_states, out_targets, inserted_mask = [states[:1]], [targets[:1]], [np.zeros(1, bool)]
    for k, count in enumerate(pieces):
        fraction = (np.arange(1, count + 1) / count)[:, None]
        out_targets.append(targets[k] + fraction * (targets[k + 1] - targets[k]))
        inserted = states[k] + fraction * (states[k + 1] - states[k])
        inserted[:-1, 2] = min(states[k, 2], states[k + 1, 2])
        inserted[-1] = states[k + 1]
        out_states.append(inserted)
        inserted_mask.append(np.arange(1, count + 1) < count)
    return np.concatenate(out_states), np.concatenate(out_targets), np.concatenate(inserted_mask)


def whiteboard(values: dict) -> Whiteboard:
    """A :class:`Whiteboard` from a board node's ``centre``, ``normal``, ``up``, ``size``, ``thickness``."""
    return Whiteboard(**{key: tuple(values[key]) if isinstance(values[key], list) else values[key]
                         for key in ("centre", "normal", "up", "size", "thickness")})


def build(cfg: DictConfig, canvas_size: int = cv.CANVAS_SIZE) -> RobotSetup:
    """The :class:`RobotSetup` of a composed ``execute`` config (``robot``, ``arm``, ``board`` nodes).

    ``robot.sim.render=on`` without a Vulkan device fails here, before any work; ``board=auto``
    searches the board pose here (:func:`torchrl_sketch.robot.board.place_board`).
    """
    robot = cfg.robot
    sim = None
    if robot.simulate:
        from torchrl_sketch.robot.scene import SimConfig, check_render_request

        if robot.sim is None:
            raise ValueError(f"robot={robot.name} simulates but has no simulation settings (robot.sim is null)")
        sim = SimConfig(**to_container(robot.sim))
        check_render_request(sim)
    arm = Arm(ArmSpec.from_config(cfg.arm))
    ik = IKConfig(**to_container(robot.ik))
    board = to_container(cfg.board)
    gridmap_values = dict(cell_size=robot.gridmap.cell_size, pen_lift=robot.gridmap.pen_lift, canvas_size=canvas_size)
    if board["centre"] is not None:
        placement = {"placement": "arm" if board["placement"] == "arm" else "explicit"}
        gridmap = Gridmap(whiteboard(board), **gridmap_values)
    else:
        from torchrl_sketch.robot.board import place_board

        found = place_board(arm, to_container(cfg.arm.board), board, ik, robot.gridmap.retreat, **gridmap_values)
        placement = {"placement": "auto", **found.record()}
        gridmap = Gridmap(found.board, **gridmap_values)
        log.info("board=auto: %s", found.describe())
    placement.update(centre=list(gridmap.board.centre), normal=list(gridmap.board.normal), up=list(gridmap.board.up),
                     size=list(gridmap.board.size), thickness=gridmap.board.thickness)
    return RobotSetup(
        backend=robot.name, arm=arm, gridmap=gridmap, ik=ik, retreat=robot.gridmap.retreat,
        max_segment=robot.gridmap.max_segment,
        draw_speed=robot.trajectory.draw_speed, travel_speed=robot.trajectory.travel_speed,
        ink_threshold=robot.ink_threshold, image_size=robot.image_size, sim=sim, board=placement,
    )
