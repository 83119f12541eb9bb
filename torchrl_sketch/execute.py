"""TEO draws a sketch: ``python -m torchrl_sketch.execute [robot=sapien|kinematic|plotter] [sketch.category=...] [sketch.file=PATH]``.

Reference (a Quick, Draw! drawing, or the user's own ndjson / SVG / PNG / JPEG file) -> waypoints
(the agent redrawing it, the expert's plan, or a ``waypoints.json``) -> robot cartesian gridmap
(Eq. 7) -> batched IK on TEO's right arm -> SAPIEN execution (``robot=sapien``) or forward
kinematics only (``robot=kinematic``). Everything lands in the Hydra run directory: the waypoint
plot, the executed sketch (84 px and high resolution), the camera video (MP4 and GIF) with a
contact sheet of key frames, the joint trajectory, the strokes as SVG, the end-effector path as CSV
and ``metrics.json`` (similarities, tracking error in mm, pen contact, penetration, joint speeds,
collisions, timings). ``robot=plotter`` hands the waypoints to a pen plotter instead
(:data:`PEN_BACKENDS`: ``plot.svg``, ``plot.hpgl``, ``plot.gcode``; docs/plotter.md).

As a function (for a web service or a notebook): ``run(compose_config("execute", overrides), out_dir)``
returns the metrics dict and writes the same files into ``out_dir``.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig

from torchrl_sketch import canvas as cv
from torchrl_sketch.config import to_container  # importing it registers the config schemas
from torchrl_sketch.data import Drawing, build_references, drawing_to_canvas, load_category, rasterize
from torchrl_sketch.data.images import read_sketch_file
from torchrl_sketch.evaluation.figures import sketch_figure
from torchrl_sketch.robot.gridmap import Gridmap, Whiteboard, pen_path
from torchrl_sketch.robot.kinematics import IKConfig, IKResult, TeoArm, solve_path
from torchrl_sketch.robot.outputs import pen_down_strokes
from torchrl_sketch.runs import REPO_ROOT, start_run

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------ waypoint sources
def agent_waypoints(drawing: Drawing, cfg: DictConfig) -> np.ndarray:
    """The greedy agent's pen positions while it redraws ``drawing`` for ``max_moves`` steps."""
    from torchrl_sketch.models import load_agent

    return _episode_waypoints(drawing, cfg, lambda references: load_agent(resolve_path(cfg.checkpoint), cfg.device))


def expert_waypoints(drawing: Drawing, cfg: DictConfig) -> np.ndarray:
    """The closed-loop expert's pen positions while it redraws ``drawing``, up to its last pen-down move."""
    from torchrl_sketch.training.expert import build_expert, expert_policy

    def expert(references):
        strokes = [drawing_to_canvas(drawing, cv.CANVAS_SIZE)]
        return expert_policy(build_expert(references, strokes, cfg.max_moves, int(cfg.expert.min_gain)))

    waypoints = _episode_waypoints(drawing, cfg, expert)
    drawn = np.nonzero(waypoints[:, 2])[0]
    return waypoints[: int(drawn[-1]) + 1] if len(drawn) else waypoints[:1]


def _episode_waypoints(drawing: Drawing, cfg: DictConfig, make_policy) -> np.ndarray:
    """One ``max_moves``-step episode of the policy ``make_policy(references)`` on ``drawing``, as waypoints."""
    from torchrl_sketch.envs import SketchEnv, run_episodes

    references = build_references([drawing], [drawing.category], cv.CANVAS_SIZE).to(cfg.device)
    env = SketchEnv(references, batch_size=1, pixel_strokes=cfg.max_moves, total_strokes=cfg.max_moves, seed=cfg.seed,
                    device=cfg.device)
    return run_episodes(env, make_policy(references)).waypoints[0].numpy()


# A policy maps the reference drawing and the run's config to waypoints (x, y, pen_down).
POLICIES: dict[str, Callable[[Drawing, DictConfig], np.ndarray]] = {"agent": agent_waypoints, "expert": expert_waypoints}


def resolve_path(value: str | Path) -> Path:
    """Relative paths of the project's own files (checkpoint, URDF) are relative to the repository root."""
    path = Path(value)
    return path if path.is_absolute() else REPO_ROOT / path


