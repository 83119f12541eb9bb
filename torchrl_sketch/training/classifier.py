"""Training and evaluation of the sketch classifier behind ``Theta`` (paper Eq. 4).

The agent is rewarded by ``Theta`` on canvases it is still drawing, so the classifier is trained on
what such canvases look like: every reference is replayed with the environment's own pen moves and
line stamps (:func:`ink_order`), and each training canvas is a random prefix of that replay (the
first strokes, or the first waypoints), shifted by a few pixels. A few empty canvases are trained
towards the uniform distribution, so a blank canvas earns ``Theta ~ 1 / num_categories``.

Outputs of :func:`run_classifier_training` in the run directory: the checkpoint (``classifier.pt``
unless ``classifier.checkpoint`` names another path) with a JSON twin of its config and metrics,
``metrics.json``, ``metrics.csv`` (per-category test figures), ``train_log.csv`` and
``confusion_matrix.png``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from torchrl_sketch.canvas import CANVAS_SIZE, MAX_STEP, PATCH_SIZE, stamp_table, trace_waypoints
from torchrl_sketch.config import to_container
from torchrl_sketch.data import (
    PAPER_CATEGORIES,
    available_categories,
    drawing_to_canvas,
    load_category,
    resolve_root,
    split_drawings,
)
from torchrl_sketch.models.classifier import SketchClassifier, save_classifier
from torchrl_sketch.runs import REPO_ROOT



def repo_path(path: str | Path) -> Path:
    """Relative checkpoint paths are relative to the repository root (as ``stages.classifier``), not the cwd."""
    path = Path(path)
    return path if path.is_absolute() else REPO_ROOT / path


def ink_order(int_strokes: Sequence[np.ndarray], canvas_size: int = CANVAS_SIZE) -> tuple[np.ndarray, ...]:
    """When each pixel of a reference gets inked if the environment's pen retraces it.

    Returns ``pixels`` (int32 flat indices ``y * M + x``), ``steps`` (int32, the number of pen moves
    after which that pixel is first inked, >= 1), ``stroke_ends`` (int32, the move count at the end
    of each stroke) and ``num_moves``. The canvas after ``k`` moves is ``pixels[steps <= k]``: the
    exact canvas the environment shows after ``k`` expert steps, since both stamp OpenCV's pixels
    for every move (:func:`torchrl_sketch.canvas.stamp_table`).
    """
    waypoints = trace_waypoints(int_strokes)
    offsets, valid = (t.numpy() for t in stamp_table(PATCH_SIZE))
    moves = np.diff(waypoints[:, :2], axis=0)
    move_index = (moves[:, 1] + MAX_STEP) * PATCH_SIZE + (moves[:, 0] + MAX_STEP)
    drawn = valid[move_index] & (waypoints[1:, 2:3] == 1)
    points = waypoints[:-1, None, :2] + offsets[move_index]
    step_of_point = np.broadcast_to(np.arange(1, len(waypoints))[:, None], drawn.shape)
    points, step_of_point = points[drawn], step_of_point[drawn]
    inside = np.all((points >= 0) & (points < canvas_size), axis=1)
    flat = points[inside, 1] * canvas_size + points[inside, 0]
    pixels, first = np.unique(flat, return_index=True)
    pen = waypoints[:, 2]
    stroke_ends = np.flatnonzero((pen == 1) & (np.append(pen[1:], 0) == 0))
    return (
        pixels.astype(np.int32),
        step_of_point[inside][first].astype(np.int32),
        stroke_ends.astype(np.int32),
        len(waypoints) - 1,
    )


@dataclass
class Augmentation:
    """How training canvases are drawn from the references (see ``conf/classifier/default.yaml``)."""

    truncate_prob: float
    stroke_prefix_prob: float
    max_shift: int
    empty_prob: float


class PrefixCanvases:
    """Canvases of partially or fully redrawn references, built on demand from their ink order.

    Holds only each drawing's inked pixels and their move indices, so even all 345 categories fit
    in memory; a batch of canvases is a few cheap numpy scatters.
    """

    def __init__(self, int_drawings: Sequence[Sequence[np.ndarray]], canvas_size: int = CANVAS_SIZE) -> None:
        self.canvas_size = canvas_size
        self.orders = [ink_order(strokes, canvas_size) for strokes in int_drawings]

    def __len__(self) -> int:
        return len(self.orders)

    def full(self, indices: Sequence[int]) -> np.ndarray:
        """The finished references, uint8 ``[B, M, M]``."""
        return self.prefix(indices, 1.0)

    def prefix(self, indices: Sequence[int], fraction: float) -> np.ndarray:
        """Each reference after the first ``ceil(fraction * moves)`` pen moves, uint8 ``[B, M, M]``."""
        canvases = np.zeros((len(indices), self.canvas_size * self.canvas_size), np.uint8)
        for row, index in enumerate(indices):
            pixels, steps, _, num_moves = self.orders[index]
            canvases[row, pixels[steps <= math.ceil(round(fraction * num_moves, 6))]] = 1
        return canvases.reshape(-1, self.canvas_size, self.canvas_size)

    def sample(
        self, indices: Sequence[int], augmentation: Augmentation, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """Augmented canvases uint8 ``[B, M, M]`` and a bool ``[B]`` mask of the empty ones."""
        size = self.canvas_size
        canvases = np.zeros((len(indices), size, size), np.uint8)
        empty = rng.random(len(indices)) < augmentation.empty_prob
        for row, index in enumerate(indices):
            if empty[row]:
                continue
            pixels, steps, stroke_ends, num_moves = self.orders[index]
            moves = num_moves
            if rng.random() < augmentation.truncate_prob:
                if len(stroke_ends) > 1 and rng.random() < augmentation.stroke_prefix_prob:
                    moves = stroke_ends[rng.integers(len(stroke_ends) - 1)]
                else:
                    moves = rng.integers(1, num_moves + 1)
            kept = pixels[steps <= moves]
            shift_x, shift_y = rng.integers(-augmentation.max_shift, augmentation.max_shift + 1, size=2)
            xs, ys = kept % size + shift_x, kept // size + shift_y
            inside = (xs >= 0) & (xs < size) & (ys >= 0) & (ys < size)
            canvases[row, ys[inside], xs[inside]] = 1
        return canvases, empty


def resolve_categories(spec: str | Sequence[str], root: Path) -> list[str]:
    """``paper`` -> the paper's 13 categories, ``all`` -> every category file under ``root``, else the list."""
    if isinstance(spec, str):
        if spec == "paper":
            return list(PAPER_CATEGORIES)
        if spec == "all":
            names = available_categories(root)
            if len(names) < 2:
                raise FileNotFoundError(f"classifier.categories=all needs at least 2 category files under {root}")
            return names
        raise ValueError(f"classifier.categories must be 'paper', 'all' or a list of names, got {spec!r}")
    names = [str(name) for name in spec]
    if len(set(names)) != len(names) or len(names) < 2:
        raise ValueError(f"classifier.categories must list at least 2 distinct names, got {names}")
    return names


