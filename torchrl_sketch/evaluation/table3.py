"""Table 3 of the paper, recomputed: one row per category, then the train and test means.

Per sketch the evaluation measures the agent's final canvas against its reference; a category's
row holds the means over its evaluated sketches, beside the paper's published values. The ``split``
column says whether the agent was trained on sketches of that category (``train``: its test split
was held out) or never saw the category (``test``).

Similarities are percentages. ``similarity`` is the blank-normalised metric
(:func:`torchrl_sketch.canvas.similarity`, 0 % for an empty canvas); ``mse_similarity`` is the
paper's ``1 - MSE`` (:func:`torchrl_sketch.canvas.mse_similarity`), which an empty canvas already
scores highly on, so ``blank_mse_similarity`` reports that floor per category. The mean rows average
the category rows (each category counts once, as in the paper's 90 % / 89 %), skipping NaN values.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np


class PaperRow(NamedTuple):
    """One row of the paper's Table 3 (MSE similarity in %, total DQN reward, sketch complexity)."""

    mse_similarity: float
    reward: float
    sketch_strokes: float
    sketch_points: float
    sketch_velocity: float
    category_strokes: float
    category_points: float
    category_velocity: float


PAPER_TABLE3: dict[str, PaperRow] = {
    "wine bottle": PaperRow(92, 22.06, 1, 25, 30.92, 2.48, 25.50, 34.32),
    "book": PaperRow(92, 43.91, 5, 38, 31.08, 7.21, 43.5, 39.6),
    "hammer": PaperRow(93, 37.88, 1, 31, 31.26, 3.33, 34.19, 36.36),
    "dog": PaperRow(88, 38.79, 7, 54, 23.76, 7.18, 61.42, 23.72),
    "triangle": PaperRow(91, 30.62, 1, 14, 61.14, 1.52, 15.8, 65.55),
    "chair": PaperRow(91, 20.98, 2, 8, 59.88, 5.07, 26.05, 40.33),
    "fan": PaperRow(87, 47.57, 10, 70, 24.77, 7.68, 71.08, 28.12),
    "mountain": PaperRow(92, 17.05, 1, 7, 98.14, 2.1, 19.05, 50.49),
    "flower": PaperRow(89, 61.29, 4, 65, 19.6, 4, 61.63, 23.61),
    "bus": PaperRow(88, 31.88, 4, 38, 28.32, 7.36, 60.15, 25.78),
    "sun": PaperRow(89, 35.90, 8, 37, 25.32, 8.1, 42.68, 26.76),
    "whale": PaperRow(89, 26.87, 6, 55, 23.96, 7.36, 60.15, 25.78),
    "The Mona Lisa": PaperRow(84, 68.5, 8, 79, 36.76, 8.79, 64.82, 32.33),
}
"""The paper's Table 3, keyed by Quick, Draw! category name (the paper's "Bottle" is ``wine bottle``).

The paper evaluates one sketch per category, drawn by the robot. Its category figures for ``bus``
and ``whale`` are identical (7.36 / 60.15 / 25.78), most likely a copy error in the paper; they are
kept as published.
"""

PERCENT_COLUMNS = ("similarity", "mse_similarity", "blank_mse_similarity", "expert_similarity",
                   "pretrained_similarity", "pen_up_loop", "unfinished")
"""Per-sketch fractions in [0, 1] reported in % in the table (``pen_up_loop``: the share of episodes
ending in a pen-up loop with ink left; ``unfinished``: ending with ink left, loop or not;
:mod:`torchrl_sketch.envs.episode_metrics`)."""

MEASURED_COLUMNS = (*PERCENT_COLUMNS, "moves_to_completion", "reward", "pixel_reward", "theta_reward", "expert_reward",
                    "pretrained_reward", "strokes", "points", "velocity")
"""Per-sketch measurements averaged into a category row."""

COLUMNS = ("category", "split", "n", *MEASURED_COLUMNS, "category_drawings", "category_strokes",
           "category_points", "category_velocity", "paper_mse_similarity", "paper_reward",
           "paper_category_strokes", "paper_category_points", "paper_category_velocity")

COUNT_COLUMNS = ("n", "category_drawings")

MEAN_ROWS = {"train": "train mean", "test": "test mean"}


def category_rows(
    sketches: Sequence[Mapping[str, object]],
    categories: Sequence[str],
    train_categories: Sequence[str],
    category_figures: Mapping[str, Mapping[str, float]],
) -> list[dict[str, object]]:
    """Table 3 rows: one per category in ``categories`` order, then ``train mean`` and ``test mean``.

    ``sketches`` holds one record per evaluated sketch with ``"category"`` and every name of
    ``MEASURED_COLUMNS`` (similarities as fractions); ``category_figures`` maps a category to
    :func:`torchrl_sketch.data.category_stats` of its whole file.
    """
    rows = []
    for category in categories:
        mine = [sketch for sketch in sketches if sketch["category"] == category]
        if not mine:
            raise ValueError(f"no evaluated sketch of category {category!r}")
        row: dict[str, object] = {
            "category": category,
            "split": "train" if category in train_categories else "test",
            "n": len(mine),
        }
        for column in MEASURED_COLUMNS:
            scale = 100.0 if column in PERCENT_COLUMNS else 1.0
            row[column] = scale * float(np.mean([float(sketch[column]) for sketch in mine]))
        figures = category_figures[category]
        row["category_drawings"] = int(figures["drawings"])
        for name in ("strokes", "points", "velocity"):
            row[f"category_{name}"] = float(figures[name])
        paper = PAPER_TABLE3.get(category)
        row["paper_mse_similarity"] = paper.mse_similarity if paper else math.nan
        row["paper_reward"] = paper.reward if paper else math.nan
        row["paper_category_strokes"] = paper.category_strokes if paper else math.nan
        row["paper_category_points"] = paper.category_points if paper else math.nan
        row["paper_category_velocity"] = paper.category_velocity if paper else math.nan
        rows.append(row)
    for split, label in MEAN_ROWS.items():
        group = [row for row in rows if row["split"] == split]
        if group:
            rows.append(mean_row(group, label, split))
    return rows


def mean_row(rows: Sequence[Mapping[str, object]], label: str, split: str) -> dict[str, object]:
    """The category-weighted mean of ``rows`` (NaN values skipped; NaN if a column has none)."""
    mean: dict[str, object] = {"category": label, "split": split, "n": sum(int(row["n"]) for row in rows)}
    for column in COLUMNS[3:]:
        values = np.array([float(row[column]) for row in rows])
        finite = values[np.isfinite(values)]
        mean[column] = float(finite.mean()) if len(finite) else math.nan
    mean["category_drawings"] = int(sum(int(row["category_drawings"]) for row in rows))
    return mean


def write_csv(path: Path, rows: Sequence[Mapping[str, object]], columns: Sequence[str]) -> Path:
    """Rows as CSV with a header; floats with full precision, NaN as ``nan``."""
    with Path(path).open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return Path(path)


def write_markdown(path: Path, rows: Sequence[Mapping[str, object]], title: str) -> Path:
    """Rows as a GitHub Markdown table: percentages with one decimal, other figures with two."""
    lines = [f"# {title}", "", "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        lines.append("| " + " | ".join(_format(column, row[column]) for column in COLUMNS) + " |")
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def _format(column: str, value: object) -> str:
    if isinstance(value, str) or column in COUNT_COLUMNS:
        return str(value)
    value = float(value)
    if math.isnan(value):
        return "n/a"
    if column in PERCENT_COLUMNS or column == "paper_mse_similarity":
        return f"{value:.1f}%"
    return f"{value:.2f}"