def load_waypoints_json(path: str | Path) -> tuple[int, np.ndarray]:
    """``{"canvas_size": M, "waypoints": [[x, y, pen_down], ...]}`` -> ``(M, int64 [T, 3])``, validated."""
    path = Path(path)
    try:
        content = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"{path}: cannot read waypoints JSON ({error})") from error
    if not isinstance(content, dict) or "waypoints" not in content:
        raise ValueError(f'{path}: expected an object {{"canvas_size": M, "waypoints": [[x, y, pen_down], ...]}}')
    size = int(content.get("canvas_size", cv.CANVAS_SIZE))
    waypoints = np.asarray(content["waypoints"])
    if waypoints.ndim != 2 or waypoints.shape[1] != 3 or len(waypoints) == 0:
        raise ValueError(f"{path}: waypoints must be a non-empty list of [x, y, pen_down] rows, got shape {waypoints.shape}")
    waypoints = waypoints.astype(np.int64)
    outside = np.nonzero((waypoints[:, :2] < 0).any(1) | (waypoints[:, :2] >= size).any(1) | ~np.isin(waypoints[:, 2], (0, 1)))[0]
    if len(outside):
        row = int(outside[0])
        raise ValueError(
            f"{path}: waypoint {row} = {waypoints[row].tolist()} is outside the {size}x{size} canvas or pen_down is not 0/1"
        )
    return size, waypoints


def commanded_canvas(waypoints: np.ndarray, canvas_size: int) -> np.ndarray:
    """The canvas the waypoints draw with the environment's line model."""
    return cv.rasterize_strokes(pen_down_strokes(waypoints), canvas_size)


# -------------------------------------------------------- components, built from the composed config
def make_gridmap(robot_cfg: DictConfig, canvas_size: int = cv.CANVAS_SIZE) -> Gridmap:
    """The whiteboard and gridmap of ``robot.board`` / ``robot.gridmap``."""
    board = to_container(robot_cfg.board)
    whiteboard = Whiteboard(**{key: tuple(value) if isinstance(value, list) else value for key, value in board.items()})
    return Gridmap(whiteboard, cell_size=robot_cfg.gridmap.cell_size, pen_lift=robot_cfg.gridmap.pen_lift, canvas_size=canvas_size)


def make_ik_config(robot_cfg: DictConfig) -> IKConfig:
    return IKConfig(**to_container(robot_cfg.ik))


def make_sim_config(robot_cfg: DictConfig):
    from torchrl_sketch.robot.scene import SimConfig

    if robot_cfg.sim is None:
        raise ValueError(f"robot={robot_cfg.name} has no simulation settings (robot.sim is null); use robot=sapien")
    return SimConfig(**to_container(robot_cfg.sim))


def plan(waypoints: np.ndarray, gridmap: Gridmap, arm: TeoArm, ik: IKConfig, retreat: float
         ) -> tuple[np.ndarray, np.ndarray, IKResult]:
    """Marker path (rows ``(x, y, on_board)``), its root-frame targets and the IK solution of all of them.

    After the last waypoint the marker lifts in place, then backs off to ``retreat`` metres in front
    of the board centre (``robot.gridmap.retreat``), leaving the finished drawing in view: in front of
    the centre rather than of the last point, which may lie on the edge of the arm's reach.
    """
    states = pen_path(waypoints)
    if states[-1, 2]:
        states = np.vstack([states, [states[-1, 0], states[-1, 1], 0]])
    targets = gridmap.targets(states)
    if retreat > 0:
        states = np.vstack([states, states[-1:]])
        targets = np.vstack([targets, np.asarray(gridmap.board.centre) + retreat * gridmap.board.axes()[2]])
    result = solve_path(arm, torch.as_tensor(targets), torch.as_tensor(gridmap.approach), ik)
    return states, targets, result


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


def reference_drawing(cfg: DictConfig) -> tuple[Drawing, str]:
    """The reference drawing and a label: ``sketch.file`` if given, else ``sketch.category`` / ``sketch.index``."""
    if cfg.sketch.file:
        path = Path(cfg.sketch.file).expanduser()
        drawing = read_sketch_file(path, cfg.sketch.index)
        entry = f" #{cfg.sketch.index}" if path.suffix.lower() == ".ndjson" else ""
        return drawing, f"{path.name}{entry} ({len(drawing.strokes)} strokes)"
    drawings = load_category(cfg.data.root, cfg.sketch.category, limit=cfg.sketch.index + 1)
    if len(drawings) <= cfg.sketch.index:
        raise ValueError(f"sketch.index={cfg.sketch.index} but {cfg.sketch.category!r} has only {len(drawings)} drawings")
    drawing = drawings[cfg.sketch.index]
    return drawing, f"{cfg.sketch.category} #{cfg.sketch.index} ({drawing.key_id})"


