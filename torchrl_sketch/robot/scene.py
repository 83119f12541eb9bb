"""An arm draws on a whiteboard in SAPIEN 3: PD joint tracking, ink, collision reports and camera views.

The articulated robot (the arm's URDF with the marker mounted, :mod:`torchrl_sketch.robot.arm`)
follows a timed joint trajectory (:mod:`torchrl_sketch.robot.trajectory`) with its PD joint drives:
every physics step the drive targets are the trajectory's positions and velocities at that time.
Gravity and Coriolis forces are compensated (``compute_passive_force``), as a real arm's controller
does.

Ink: the felt tip has no collision shape; wherever the tip is within ``ink_threshold`` of the
board's drawn surface (or past it) inside the drawing area, the board is marked. Ink is recorded in
board coordinates and mapped back through the gridmap, so it does not depend on the renderer and a
perfect execution reproduces the commanded canvas.

Collisions: the moving links and the marker collide with the arm's fixed links
(``arm.collision.fixed_links``: a humanoid's trunk, an arm's base) and the board; moving links do
not collide with each other (neighbours overlap at the joints by construction). PhysX reports every
pair closer than the obstacles' contact offset, so each step yields the clearance of every moving
link near a fixed link or the board, and a touch (separation <= 0) is a collision.

Rendering: only with a Vulkan device (``sapien.render.RenderSystem()`` succeeds). Without one the
robot is loaded without its visuals (SAPIEN's URDF loader creates render materials while parsing
them), and the run still simulates, inks and checks collisions. The arm's two camera views
(``arm.views``, placed in the board frame) film the run; the ink appears on the board as a texture
that follows the tip.
"""

from __future__ import annotations

import functools
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from torchrl_sketch import canvas as cv
from torchrl_sketch.robot.arm import TIP_LINK, ArmSpec, CameraView, write_urdf
from torchrl_sketch.robot.gridmap import Gridmap
from torchrl_sketch.robot.trajectory import JointTrajectory

BOARD_NAME = "whiteboard"
OBSTACLE_CONTACT_OFFSET = 0.05  # m: moving links closer than this to a fixed link or the board report a clearance
INSTALL_VULKAN_HINT = (
    "install a Vulkan device: on a CPU-only Debian/Ubuntu machine `sudo bash ../shared/scripts/install-cpu-vulkan` "
    "(Mesa lavapipe), then `export VK_ICD_FILENAMES=/usr/share/vulkan/icd.d/lvp_icd.json`"
)
INK_COLOUR = (20, 30, 150)  # RGB of the marker's ink on the board texture
BOARD_COLOUR = (245, 245, 242)  # RGB of the whiteboard (and of the ink texture's background)


@dataclass(frozen=True)
class SimConfig:
    """Simulation settings; the values are ``robot.sim`` of ``conf/robot/sapien.yaml`` (units there)."""

    timestep: float
    stiffness: float
    damping: float
    force_limit: float
    settle_time: float
    ink_threshold: float
    image_size: int
    render: str
    camera_width: int
    camera_height: int
    camera_fps: float
    ink_texture_size: int

    def __post_init__(self):
        if self.render not in ("auto", "on", "off"):
            raise ValueError(f"sim.render must be 'auto', 'on' or 'off', got {self.render!r}")


@functools.lru_cache(maxsize=1)
def render_device_error() -> str | None:
    """``None`` if SAPIEN can create a Vulkan render system here, else SAPIEN's reason."""
    import sapien

    try:
        sapien.render.RenderSystem()
    except Exception as error:  # noqa: BLE001 - SAPIEN raises RuntimeError (or its own errors) without a device
        return str(error) or type(error).__name__
    return None


def render_device_available() -> bool:
    return render_device_error() is None


def check_render_request(config: SimConfig) -> None:
    """``render=on`` without a Vulkan device: fail now, before any work, saying how to get one."""
    if config.render == "on" and (error := render_device_error()):
        raise RuntimeError(f"robot.sim.render=on but SAPIEN found no Vulkan device ({error}); "
                           f"{INSTALL_VULKAN_HINT}, or use robot.sim.render=auto to run without camera output")