def load_splits(
    root: Path, categories: Sequence[str], test_fraction: float, limit: int | None, canvas_size: int, margin: int
) -> dict[str, tuple[list[list[np.ndarray]], np.ndarray]]:
    """Canvas strokes and category labels of the train and test splits of every category."""
    splits: dict[str, tuple[list, list]] = {"train": ([], []), "test": ([], [])}
    for label, category in enumerate(categories):
        drawings = load_category(root, category, limit=limit)
        for split, (strokes, labels) in splits.items():
            chosen = split_drawings(drawings, split, test_fraction=test_fraction)
            strokes += [drawing_to_canvas(drawing, canvas_size, margin) for drawing in chosen]
            labels += [label] * len(chosen)
    return {split: (strokes, np.asarray(labels, dtype=np.int64)) for split, (strokes, labels) in splits.items()}


def soft_cross_entropy(logits: torch.Tensor, labels: torch.Tensor, empty: torch.Tensor) -> torch.Tensor:
    """Cross-entropy to the label, or to the uniform distribution for empty canvases."""
    log_probabilities = logits.log_softmax(-1)
    target = F.one_hot(labels, logits.shape[-1]).float()
    target[empty] = 1.0 / logits.shape[-1]
    return -(target * log_probabilities).sum(-1).mean()


def to_input(canvases: np.ndarray, device: torch.device) -> torch.Tensor:
    """uint8 ``[B, M, M]`` canvases -> float ``[B, 1, M, M]`` network input."""
    return torch.from_numpy(canvases).to(device).unsqueeze(1).float()


@torch.inference_mode()
def predict(
    model: SketchClassifier, canvases: PrefixCanvases, fraction: float, batch_size: int, device: torch.device
) -> torch.Tensor:
    """Class probabilities ``[N, C]`` of every reference drawn up to ``fraction`` of its moves."""
    model.eval()
    outputs = []
    for start in range(0, len(canvases), batch_size):
        indices = range(start, min(start + batch_size, len(canvases)))
        outputs.append(model(to_input(canvases.prefix(indices, fraction), device)).softmax(-1).cpu())
    return torch.cat(outputs) if outputs else torch.zeros(0, model.num_classes)