# ------------------------------------------------------------------------------------- the run
def sketch_waypoints(cfg: DictConfig) -> tuple[int, np.ndarray, np.ndarray, str, str]:
    """``(canvas size, waypoints, reference canvas, label, source)``: the ``waypoints`` file, or the policy redrawing the sketch."""
    if cfg.waypoints:
        size, waypoints = load_waypoints_json(cfg.waypoints)
        reference, label, source = commanded_canvas(waypoints, size), Path(cfg.waypoints).name, "waypoints"
    else:
        drawing, label = reference_drawing(cfg)
        size, reference, source = cv.CANVAS_SIZE, rasterize(drawing, cv.CANVAS_SIZE), cfg.policy.value
        waypoints = POLICIES[source](drawing, cfg)
    log.info("sketch: %s, waypoints from %s (%d moves)", label, source, len(waypoints) - 1)
    return size, waypoints, reference, label, source


def run(cfg: DictConfig, out_dir: str | Path, progress: Callable[[str], None] = lambda stage: None) -> dict:
    """Check the config, plan, solve, execute and write every output of one sketch into ``out_dir``.

    The function entry of ``python -m torchrl_sketch.execute``: ``cfg`` is a composed ``execute``
    config (``torchrl_sketch.config.compose_config("execute", overrides)``); returns the metrics that
    ``out_dir/metrics.json`` holds. ``progress`` is told each stage as it begins: ``"planning"``,
    ``"simulating"`` or ``"kinematics"``, ``"writing outputs"`` (the browser app's robot jobs show it).
    """
    from torchrl_sketch.robot import outputs

    out_dir = start_run(cfg, Path(out_dir))
    if cfg.robot.name in PEN_BACKENDS:
        return run_pen_backend(cfg, out_dir, progress)
    gridmap = make_gridmap(cfg.robot, cv.CANVAS_SIZE)
    sim_config = make_sim_config(cfg.robot) if cfg.robot.simulate else None
    if sim_config is not None:
        from torchrl_sketch.robot.scene import check_render_request

        check_render_request(sim_config)
    size, waypoints, reference, label, source = sketch_waypoints(cfg)
    if size != cv.CANVAS_SIZE:
        gridmap = make_gridmap(cfg.robot, size)
    progress("planning")
    commanded = commanded_canvas(waypoints, size)
    arm = TeoArm(resolve_path(cfg.robot.urdf))
    start = time.perf_counter()
    states, targets, ik = plan(waypoints, gridmap, arm, make_ik_config(cfg.robot), cfg.robot.gridmap.retreat)
    ik_seconds = time.perf_counter() - start
    reached = arm.forward(ik.q)[:, :3, 3].detach().numpy()
    drawn = len(targets) - (1 if cfg.robot.gridmap.retreat > 0 else 0)  # the path without the final retreat
    joint_step_deg = float(torch.rad2deg((ik.q[1:drawn] - ik.q[: drawn - 1]).abs().max())) if drawn > 1 else 0.0
    log.info("IK: %d targets in %.3f s, max error %.3f mm, max joint step along the sketch %.2f deg", len(targets),
             ik_seconds, ik.max_position_error * 1e3, joint_step_deg)

    metrics: dict = {
        "sketch": label,
        "source": source,
        "robot": cfg.robot.name,
        "moves": int(len(waypoints) - 1),
        "path_points": int(len(targets)),
        "ik_seconds": ik_seconds,
        "ik_max_error_m": ik.max_position_error,
        "ik_max_tilt_deg": float(ik.tilt_deg.max()),
        "ik_max_joint_step_deg": joint_step_deg,  # between neighbouring targets of the sketch (a branch flip shows here)
    }
    progress("simulating" if sim_config is not None else "kinematics")
    if sim_config is not None:
        from torchrl_sketch.robot.scene import DrawingScene
        from torchrl_sketch.robot.tracking import execution_metrics

        scene = DrawingScene(gridmap, sim_config, arm.urdf_path)
        log.info("SAPIEN: %s", scene.render_note)
        start = time.perf_counter()
        execution = scene.execute(ik.q.detach().numpy(), targets)
        metrics["sim_wall_seconds"] = time.perf_counter() - start
        metrics["sim_time_s"] = execution.duration
        metrics["rendered"] = execution.rendered
        metrics["render_note"] = execution.render_note
        metrics.update(execution_metrics(execution, targets, scene.on_board(targets), gridmap, sim_config.ink_threshold,
                                         sim_config.joint_speed_limit_deg))
        executed, image = execution.canvas, execution.image
        np.savez_compressed(
            out_dir / "execution.npz", times=execution.times, q_command=execution.q_command, q_actual=execution.q_actual,
            qvel=execution.qvel, tip=execution.tip, inking=execution.inking, segment=execution.segment,
        )
        if execution.frames:
            start = time.perf_counter()
            videos = outputs.save_video(execution.frames, out_dir, sim_config.camera_fps)
            metrics.update(videos)
            metrics["frames"] = len(execution.frames)
            metrics["frame_size"] = list(execution.frames[0].shape[1::-1])
            metrics["render_seconds"] = execution.render_seconds
            metrics["render_ms_per_frame"] = 1e3 * execution.render_seconds / len(execution.frames)
            metrics["video_write_seconds"] = time.perf_counter() - start
    else:
        from torchrl_sketch.robot.scene import rasterize_ink, rasterize_ink_image

        ink = kinematic_ink(reached, gridmap, cfg.robot.ink_threshold)
        executed, image = rasterize_ink(ink, size, tolerance=0.0), rasterize_ink_image(ink, size, cfg.robot.image_size)
    executed_t, reference_t, commanded_t = (torch.from_numpy(a) for a in (executed, reference, commanded))
    metrics.update(
        similarity_to_reference=float(cv.similarity(executed_t, reference_t)),
        mse_similarity_to_reference=float(cv.mse_similarity(executed_t, reference_t)),
        similarity_to_commanded=float(cv.similarity(executed_t, commanded_t)),
        mse_similarity_to_commanded=float(cv.mse_similarity(executed_t, commanded_t)),
        commanded_similarity_to_reference=float(cv.similarity(commanded_t, reference_t)),
    )

    import imageio.v2 as imageio

    progress("writing outputs")
    imageio.imwrite(out_dir / "executed_84.png", (255 * (1 - executed)).astype(np.uint8))
    imageio.imwrite(out_dir / f"executed_{image.shape[0]}.png", 255 - image)
    sketch_figure(out_dir / "waypoints.png", reference, commanded, waypoints, f"{label}: {source}")
    outputs.write_svg(waypoints, out_dir / "strokes.svg", size, gridmap.cell_size)
    outputs.write_end_effector_csv(out_dir / "end_effector_path.csv", states, targets, reached, gridmap)
    outputs.write_joint_csv(out_dir / "joint_trajectory.csv", ik.q.detach().numpy(), arm.joint_names)
    (out_dir / "waypoints.json").write_text(json.dumps({"canvas_size": size, "waypoints": waypoints.tolist()}))
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    log.info("metrics: %s", json.dumps(metrics))
    return metrics