@dataclass
class Contact:
    """The closest approach of one moving link to one obstacle (``"fixed links"`` or ``"board"``; ``separation`` < 0: penetration)."""

    link: str
    obstacle: str
    separation: float
    time: float

    @property
    def collides(self) -> bool:
        return self.separation <= 0.0


@dataclass
class Execution:
    """What a simulated drawing produced.

    ``ink_strokes``: continuous canvas ``(x, y)`` polylines the tip drew; ``canvas``: uint8
    ``[M, M]`` binary executed sketch; ``image``: uint8 ``[S, S]`` high-resolution one (255 = ink).
    Sampled every physics step: ``times``, ``q_command`` / ``q_actual`` / ``qvel`` (rad, rad/s),
    ``tip`` (root-frame marker-tip positions), ``inking``, ``segment`` (index of the path segment
    being followed: the trajectory from path point ``k`` to ``k + 1``; ``len(path) - 1`` while holding
    at the end). ``contacts``: each moving link's closest approach to the fixed links and the board
    when it came within the obstacles' contact offset. ``frames``: RGB frames, the camera views side by side
    (empty when not rendered); ``rendered``, ``render_note`` and ``render_seconds``.
    """

    ink_strokes: list[np.ndarray]
    canvas: np.ndarray
    image: np.ndarray
    times: np.ndarray
    q_command: np.ndarray
    q_actual: np.ndarray
    qvel: np.ndarray
    tip: np.ndarray
    inking: np.ndarray
    segment: np.ndarray
    contacts: list[Contact] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    rendered: bool = False
    render_note: str = ""
    render_seconds: float = 0.0

    @property
    def duration(self) -> float:
        return float(self.times[-1]) if len(self.times) else 0.0


def look_at(eye, target) -> np.ndarray:
    """SAPIEN camera pose (x forward, y left, z up) at ``eye`` looking at ``target``."""
    forward = np.asarray(target, float) - np.asarray(eye, float)
    forward /= np.linalg.norm(forward)
    left = np.cross([0.0, 0.0, 1.0], forward)
    if np.linalg.norm(left) < 1e-6:
        raise ValueError(f"camera at {list(eye)} looks straight up or down at {list(target)}; tilt it a little")
    left /= np.linalg.norm(left)
    matrix = np.eye(4)
    matrix[:3, :3] = np.stack([forward, left, np.cross(forward, left)], axis=1)
    matrix[:3, 3] = eye
    return matrix


