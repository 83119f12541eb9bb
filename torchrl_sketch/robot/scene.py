"""TEO drawing on a whiteboard in SAPIEN 3: joint-space trajectory following, ink and camera frames.

Task description: TEO (fixed base, right arm from ``robots/teo/teo.urdf``) follows an IK joint
trajectory with its PD joint drives; the commanded joint path is linearly interpolated between
waypoints at no more than TEO's joint speed limit (50 deg/s). Gravity and Coriolis forces are
compensated (``compute_passive_force``), as the real arm's controller does.

Ink: the marker has no collision shape (a felt tip is compliant); wherever the marker tip is within
``ink_threshold`` of the board's drawn surface (or past it) inside the drawing area, the board is
marked. Ink is recorded in board coordinates and mapped back through the gridmap, so it is
independent of the renderer and a perfect execution reproduces the commanded canvas.

Rendering: only when a Vulkan device exists (``sapien.render.RenderSystem()`` succeeds). Without
one the scene is physics only and the run still executes and records ink.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from torchrl_sketch import canvas as cv
from torchrl_sketch.robot.gridmap import Gridmap
from torchrl_sketch.robot.kinematics import JOINT_SPEED_LIMIT, TEO_URDF, TIP_LINK


@dataclass(frozen=True)
class SimConfig:
    """Simulation settings (``conf/robot/sapien.yaml``'s ``sim`` group)."""

    timestep: float = 1.0 / 500.0  # s
    stiffness: float = 4000.0  # N m / rad, joint PD drive
    damping: float = 200.0  # N m s / rad
    force_limit: float = 300.0  # N m
    joint_speed_limit_deg: float = math.degrees(JOINT_SPEED_LIMIT)  # interpolation speed cap
    draw_speed: float = 0.04  # m/s, marker-tip speed cap while drawing (keeps the PD tracking lag sub-mm)
    travel_speed: float = 0.15  # m/s, tip speed cap for pen-up moves, lifts and touch-downs
    settle_time: float = 0.3  # s held at the end of the trajectory
    ink_threshold: float = 0.002  # m, tip height above the surface that still inks
    image_size: int = 512  # side of the high-resolution executed-sketch image
    render: str = "auto"  # "auto" (if a Vulkan device exists), "on" (required) or "off"
    camera_width: int = 320
    camera_height: int = 240
    camera_fps: float = 10.0  # frames per simulated second
    camera_eye: tuple[float, float, float] = (-0.35, -1.25, 0.75)  # root frame, behind the robot's right


@functools.lru_cache(maxsize=1)
def render_device_available() -> bool:
    """Whether SAPIEN can create a Vulkan render system on this machine."""
    import sapien

    try:
        sapien.render.RenderSystem()
    except Exception:  # noqa: BLE001 - SAPIEN raises RuntimeError or its own errors without a device
        return False
    return True


@dataclass
class Execution:
    """What a simulated drawing produced.

    ``ink_strokes``: continuous canvas ``(x, y)`` polylines the tip drew; ``canvas``: uint8
    ``[M, M]`` binary executed sketch; ``image``: uint8 ``[S, S]`` high-resolution one (255 = ink);
    ``times`` / ``q_command`` / ``q_actual`` / ``tip`` (root-frame positions) sampled every step;
    ``frames``: RGB camera frames (empty when not rendered); ``rendered`` and ``render_note``.
    """

    ink_strokes: list[np.ndarray]
    canvas: np.ndarray
    image: np.ndarray
    times: np.ndarray
    q_command: np.ndarray
    q_actual: np.ndarray
    tip: np.ndarray
    inking: np.ndarray
    frames: list[np.ndarray] = field(default_factory=list)
    rendered: bool = False
    render_note: str = ""

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if len(self.times) else 0.0


def interpolate_trajectory(
    q: np.ndarray, timestep: float, speed_limit: float, min_durations: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step joint targets and velocities through every row of ``q``.

    Each segment takes at least the time the fastest-moving joint needs at ``speed_limit`` rad/s, and
    at least ``min_durations[k]`` seconds (Cartesian speed caps).
    """
    q = np.asarray(q, dtype=np.float64)
    if min_durations is None:
        min_durations = np.zeros(len(q) - 1)
    targets, velocities = [q[:1]], [np.zeros((1, q.shape[1]))]
    for start, end, min_duration in zip(q[:-1], q[1:], min_durations):
        duration = max(np.abs(end - start).max() / speed_limit, float(min_duration))
        steps = max(1, math.ceil(duration / timestep - 1e-9))
        fraction = np.arange(1, steps + 1)[:, None] / steps
        targets.append(start + fraction * (end - start))
        velocities.append(np.repeat(((end - start) / (steps * timestep))[None], steps, axis=0))
    return np.concatenate(targets), np.concatenate(velocities)


def _look_at(eye, target) -> np.ndarray:
    """SAPIEN camera pose (x forward, y left, z up) at ``eye`` looking at ``target``."""
    forward = np.asarray(target, float) - np.asarray(eye, float)
    forward /= np.linalg.norm(forward)
    left = np.cross([0.0, 0.0, 1.0], forward)
    left /= np.linalg.norm(left)
    matrix = np.eye(4)
    matrix[:3, :3] = np.stack([forward, left, np.cross(forward, left)], axis=1)
    matrix[:3, 3] = eye
    return matrix


class DrawingScene:
    """A SAPIEN scene with TEO, a floor, the whiteboard of ``gridmap`` and (if rendering) lights and a camera."""

    def __init__(self, gridmap: Gridmap, config: SimConfig = SimConfig(), urdf_path=TEO_URDF):
        import sapien

        if config.render not in ("auto", "on", "off"):
            raise ValueError(f"sim.render must be 'auto', 'on' or 'off', got {config.render!r}")
        self.gridmap, self.config = gridmap, config
        available = config.render != "off" and render_device_available()
        if config.render == "on" and not available:
            raise RuntimeError(
                "sim.render=on but SAPIEN found no Vulkan device; install one (e.g. Mesa lavapipe) or use sim.render=auto"
            )
        self.rendered = available
        if available:
            self.render_note = "rendered with SAPIEN's Vulkan renderer"
        elif config.render == "off":
            self.render_note = "rendering disabled (sim.render=off)"
        else:
            self.render_note = "no Vulkan device found: camera rendering skipped, ink recorded from the simulation"
        systems = [sapien.physx.PhysxCpuSystem()] + ([sapien.render.RenderSystem()] if available else [])
        self.scene = sapien.Scene(systems)
        self.scene.timestep = config.timestep
        self._sapien = sapien
        self._build_robot(urdf_path)
        self._build_world()
        self.camera = None
        if available:
            self.scene.set_ambient_light([0.45, 0.45, 0.45])
            self.scene.add_directional_light([0.4, 0.6, -1.0], [0.9, 0.9, 0.9])
            self.camera = self.scene.add_camera("board_camera", config.camera_width, config.camera_height, math.radians(55), 0.05, 10.0)
            look_target = np.asarray(gridmap.board.centre) + np.array([-0.25, 0.0, 0.05])
            self.camera.entity.set_pose(sapien.Pose(_look_at(config.camera_eye, look_target)))

    def _build_robot(self, urdf_path) -> None:
        loader = self.scene.create_urdf_loader()
        loader.fix_root_link = True
        builders, _, _ = loader.parse(str(urdf_path))
        for link in builders[0].link_builders:
            link.collision_groups[2] |= 1  # no self-collision inside the robot (not modelled, see README)
            if not self.rendered:
                link.visual_records.clear()
        self.robot = builders[0].build(fix_root_link=True)
        self.joints = self.robot.get_active_joints()
        for joint in self.joints:
            joint.set_drive_property(self.config.stiffness, self.config.damping, self.config.force_limit)
        self.tip = self.robot.find_link_by_name(TIP_LINK)

    def _build_world(self) -> None:
        sapien = self._sapien
        board = self.gridmap.board
        right, down, normal = board.axes()
        rotation = np.eye(4)
        rotation[:3, :3] = np.stack([-normal, -right, -down], axis=1)  # box x along the thickness
        rotation[:3, 3] = np.asarray(board.centre) - normal * board.thickness / 2
        half = [board.thickness / 2, board.size[0] / 2, board.size[1] / 2]
        builder = self.scene.create_actor_builder()
        builder.add_box_collision(half_size=half)
        if self.rendered:
            builder.add_box_visual(half_size=half, material=[0.97, 0.97, 0.97, 1.0])
        builder.set_initial_pose(sapien.Pose(rotation))
        self.board = builder.build_static("whiteboard")
        floor = self.scene.create_actor_builder()
        floor.add_plane_collision(sapien.Pose([0, 0, -0.845], [0.7071068, 0, -0.7071068, 0]))
        if self.rendered:
            floor.add_plane_visual(sapien.Pose([0, 0, -0.845], [0.7071068, 0, -0.7071068, 0]), [10, 10, 10], [0.55, 0.5, 0.45, 1])
        floor.build_static("floor")

    def _add_ink_dot(self, point: np.ndarray) -> None:
        sapien = self._sapien
        right, down, normal = self.gridmap.board.axes()
        pose = np.eye(4)
        pose[:3, :3] = np.stack([-normal, -right, -down], axis=1)
        pose[:3, 3] = point + normal * 0.0005
        builder = self.scene.create_actor_builder()
        side = self.gridmap.cell_size / 2
        builder.add_box_visual(half_size=[0.0005, side, side], material=[0.05, 0.08, 0.55, 1.0])
        entity = sapien.Entity()
        entity.add_component(builder.build_render_component())
        entity.set_pose(sapien.Pose(pose))
        self.scene.add_entity(entity)

    def segment_durations(self, tip_targets: np.ndarray) -> np.ndarray:
        """Least time per path segment from the tip speed caps: ``draw_speed`` on the board, else ``travel_speed``."""
        tip_targets = np.asarray(tip_targets, dtype=np.float64)
        _, height = self.gridmap.to_canvas(tip_targets)
        on_board = height < self.config.ink_threshold
        drawing = on_board[:-1] & on_board[1:]
        length = np.linalg.norm(np.diff(tip_targets, axis=0), axis=1)
        return length / np.where(drawing, self.config.draw_speed, self.config.travel_speed)

    def execute(self, q_path: np.ndarray, tip_targets: np.ndarray | None = None) -> Execution:
        """Start at ``q_path[0]`` (pen lifted) and follow the path; returns ink, logs and frames.

        ``tip_targets`` (the gridmap targets the IK solved) set the Cartesian speed caps per segment.
        """
        config, gridmap = self.config, self.gridmap
        q_path = np.asarray(q_path, dtype=np.float64)
        durations = None if tip_targets is None else self.segment_durations(tip_targets)
        targets, velocities = interpolate_trajectory(q_path, config.timestep, math.radians(config.joint_speed_limit_deg), durations)
        hold = int(round(config.settle_time / config.timestep))
        targets = np.concatenate([targets, np.repeat(targets[-1:], hold, axis=0)])
        velocities = np.concatenate([velocities, np.zeros((hold, q_path.shape[1]))])
        self.robot.set_qpos(q_path[0].astype(np.float32))
        self.robot.set_qvel(np.zeros(len(self.joints), np.float32))
        half_area = gridmap.canvas_size / 2 + 0.5
        frame_every = max(1, int(round(1.0 / (config.camera_fps * config.timestep))))
        tips, actual, inking, frames, strokes, current = [], [], [], [], [], []
        last_dot = None
        for step, (target, velocity) in enumerate(zip(targets, velocities)):
            for joint, value, speed in zip(self.joints, target, velocity):
                joint.set_drive_target(float(value))
                joint.set_drive_velocity_target(float(speed))
            self.robot.set_qf(self.robot.compute_passive_force(gravity=True, coriolis_and_centrifugal=True))
            self.scene.step()
            tip = np.asarray(self.tip.entity_pose.p, dtype=np.float64)
            xy, height = gridmap.to_canvas(tip)
            centre = (gridmap.canvas_size - 1) / 2
            inside = bool(np.all(np.abs(xy[0] - centre) <= half_area))
            touching = bool(height[0] < config.ink_threshold) and inside
            if touching:
                current.append(xy[0])
                if self.rendered and (last_dot is None or np.linalg.norm(tip - last_dot) > gridmap.cell_size / 2):
                    self._add_ink_dot(tip - height[0] * gridmap.board.axes()[2])
                    last_dot = tip
            elif current:
                strokes.append(np.asarray(current))
                current = []
            tips.append(tip)
            actual.append(np.asarray(self.robot.get_qpos(), dtype=np.float64))
            inking.append(touching)
            if self.camera is not None and step % frame_every == 0:
                self.scene.update_render()
                self.camera.take_picture()
                rgba = self.camera.get_picture("Color")
                frames.append((np.clip(rgba[..., :3], 0, 1) * 255).astype(np.uint8))
        if current:
            strokes.append(np.asarray(current))
        times = np.arange(1, len(targets) + 1) * config.timestep
        return Execution(
            ink_strokes=strokes,
            canvas=rasterize_ink(strokes, gridmap.canvas_size),
            image=rasterize_ink_image(strokes, gridmap.canvas_size, config.image_size),
            times=times,
            q_command=targets,
            q_actual=np.asarray(actual),
            tip=np.asarray(tips),
            inking=np.asarray(inking),
            frames=frames,
            rendered=self.rendered,
            render_note=self.render_note,
        )


def rasterize_ink(strokes: list[np.ndarray], canvas_size: int, tolerance: float = 0.3) -> np.ndarray:
    """Binary ``[M, M]`` canvas of continuous ink polylines, in the environment's line model.

    Each polyline is simplified (Douglas-Peucker, ``tolerance`` pixels, under half a pixel) to its
    corners, which are rounded to pixels and drawn with :func:`torchrl_sketch.canvas.rasterize_strokes`:
    a straight pen move is inked exactly as the canvas draws it, while deviations larger than the
    tolerance stay visible.
    """
    corners = []
    for stroke in strokes:
        points = cv2.approxPolyDP(np.asarray(stroke, np.float32).reshape(-1, 1, 2), tolerance, False).reshape(-1, 2)
        corners.append(np.clip(np.floor(points.astype(np.float64) + 0.5).astype(np.int64), 0, canvas_size - 1))
    return cv.rasterize_strokes(corners, canvas_size)


def rasterize_ink_image(strokes: list[np.ndarray], canvas_size: int, image_size: int) -> np.ndarray:
    """High-resolution uint8 image (255 = ink) of the ink, one canvas pixel wide, anti-aliased."""
    scale = image_size / canvas_size
    image = np.zeros((image_size, image_size), np.uint8)
    width = max(1, int(round(scale)))
    for stroke in strokes:
        points = ((np.asarray(stroke) + 0.5) * scale * 16).astype(np.int32).reshape(-1, 1, 2)
        if len(points) == 1:
            points = np.repeat(points, 2, axis=0)
        cv2.polylines(image, [points], False, 255, width, cv2.LINE_AA, shift=4)
    return image
