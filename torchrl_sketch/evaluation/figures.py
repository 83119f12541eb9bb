"""Fig. 5 of the paper as PNGs: reference, the agent's canvas and its waypoint trajectory.

The trajectory panel draws every move of the agent from its start (purple) to its end (red), as in
the paper's figure: pen-down moves as solid lines, pen-up moves as faint dashed lines. Figures are
drawn with matplotlib's object API (no pyplot state), so they render headless and in parallel runs.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

TRAJECTORY_COLORMAP = "rainbow"
"""Purple at 0 (the first move), red at 1 (the last), the paper's colour code."""


def draw_canvas(axes: Axes, image: np.ndarray, title: str) -> None:
    """A binary canvas, ink black on white, pixel ``(x, y)`` at column ``x`` and row ``y``."""
    axes.imshow(1 - np.asarray(image, dtype=np.float32), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    _frame(axes, image.shape[-1], title)


def draw_trajectory(axes: Axes, waypoints: np.ndarray, canvas_size: int, title: str) -> None:
    """Moves between consecutive waypoints ``(x, y, pen_down)`` coloured by their order."""
    waypoints = np.asarray(waypoints)
    segments = np.stack([waypoints[:-1, :2], waypoints[1:, :2]], axis=1).astype(np.float64)
    colors = colormaps[TRAJECTORY_COLORMAP](np.linspace(0.0, 1.0, max(len(segments), 1)))[: len(segments)]
    down = waypoints[1:, 2].astype(bool)
    axes.add_collection(LineCollection(segments[down], colors=colors[down], linewidths=1.6))
    axes.add_collection(LineCollection(segments[~down], colors=colors[~down], linewidths=0.8,
                                       linestyles="dashed", alpha=0.35))
    axes.scatter(waypoints[:1, 0], waypoints[:1, 1], s=14, color=colormaps[TRAJECTORY_COLORMAP](0.0), zorder=3)
    axes.set_facecolor("white")
    _frame(axes, canvas_size, title)


def sketch_figure(
    path: Path, reference: np.ndarray, canvas: np.ndarray, waypoints: np.ndarray, title: str
) -> Path:
    """One sketch: reference | agent canvas | waypoint trajectory, written as a PNG."""
    figure = Figure(figsize=(7.5, 2.8), dpi=100)
    margins = {"left": 0.02, "right": 0.98, "bottom": 0.03, "top": 0.8, "wspace": 0.08}
    panels = figure.subplots(1, 3, gridspec_kw=margins)
    draw_canvas(panels[0], reference, "reference")
    draw_canvas(panels[1], canvas, "agent")
    draw_trajectory(panels[2], waypoints, reference.shape[-1], "waypoints")
    figure.suptitle(title, fontsize=10)
    figure.savefig(path)
    return Path(path)


def overview_figure(path: Path, rows: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]]) -> Path:
    """A grid with one row per ``(label, reference, canvas, waypoints)``: the paper's Fig. 5 layout."""
    figure = Figure(figsize=(6.6, 2.2 * len(rows)), dpi=90)
    grid = figure.subplots(len(rows), 3, squeeze=False)
    for axes, (label, reference, canvas, waypoints) in zip(grid, rows):
        draw_canvas(axes[0], reference, "reference")
        draw_canvas(axes[1], canvas, "agent")
        draw_trajectory(axes[2], waypoints, reference.shape[-1], "waypoints")
        axes[0].set_ylabel(label, fontsize=9)
    figure.tight_layout()
    figure.savefig(path)
    return Path(path)


def _frame(axes: Axes, canvas_size: int, title: str) -> None:
    axes.set_xlim(-0.5, canvas_size - 0.5)
    axes.set_ylim(canvas_size - 0.5, -0.5)
    axes.set_aspect("equal")
    axes.set_xticks([])
    axes.set_yticks([])
    axes.set_title(title, fontsize=9)


def learning_curve_figure(path: Path, pretraining: Sequence[dict], double_dqn: Sequence[dict]) -> Path:
    """Greedy evaluation similarity during pre-training (against epochs) and Double-DQN (against strokes).

    Each history is a list of evaluation rows as the training stages keep them in their checkpoints
    (``{"epoch" | "strokes": ..., "eval/similarity": ...}``); an empty one leaves its panel empty.
    Pre-training rows with a ``"run"`` (a chain of fine-tuning runs) get a dotted line where each
    later run starts.
    """
    figure = Figure(figsize=(10, 3.6), layout="constrained")
    for axes, history, x_key, title in zip(
        figure.subplots(1, 2, sharey=True), (pretraining, double_dqn), ("epoch", "strokes"),
        ("pre-training", "Double-DQN"),
    ):
        if history:
            x = [row[x_key] for row in history]
            axes.plot(x, [100 * row["eval/similarity"] for row in history], marker="o", label="similarity")
            axes.plot(x, [100 * row["eval/mse_similarity"] for row in history], marker=".", alpha=0.6, label="1 - MSE")
            for before, row in itertools.pairwise(history):
                if row.get("run", 0) != before.get("run", 0):
                    axes.axvline(before[x_key], color="gray", linestyle=":", linewidth=1)
                    axes.annotate(f"run {row['run'] + 1}", (before[x_key], 1), xycoords=("data", "axes fraction"),
                                  xytext=(3, -10), textcoords="offset points", fontsize=8, color="gray")
            axes.legend(loc="lower right")
        axes.set_title(title)
        axes.set_xlabel("epochs (Adam steps)" if x_key == "epoch" else "strokes (environment steps)")
        axes.grid(alpha=0.3)
    figure.axes[0].set_ylabel("greedy evaluation, % (validation sketches)")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    return path