def evaluate(
    model: SketchClassifier,
    canvases: PrefixCanvases,
    labels: np.ndarray,
    categories: Sequence[str],
    batch_size: int = 512,
    prefix_fraction: float = 0.5,
    device: torch.device | str = "cpu",
) -> dict[str, Any]:
    """Per-category test figures and the confusion matrix of the finished sketches.

    ``accuracy``: top-1 on the finished sketch; ``mean_theta``: mean probability of the true
    category (the reward the agent gets for a perfect copy); ``prefix_accuracy``: top-1 after
    ``prefix_fraction`` of the pen moves, how well a half-drawn canvas is recognised.
    """
    device = torch.device(device)
    labels_t = torch.as_tensor(labels)
    full = predict(model, canvases, 1.0, batch_size, device)
    partial = predict(model, canvases, prefix_fraction, batch_size, device)
    predicted = full.argmax(-1)
    theta = full.gather(-1, labels_t.unsqueeze(-1)).squeeze(-1)
    correct, partial_correct = predicted == labels_t, partial.argmax(-1) == labels_t
    confusion = torch.zeros(len(categories), len(categories), dtype=torch.int64)
    confusion.index_put_((labels_t, predicted), torch.ones_like(labels_t), accumulate=True)
    per_category = {}
    for label, name in enumerate(categories):
        mask = labels_t == label
        count = int(mask.sum())
        per_category[name] = {
            "test_sketches": count,
            "accuracy": float(correct[mask].float().mean()) if count else float("nan"),
            "prefix_accuracy": float(partial_correct[mask].float().mean()) if count else float("nan"),
            "mean_theta": float(theta[mask].mean()) if count else float("nan"),
        }
    return {
        "test_sketches": len(labels),
        "accuracy": float(correct.float().mean()),
        "prefix_accuracy": float(partial_correct.float().mean()),
        "prefix_fraction": prefix_fraction,
        "mean_theta": float(theta.mean()),
        "chance": 1.0 / len(categories),
        "per_category": per_category,
        "confusion_matrix": confusion.tolist(),
    }


