"""TEO draws a sketch: ``python -m torchrl_sketch.execute [robot=sapien|kinematic] [sketch.category=...]``.

Waypoints (from a policy on a reference sketch, or a ``waypoints.json``) -> robot cartesian gridmap
(Eq. 7) -> batched IK on TEO's right arm -> SAPIEN execution (``robot=sapien``) or forward
kinematics only (``robot=kinematic``). Everything lands in the Hydra run directory: the waypoint
plot, the executed sketch (84 px and high resolution), camera frames and GIF, the joint trajectory,
the strokes as SVG, the end-effector path as CSV and ``metrics.json``.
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
from omegaconf import DictConfig, OmegaConf

from torchrl_sketch import canvas as cv
from torchrl_sketch.data import Drawing, build_references, drawing_to_canvas, load_category, rasterize
from torchrl_sketch.evaluation.figures import sketch_figure
from torchrl_sketch.runs import REPO_ROOT, record_run
from torchrl_sketch.robot.gridmap import Gridmap, Whiteboard, pen_path
from torchrl_sketch.robot.kinematics import IKConfig, IKResult, TeoArm, solve_path
from torchrl_sketch.robot.outputs import pen_down_strokes

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------ waypoint sources
def agent_waypoints(drawing: Drawing, cfg: DictConfig) -> np.ndarray:
    """The greedy agent's pen positions while it redraws ``drawing`` for ``max_moves`` steps."""
    from torchrl_sketch.envs import SketchEnv
    from torchrl_sketch.envs import run_episodes
    from torchrl_sketch.models import load_agent

    references = build_references([drawing], [drawing.category], cv.CANVAS_SIZE)
    env = SketchEnv(references, batch_size=1, pixel_strokes=cfg.max_moves, total_strokes=cfg.max_moves, seed=0)
    return run_episodes(env, load_agent(resolve_path(cfg.checkpoint))).waypoints[0].numpy()


def expert_waypoints(drawing: Drawing, cfg: DictConfig) -> np.ndarray:
    """The expert pen plan: ``canvas.trace_waypoints`` of the reference, cut to ``max_moves`` moves."""
    return cv.trace_waypoints(drawing_to_canvas(drawing, cv.CANVAS_SIZE))[: cfg.max_moves + 1]


# A policy maps the reference drawing and the run's config to waypoints (x, y, pen_down).
POLICIES: dict[str, Callable[[Drawing, DictConfig], np.ndarray]] = {"agent": agent_waypoints, "expert": expert_waypoints}


def resolve_path(value: str | Path) -> Path:
    """Relative paths in the config are relative to the repository root."""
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


# ---------------------------------------------------------------------------------- components
def make_gridmap(robot_cfg: DictConfig, canvas_size: int = cv.CANVAS_SIZE) -> Gridmap:
    board = robot_cfg.board
    whiteboard = Whiteboard(
        centre=tuple(board.centre), normal=tuple(board.normal), up=tuple(board.up), size=tuple(board.size), thickness=board.thickness
    )
    return Gridmap(whiteboard, cell_size=robot_cfg.gridmap.cell_size, pen_lift=robot_cfg.gridmap.pen_lift, canvas_size=canvas_size)


def make_ik_config(robot_cfg: DictConfig) -> IKConfig:
    return IKConfig(**OmegaConf.to_container(robot_cfg.ik, resolve=True))


def plan(waypoints: np.ndarray, gridmap: Gridmap, arm: TeoArm, ik: IKConfig) -> tuple[np.ndarray, np.ndarray, IKResult]:
    """Marker path (rows ``(x, y, on_board)``), its root-frame targets and the IK solution of all of them."""
    states = pen_path(waypoints)
    targets = gridmap.targets(states)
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
    """The reference drawing and a label, from ``sketch.category`` / ``sketch.index``."""
    drawings = load_category(cfg.data.root, cfg.sketch.category, limit=cfg.sketch.index + 1)
    if len(drawings) <= cfg.sketch.index:
        raise ValueError(f"sketch.index={cfg.sketch.index} but {cfg.sketch.category!r} has only {len(drawings)} drawings")
    drawing = drawings[cfg.sketch.index]
    return drawing, f"{cfg.sketch.category} #{cfg.sketch.index} ({drawing.key_id})"


