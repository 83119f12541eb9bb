"""An arm draws a sketch: ``python -m torchrl_sketch.execute [robot=sapien|kinematic|plotter] [arm=teo|panda|xarm_lite6]
[board=arm|auto] [sketch.category=...] [sketch.file=PATH]``.

Reference (a Quick, Draw! drawing, or the user's own ndjson / SVG / PNG / JPEG file) -> waypoints
(the agent redrawing it, the expert's plan, or a ``waypoints.json``) -> the robot side built once
from the config (:func:`torchrl_sketch.robot.setup.build`: arm, board, gridmap, IK, timing) ->
its backend (:mod:`torchrl_sketch.robot.backends`: SAPIEN execution with ``robot=sapien``, forward
kinematics only with ``robot=kinematic``). Everything lands in the Hydra run directory: the waypoint
plot, the executed sketch (84 px and high resolution), the camera video (MP4 and GIF) with a
contact sheet of key frames, the timed joint trajectory (``trajectory.json``, ROS 2
JointTrajectory layout), the strokes as SVG, the end-effector path as CSV, the board pose
(``board.json``) and ``metrics.json`` (similarities, tracking error in mm, pen contact,
penetration, joint speeds, collisions, timings). ``robot=plotter`` hands the waypoints to a pen plotter
instead (:data:`PEN_BACKENDS`: ``plot.svg``, ``plot.hpgl``, ``plot.gcode``; docs/plotter.md).

As a function (for a web service or a notebook): ``run(compose_config("execute", overrides), out_dir)``
returns the metrics dict and writes the same files into ``out_dir``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig

from torchrl_sketch import canvas as cv
from torchrl_sketch.config import to_container  # noqa: F401 - importing it registers the config schemas
from torchrl_sketch.data import Drawing, build_references, drawing_to_canvas, load_category, rasterize
from torchrl_sketch.data.images import read_sketch_file
from torchrl_sketch.evaluation.figures import sketch_figure
from torchrl_sketch.robot.outputs import pen_down_strokes
from torchrl_sketch.runs import repo_path, start_run

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------ waypoint sources
def agent_waypoints(drawing: Drawing, cfg: DictConfig) -> np.ndarray:
    """The agent's pen positions while it redraws ``drawing`` for ``max_moves`` steps: greedy, or with
    ``lookahead_candidates`` K > 1 each move (or each of the first ``lookahead_moves``) the best of its
    top K by rollouts to the episode's end."""
    from torchrl_sketch.models import load_agent
    from torchrl_sketch.training.lookahead import lookahead_policy

    def agent(env):
        return lookahead_policy(load_agent(repo_path(cfg.checkpoint), cfg.device), env, int(cfg.lookahead_candidates),
                                cfg.lookahead_moves)

    return _episode_waypoints(drawing, cfg, agent)


def expert_waypoints(drawing: Drawing, cfg: DictConfig) -> np.ndarray:
    """The closed-loop expert's pen positions while it redraws ``drawing``, up to its last pen-down move."""
    from torchrl_sketch.training.expert import build_expert, expert_policy

    def expert(env):
        strokes = [drawing_to_canvas(drawing, cv.CANVAS_SIZE)]
        return expert_policy(build_expert(env.references, strokes, cfg.max_moves, int(cfg.expert.min_gain)))

    waypoints = _episode_waypoints(drawing, cfg, expert)
    drawn = np.nonzero(waypoints[:, 2])[0]
    return waypoints[: int(drawn[-1]) + 1] if len(drawn) else waypoints[:1]


def _episode_waypoints(drawing: Drawing, cfg: DictConfig, make_policy) -> np.ndarray:
    """One ``max_moves``-step episode of the policy ``make_policy(env)`` on ``drawing``, as waypoints."""
    from torchrl_sketch.envs import SketchEnv, run_episodes

    references = build_references([drawing], [drawing.category], cv.CANVAS_SIZE).to(cfg.device)
    env = SketchEnv(references, batch_size=1, pixel_strokes=cfg.max_moves, total_strokes=cfg.max_moves, seed=cfg.seed,
                    device=cfg.device)
    return run_episodes(env, make_policy(env)).waypoints[0].numpy()


# A policy maps the reference drawing and the run's config to waypoints (x, y, pen_down).
POLICIES: dict[str, Callable[[Drawing, DictConfig], np.ndarray]] = {"agent": agent_waypoints, "expert": expert_waypoints}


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
    """Check the config, build the robot side, make the waypoints, execute them and write every output.

    The function entry of ``python -m torchrl_sketch.execute``: ``cfg`` is a composed ``execute``
    config (``torchrl_sketch.config.compose_config("execute", overrides)``); returns the metrics that
    ``out_dir/metrics.json`` holds. ``progress`` is told each stage as it begins: ``"planning"``,
    ``"simulating"`` or ``"kinematics"``, ``"writing outputs"`` (the browser app's robot jobs show it).
    """
    import imageio.v2 as imageio

    from torchrl_sketch.robot import outputs
    from torchrl_sketch.robot.backends import BACKENDS
    from torchrl_sketch.robot.setup import build

    out_dir = start_run(cfg, Path(out_dir))
    if cfg.robot.name in PEN_BACKENDS:
        return run_pen_backend(cfg, out_dir, progress)
    size = load_waypoints_json(cfg.waypoints)[0] if cfg.waypoints else cv.CANVAS_SIZE
    setup = build(cfg, size)  # fails on a bad arm, board or render request before the waypoints are made
    size, waypoints, reference, label, source = sketch_waypoints(cfg)
    log.info("arm %s, %s backend", setup.spec.name, setup.backend)
    progress("planning")
    result = BACKENDS[setup.backend](setup, waypoints, out_dir, progress)

    commanded = commanded_canvas(waypoints, size)
    executed, image = result.canvas, result.image
    executed_t, reference_t, commanded_t = (torch.from_numpy(a) for a in (executed, reference, commanded))
    metrics: dict = {"sketch": label, "source": source, "robot": setup.backend, "arm": setup.spec.name,
                     "board": setup.board, "moves": int(len(waypoints) - 1), **result.metrics}
    metrics.update(
        similarity_to_reference=float(cv.similarity(executed_t, reference_t)),
        mse_similarity_to_reference=float(cv.mse_similarity(executed_t, reference_t)),
        similarity_to_commanded=float(cv.similarity(executed_t, commanded_t)),
        mse_similarity_to_commanded=float(cv.mse_similarity(executed_t, commanded_t)),
        commanded_similarity_to_reference=float(cv.similarity(commanded_t, reference_t)),
    )
    progress("writing outputs")
    imageio.imwrite(out_dir / "executed_84.png", (255 * (1 - executed)).astype(np.uint8))
    imageio.imwrite(out_dir / f"executed_{image.shape[0]}.png", 255 - image)
    sketch_figure(out_dir / "waypoints.png", reference, commanded, waypoints, f"{label}: {source}")
    outputs.write_svg(waypoints, out_dir / "strokes.svg", size, setup.gridmap.cell_size)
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