def plot_confusion_matrix(confusion: Sequence[Sequence[int]], categories: Sequence[str], path: Path) -> None:
    """Row-normalised confusion matrix (true category per row) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = np.asarray(confusion, dtype=np.float64)
    rates = counts / np.maximum(counts.sum(1, keepdims=True), 1)
    side = max(4.0, 0.45 * len(categories) + 2.0)
    figure, axes = plt.subplots(figsize=(side, side))
    image = axes.imshow(rates, cmap="Blues", vmin=0.0, vmax=1.0)
    if len(categories) <= 40:
        axes.set_xticks(range(len(categories)), categories, rotation=90)
        axes.set_yticks(range(len(categories)), categories)
        for (row, column), count in np.ndenumerate(counts):
            if count:
                colour = "white" if rates[row, column] > 0.5 else "black"
                axes.text(column, row, int(count), ha="center", va="center", fontsize=7, color=colour)
    axes.set_xlabel("predicted category")
    axes.set_ylabel("true category")
    axes.set_title("Sketch classifier, finished test sketches")
    figure.colorbar(image, ax=axes, fraction=0.046, pad=0.04)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write_metrics(metrics: dict[str, Any], run_dir: Path) -> None:
    """``metrics.json`` (everything) and ``metrics.csv`` (one row per category)."""
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    with open(run_dir / "metrics.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["category", "test_sketches", "accuracy", "prefix_accuracy", "mean_theta"])
        for name, figures in metrics["test"]["per_category"].items():
            writer.writerow(
                [name, figures["test_sketches"], figures["accuracy"], figures["prefix_accuracy"], figures["mean_theta"]]
            )


def run_classifier_training(cfg: DictConfig, run_dir: str | Path) -> Path:
    """Train the classifier of ``cfg.classifier`` on the train split, test it, save it; returns the checkpoint.

    Reads ``cfg.data`` (root, test_fraction, canvas_size, margin), ``cfg.classifier``, ``cfg.seed``,
    ``cfg.threads`` and ``cfg.device``.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    settings = cfg.classifier
    torch.set_num_threads(int(cfg.get("threads", 2)))
    torch.manual_seed(int(cfg.seed))
    rng = np.random.default_rng(int(cfg.seed))
    device = torch.device(cfg.get("device", "cpu"))

    root = resolve_root(cfg.data.root)
    spec = settings.categories
    categories = resolve_categories(spec if isinstance(spec, str) else list(spec), root)
    canvas_size = int(cfg.data.canvas_size)
    test_fraction = float(settings.test_fraction)
    if test_fraction < float(cfg.data.test_fraction):
        raise ValueError(
            f"classifier.test_fraction={test_fraction} must be >= data.test_fraction={cfg.data.test_fraction}: "
            "the classifier's train split must exclude every sketch the agent is tested on"
        )
    splits = load_splits(root, categories, test_fraction, settings.max_per_category, canvas_size, int(cfg.data.margin))
    (train_strokes, train_labels), (test_strokes, test_labels) = splits["train"], splits["test"]
    for split, labels in (("train", train_labels), ("test", test_labels)):
        missing = [name for label, name in enumerate(categories) if not (labels == label).any()]
        if missing:
            raise ValueError(
                f"no {split}-split sketches for {missing} under {root} "
                f"(classifier.max_per_category={settings.max_per_category}, classifier.test_fraction={test_fraction})"
            )
    train_canvases = PrefixCanvases(train_strokes, canvas_size)
    test_canvases = PrefixCanvases(test_strokes, canvas_size)

    model = SketchClassifier(len(categories), settings.model.channels, settings.model.dropout, canvas_size)
    model = model.to(device)
    steps, batch_size = int(settings.train.steps), int(settings.train.batch_size)
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=float(settings.train.lr), weight_decay=float(settings.train.weight_decay)
    )
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=float(settings.train.lr), total_steps=steps)
    augmentation = Augmentation(**OmegaConf.to_container(settings.augment, resolve=True))
    labels_t = torch.as_tensor(train_labels)

    log_rows, order, cursor = [], rng.permutation(len(train_canvases)), 0
    started = time.perf_counter()
    model.train()
    progress = tqdm(range(1, steps + 1), desc="classifier", unit="step", mininterval=2.0)
    for step in progress:
        if cursor + batch_size > len(order):
            order, cursor = rng.permutation(len(train_canvases)), 0
        indices = order[cursor : cursor + batch_size]
        cursor += batch_size
        canvases, empty = train_canvases.sample(indices, augmentation, rng)
        logits = model(to_input(canvases, device))
        empty_t = torch.from_numpy(empty).to(device)
        loss = soft_cross_entropy(logits, labels_t[indices].to(device), empty_t)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        schedule.step()
        if step % int(settings.train.log_interval) == 0 or step == steps:
            accuracy = float((logits.argmax(-1) == labels_t[indices].to(device))[~empty_t].float().mean())
            log_rows.append({"step": step, "loss": loss.item(), "accuracy": accuracy, "lr": schedule.get_last_lr()[0]})
            progress.set_postfix(loss=f"{loss.item():.3f}", acc=f"{accuracy:.3f}")
    train_seconds = time.perf_counter() - started

    test = evaluate(
        model,
        test_canvases,
        test_labels,
        categories,
        batch_size=int(settings.eval.batch_size),
        prefix_fraction=float(settings.eval.prefix_fraction),
        device=device,
    )
    metrics = {
        "categories": categories,
        "train_sketches": len(train_canvases),
        "steps": steps,
        "train_seconds": round(train_seconds, 1),
        "threads": torch.get_num_threads(),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores, torch {torch.__version__}",
        "parameters": sum(p.numel() for p in model.parameters()),
        "final_train_loss": log_rows[-1]["loss"],
        "test": test,
    }
    with open(run_dir / "train_log.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=["step", "loss", "accuracy", "lr"])
        writer.writeheader()
        writer.writerows(log_rows)
    write_metrics(metrics, run_dir)
    plot_confusion_matrix(test["confusion_matrix"], categories, run_dir / "confusion_matrix.png")

    config = to_container(cfg)
    checkpoint = repo_path(settings.checkpoint) if settings.checkpoint else run_dir / "classifier.pt"
    save_classifier(checkpoint, model.cpu(), categories, config=config, metrics=metrics)
    checkpoint.with_suffix(".json").write_text(json.dumps({"config": config, "metrics": metrics}, indent=2))
    print(
        f"classifier: {len(categories)} categories, test top-1 {test['accuracy']:.3f} "
        f"(chance {test['chance']:.3f}), prefix top-1 {test['prefix_accuracy']:.3f}, "
        f"mean Theta {test['mean_theta']:.3f}, {train_seconds:.0f} s training -> {checkpoint}"
    )
    return checkpoint