# --------------------------------------------------------- backends without an arm (pen plotters)
def _plotter(waypoints: np.ndarray, robot_cfg: DictConfig, out_dir: Path) -> dict:
    from torchrl_sketch.robot.plotter import write_plot

    return write_plot(waypoints, robot_cfg.plot, out_dir)


# robot.name -> backend(waypoints, robot config, out_dir) -> its metrics; it writes its own files.
PEN_BACKENDS: dict[str, Callable[[np.ndarray, DictConfig, Path], dict]] = {"plotter": _plotter}


def run_pen_backend(cfg: DictConfig, out_dir: Path, progress: Callable[[str], None]) -> dict:
    """The waypoints of ``cfg`` handed to the ``robot.name`` backend of :data:`PEN_BACKENDS` (no IK, no simulation).

    Besides the backend's files, ``out_dir`` gets ``waypoints.json``, ``waypoints.png`` and ``metrics.json``.
    """
    size, waypoints, reference, label, source = sketch_waypoints(cfg)
    progress("writing outputs")
    commanded = commanded_canvas(waypoints, size)
    metrics = {
        "sketch": label, "source": source, "robot": cfg.robot.name, "moves": int(len(waypoints) - 1),
        "commanded_similarity_to_reference": float(cv.similarity(torch.from_numpy(commanded), torch.from_numpy(reference))),
        **PEN_BACKENDS[cfg.robot.name](waypoints, cfg.robot, out_dir),
    }
    sketch_figure(out_dir / "waypoints.png", reference, commanded, waypoints, f"{label}: {source}")
    (out_dir / "waypoints.json").write_text(json.dumps({"canvas_size": size, "waypoints": waypoints.tolist()}))
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    log.info("metrics: %s", json.dumps(metrics))
    return metrics


@hydra.main(config_path="../conf", config_name="execute", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    from hydra.core.hydra_config import HydraConfig

    return run(cfg, Path(HydraConfig.get().runtime.output_dir))


if __name__ == "__main__":
    main()