class DrawingScene:
    """A SAPIEN scene with the arm, a floor, the whiteboard of ``gridmap`` and (if rendering) lights and cameras."""

    def __init__(self, gridmap: Gridmap, config: SimConfig, arm: ArmSpec):
        import sapien

        self.gridmap, self.config, self.arm = gridmap, config, arm
        check_render_request(config)
        device_error = None if config.render == "off" else render_device_error()
        self.rendered = config.render != "off" and device_error is None
        if self.rendered:
            self.render_note = "rendered with SAPIEN's Vulkan renderer"
        elif config.render == "off":
            self.render_note = "rendering disabled (robot.sim.render=off): no camera output"
        else:
            self.render_note = (f"no Vulkan device ({device_error}): camera rendering skipped, physics, ink and "
                                f"collision checks ran; to render, {INSTALL_VULKAN_HINT}")
        systems = [sapien.physx.PhysxCpuSystem()] + ([sapien.render.RenderSystem()] if self.rendered else [])
        self.scene = sapien.Scene(systems)
        self.scene.timestep = config.timestep
        self._sapien = sapien
        self._load_robot()
        self._build_world()
        self.cameras = []
        if self.rendered:
            self._build_ink_layer()
            self._build_cameras()

    # ------------------------------------------------------------------------------- building
    def _load_robot(self) -> None:
        loader = self.scene.create_urdf_loader()
        loader.fix_root_link = True
        with tempfile.TemporaryDirectory() as folder:
            builders, _, _ = loader.parse(str(write_urdf(self.arm, Path(folder), visuals=self.rendered)))
        fixed = set(self.arm.fixed_links)
        for link in builders[0].link_builders:
            # moving links ignore each other (bit 1), fixed links each other (bit 2): moving vs fixed is checked
            link.collision_groups[2] |= 2 if link.name in fixed else 1
        self.robot = builders[0].build(fix_root_link=True)
        self.joints = self.robot.get_active_joints()
        for joint in self.joints:
            joint.set_drive_property(self.config.stiffness, self.config.damping, self.config.force_limit)
            joint.set_friction(0.0)
        self.tip = self.robot.find_link_by_name(TIP_LINK)
        for link in self.robot.get_links():
            if link.name in fixed:
                for shape in link.get_collision_shapes():
                    shape.set_contact_offset(OBSTACLE_CONTACT_OFFSET)

    def _board_pose(self, offset: float) -> np.ndarray:
        """Pose whose x axis runs into the board and y, z along canvas left and up, ``offset`` along the normal."""
        right, down, normal = self.gridmap.board.axes()
        pose = np.eye(4)
        pose[:3, :3] = np.stack([-normal, -right, -down], axis=1)
        pose[:3, 3] = np.asarray(self.gridmap.board.centre) + normal * offset
        return pose

    def _build_world(self) -> None:
        sapien = self._sapien
        board = self.gridmap.board
        half = [board.thickness / 2, board.size[0] / 2, board.size[1] / 2]
        builder = self.scene.create_actor_builder()
        builder.add_box_collision(half_size=half)
        if self.rendered:
            builder.add_box_visual(half_size=half, material=[*(np.asarray(BOARD_COLOUR) / 255.0), 1.0])
        builder.set_initial_pose(sapien.Pose(self._board_pose(-board.thickness / 2)))
        self.board = builder.build_static(BOARD_NAME)
        for shape in self.board.find_component_by_type(sapien.physx.PhysxRigidStaticComponent).get_collision_shapes():
            shape.set_contact_offset(OBSTACLE_CONTACT_OFFSET)
        floor = self.scene.create_actor_builder()
        floor_pose = sapien.Pose([0, 0, self.arm.floor_z], [0.7071068, 0, -0.7071068, 0])
        floor.add_plane_collision(floor_pose)
        if self.rendered:
            floor.add_plane_visual(floor_pose, [10, 10, 10], [0.55, 0.5, 0.45, 1])
        floor.build_static("floor")

    def _build_ink_layer(self) -> None:
        """A textured square over the drawing area, 0.3 mm in front of the surface; the texture is the ink."""
        sapien = self._sapien
        side = self.gridmap.drawing_size / 2
        vertices = np.array([[0, -side, -side], [0, side, -side], [0, side, side], [0, -side, side]], np.float32)
        # texture (u, v) = (column, row) of the drawing seen from the robot's side: canvas x, canvas y
        uvs = np.array([[1, 1], [0, 1], [0, 0], [1, 0]], np.float32)
        normals = np.repeat([[-1.0, 0.0, 0.0]], 4, axis=0).astype(np.float32)
        triangles = np.array([[0, 2, 1], [0, 3, 2]], np.uint32)
        size = self.config.ink_texture_size
        self.ink_pixels = np.full((size, size, 4), 255, np.uint8)
        self.ink_pixels[..., :3] = BOARD_COLOUR
        self.ink_texture = sapien.render.RenderTexture2D(self.ink_pixels, "R8G8B8A8Unorm")
        material = sapien.render.RenderMaterial(base_color=[1.0, 1.0, 1.0, 1.0], roughness=0.9)
        material.base_color_texture = self.ink_texture
        body = sapien.render.RenderBodyComponent()
        body.attach(sapien.render.RenderShapeTriangleMesh(vertices, triangles, normals, uvs, material))
        entity = sapien.Entity()
        entity.add_component(body)
        entity.set_pose(sapien.Pose(self._board_pose(0.0003)))
        self.scene.add_entity(entity)
        self._ink_dirty = False

    def _build_cameras(self) -> None:
        sapien = self._sapien
        self.scene.set_ambient_light([0.4, 0.4, 0.4])
        self.scene.add_directional_light([0.5, 0.3, -1.0], [0.8, 0.8, 0.8], shadow=True)
        self.scene.add_point_light([-0.2, 0.2, 0.9], [0.6, 0.6, 0.6])
        for view in self.arm.views:
            camera = self.scene.add_camera(view.name, self.config.camera_width, self.config.camera_height,
                                           math.radians(view.fov_deg), 0.02, 10.0)
            camera.entity.set_pose(sapien.Pose(look_at(*self.view_in_base_frame(view))))
            self.cameras.append(camera)

    def view_in_base_frame(self, view: CameraView) -> tuple[np.ndarray, np.ndarray]:
        """Eye and target of ``view`` in the arm's base frame: its board-frame offsets from the board centre."""
        axes = np.stack(self.gridmap.board.axes(), axis=1)  # columns: canvas right, canvas down, out of the face
        centre = np.asarray(self.gridmap.board.centre)
        return centre + axes @ np.asarray(view.eye), centre + axes @ np.asarray(view.target)

    # ------------------------------------------------------------------------------- running
    def on_board(self, tip_targets: np.ndarray) -> np.ndarray:
        """Which path points are on the drawn surface (pen down)."""
        _, height = self.gridmap.to_canvas(tip_targets)
        return height < self.config.ink_threshold

    def _ink_texture_point(self, xy: np.ndarray) -> tuple[int, int]:
        """Texture pixel (column, row) of a continuous canvas point; the texture spans the drawing area."""
        scale = self.config.ink_texture_size / self.gridmap.canvas_size
        column, row = (np.asarray(xy) + 0.5) * scale
        return int(round(column * 16)), int(round(row * 16))  # 4 fractional bits for cv2's shift

    def _draw_ink(self, previous_xy: np.ndarray | None, xy: np.ndarray) -> None:
        width = max(1, int(round(self.config.ink_texture_size / self.gridmap.canvas_size)))
        start = self._ink_texture_point(previous_xy if previous_xy is not None else xy)
        cv2.line(self.ink_pixels, start, self._ink_texture_point(xy), (*INK_COLOUR, 255), width, cv2.LINE_AA, shift=4)
        self._ink_dirty = True

    def capture(self) -> np.ndarray:
        """One frame: every camera view side by side, each labelled with its name."""
        if self._ink_dirty:
            self.ink_texture.upload(self.ink_pixels)
            self._ink_dirty = False
        self.scene.update_render()
        pictures = []
        for camera in self.cameras:
            camera.take_picture()
            rgb = (np.clip(camera.get_picture("Color")[..., :3], 0, 1) * 255).astype(np.uint8)
            cv2.putText(rgb, camera.name.replace("_", " "), (12, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (20, 20, 20), 2, cv2.LINE_AA)
            pictures.append(rgb)
        return np.concatenate(pictures, axis=1)

    def _record_contacts(self, closest: dict, time: float) -> None:
        """Keep, per (arm link, obstacle), the smallest separation PhysX reports this step."""
        for contact in self.scene.get_contacts():
            names = [body.entity.name for body in contact.bodies]
            obstacle = next((n for n in names if n in self.arm.fixed_links or n == BOARD_NAME), None)
            link = next((n for n in names if n not in self.arm.fixed_links and n not in (BOARD_NAME, "floor")), None)
            if obstacle is None or link is None or not contact.points:
                continue
            separation = min(point.separation for point in contact.points)
            key = (link, "board" if obstacle == BOARD_NAME else "fixed links")
            if key not in closest or separation < closest[key].separation:
                closest[key] = Contact(link, key[1], float(separation), time)

    def _set_drive(self, target: np.ndarray, velocity: np.ndarray) -> None:
        for joint, value, speed in zip(self.joints, target, velocity):
            joint.set_drive_target(float(value))
            joint.set_drive_velocity_target(float(speed))

    def execute(self, trajectory: JointTrajectory) -> Execution:
        """Start at the trajectory's first point (pen lifted) and follow it; returns ink, logs, contacts and frames.

        Every physics step drives the PD targets with the trajectory's positions and velocities at
        the step's end time; after the trajectory's end the last point is held ``settle_time``.
        """
        import time as clock

        config, gridmap = self.config, self.gridmap
        steps = math.ceil(trajectory.duration / config.timestep - 1e-9) + int(round(config.settle_time / config.timestep))
        times = np.arange(1, steps + 1) * config.timestep
        targets, velocities, segments = trajectory.sample(times)
        segments = np.where(times > trajectory.duration, trajectory.path_points - 1, segments)
        q_start = trajectory.positions[0]
        self.robot.set_qpos(q_start.astype(np.float32))
        self.robot.set_qvel(np.zeros(len(self.joints), np.float32))
        self._set_drive(q_start, np.zeros(len(self.joints)))
        half_area = gridmap.canvas_size / 2 + 0.5
        centre = (gridmap.canvas_size - 1) / 2
        frame_every = max(1, int(round(1.0 / (config.camera_fps * config.timestep))))
        tips, actual, speeds, inking, frames, strokes, current = [], [], [], [], [], [], []
        closest: dict = {}
        render_seconds = 0.0
        for step, (target, velocity) in enumerate(zip(targets, velocities)):
            self._set_drive(target, velocity)
            self.robot.set_qf(self.robot.compute_passive_force(gravity=True, coriolis_and_centrifugal=True))
            self.scene.step()
            tip = np.asarray(self.tip.entity_pose.p, dtype=np.float64)
            xy, height = gridmap.to_canvas(tip)
            inside = bool(np.all(np.abs(xy[0] - centre) <= half_area))
            touching = bool(height[0] < config.ink_threshold) and inside
            if touching:
                if self.rendered:
                    self._draw_ink(current[-1] if current else None, xy[0])
                current.append(xy[0])
            elif current:
                strokes.append(np.asarray(current))
                current = []
            self._record_contacts(closest, (step + 1) * config.timestep)
            tips.append(tip)
            actual.append(np.asarray(self.robot.get_qpos(), dtype=np.float64))
            speeds.append(np.asarray(self.robot.get_qvel(), dtype=np.float64))
            inking.append(touching)
            if self.cameras and step % frame_every == 0:
                start = clock.perf_counter()
                frames.append(self.capture())
                render_seconds += clock.perf_counter() - start
        if current:
            strokes.append(np.asarray(current))
        if self.cameras:
            start = clock.perf_counter()
            frames.append(self.capture())  # the finished drawing
            render_seconds += clock.perf_counter() - start
        return Execution(
            ink_strokes=strokes,
            canvas=rasterize_ink(strokes, gridmap.canvas_size),
            image=rasterize_ink_image(strokes, gridmap.canvas_size, config.image_size),
            times=times,
            q_command=targets,
            q_actual=np.asarray(actual),
            qvel=np.asarray(speeds),
            tip=np.asarray(tips),
            inking=np.asarray(inking),
            segment=segments,
            contacts=sorted(closest.values(), key=lambda c: c.separation),
            frames=frames,
            rendered=self.rendered,
            render_note=self.render_note,
            render_seconds=render_seconds,
        )


def rasterize_ink(strokes: list[np.ndarray], canvas_size: int, tolerance: float = 0.3) -> np.ndarray:
    """Binary ``[M, M]`` canvas of continuous ink polylines, in the environment's line model.

    Each polyline is simplified (Douglas-Peucker, ``tolerance`` pixels, under half a pixel) to its
    corners, which are rounded to pixels and drawn with :func:`torchrl_sketch.canvas.rasterize_strokes`:
    a straight pen move is inked exactly as the canvas draws it, while deviations larger than the
    tolerance stay visible. ``tolerance=0`` keeps every point, for tips sampled once per move (the
    kinematic robot): merging collinear moves into one line would ink other pixels than the moves do.
    """
    corners = []
    for stroke in strokes:
        points = np.asarray(stroke, np.float32).reshape(-1, 2)
        if tolerance > 0:
            points = cv2.approxPolyDP(points.reshape(-1, 1, 2), tolerance, False).reshape(-1, 2)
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