# ------------------------------------------------------------------------------------- the run
def run(cfg: DictConfig, out_dir: Path, progress: Callable[[str], None] = lambda stage: None) -> dict:
    """Plan, solve, execute and write every output of one sketch into ``out_dir``; returns the metrics.

    ``progress`` is told each stage as it begins: ``"planning"``, ``"simulating"`` or ``"kinematics"``,
    ``"writing outputs"`` (the browser app's robot jobs show it).
    """
    from torchrl_sketch.robot import outputs

    torch.set_num_threads(cfg.threads)
    out_dir.mkdir(parents=True, exist_ok=True)
    if cfg.waypoints:
        size, waypoints = load_waypoints_json(cfg.waypoints)
        reference, label = commanded_canvas(waypoints, size), Path(cfg.waypoints).name
    else:
        if cfg.policy not in POLICIES:
            raise ValueError(f"unknown policy {cfg.policy!r}; available: {', '.join(POLICIES)}")
        drawing, label = reference_drawing(cfg)
        size, reference = cv.CANVAS_SIZE, rasterize(drawing, cv.CANVAS_SIZE)
        waypoints = POLICIES[cfg.policy](drawing, cfg)
    progress("planning")
    commanded = commanded_canvas(waypoints, size)
    gridmap = make_gridmap(cfg.robot, size)
    arm = TeoArm(REPO_ROOT / cfg.robot.urdf)
    start = time.perf_counter()
    states, targets, ik = plan(waypoints, gridmap, arm, make_ik_config(cfg.robot))
    ik_seconds = time.perf_counter() - start
    log.info("IK: %d targets in %.3f s, max error %.3f mm, max joint step %.2f deg", len(targets), ik_seconds, ik.max_position_error * 1e3, ik.max_joint_step_deg)
    reached = arm.forward(ik.q)[:, :3, 3].numpy()

    metrics: dict = {
        "sketch": label,
        "robot": cfg.robot.name,
        "moves": int(len(waypoints) - 1),
        "path_points": int(len(targets)),
        "ik_seconds": ik_seconds,
        "ik_max_error_m": ik.max_position_error,
        "ik_max_tilt_deg": float(ik.tilt_deg.max()),
        "ik_max_joint_step_deg": ik.max_joint_step_deg,
    }
    progress("simulating" if cfg.robot.simulate else "kinematics")
    if cfg.robot.simulate:
        from torchrl_sketch.robot.scene import DrawingScene, SimConfig

        scene = DrawingScene(gridmap, SimConfig(**OmegaConf.to_container(cfg.robot.sim, resolve=True)), arm.urdf_path)
        log.info("SAPIEN: %s", scene.render_note)
        start = time.perf_counter()
        execution = scene.execute(ik.q.numpy(), targets)
        metrics["sim_wall_seconds"] = time.perf_counter() - start
        metrics["sim_time_s"] = execution.duration
        metrics["rendered"] = execution.rendered
        metrics["render_note"] = execution.render_note
        executed, image = execution.canvas, execution.image
        np.savez_compressed(
            out_dir / "execution.npz", times=execution.times, q_command=execution.q_command, q_actual=execution.q_actual,
            tip=execution.tip, inking=execution.inking,
        )
        gif = outputs.save_frames(execution.frames, out_dir / "frames", cfg.robot.sim.camera_fps)
        metrics["video"] = gif.name if gif else None
    else:
        from torchrl_sketch.robot.scene import rasterize_ink, rasterize_ink_image

        ink = kinematic_ink(reached, gridmap, cfg.robot.ink_threshold)
        executed, image = rasterize_ink(ink, size), rasterize_ink_image(ink, size, cfg.robot.image_size)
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
    sketch_figure(out_dir / "waypoints.png", reference, commanded, waypoints, f"{label}: {cfg.policy if not cfg.waypoints else 'waypoints'}")
    outputs.write_svg(waypoints, out_dir / "strokes.svg", size, gridmap.cell_size)
    outputs.write_end_effector_csv(out_dir / "end_effector_path.csv", states, targets, reached, gridmap)
    outputs.write_joint_csv(out_dir / "joint_trajectory.csv", ik.q.numpy(), arm.joint_names)
    (out_dir / "waypoints.json").write_text(json.dumps({"canvas_size": size, "waypoints": waypoints.tolist()}))
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    log.info("metrics: %s", json.dumps(metrics))
    return metrics


@hydra.main(config_path="../conf", config_name="execute", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    from hydra.core.hydra_config import HydraConfig

    out_dir = Path(HydraConfig.get().runtime.output_dir)
    record_run(out_dir, OmegaConf.to_container(cfg, resolve=True), seed=0)
    return run(cfg, out_dir)


if __name__ == "__main__":
    main()
