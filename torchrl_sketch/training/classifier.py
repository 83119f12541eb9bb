"""Training and evaluation of the sketch classifier behind ``Theta`` (paper Eq. 4).

The agent is rewarded by ``Theta`` on canvases it is still drawing, so the classifier is trained on
what such canvases look like: every reference is replayed with the environment's own pen moves and
line stamps (:func:`ink_order`), and each training canvas is a random prefix of that replay (the
first strokes, or the first waypoints), shifted by a few pixels. A few empty canvases are trained
towards the uniform distribution, so a blank canvas earns ``Theta ~ 1 / num_categories``.

Outputs of :func:`run_classifier_training` in the run directory: the checkpoint (``classifier.pt``
unless ``classifier.checkpoint`` names another path) with a JSON twin of its command, commit, config
and metrics,
``metrics.json``, ``metrics.csv`` (per-category test figures), ``train_log.csv`` and
``confusion_matrix.png``.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import sys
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
from torchrl_sketch.models.classifier import SketchClassifier, load_classifier, save_classifier
from torchrl_sketch.runs import git_commit, repo_path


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
    """How training canvases are drawn from the references (see ``conf/classifier/*.yaml``).

    A zero turns an augmentation off and then draws no random numbers for it, so a config without
    it trains exactly as before it existed.
    """

    truncate_prob: float
    stroke_prefix_prob: float
    max_shift: int
    empty_prob: float
    stroke_dropout: float
    stroke_jitter: int
    max_scale: float
    max_rotation_deg: float


class PrefixCanvases:
    """Canvases of partially or fully redrawn references, built on demand from their ink order.

    Holds only each drawing's inked pixels, their move indices and stroke numbers, so even all 345
    categories fit in memory (about 200 MB); a batch of canvases is a few cheap numpy scatters, and
    every augmentation works on those pixels, so no drawing is rasterised twice.
    """

    def __init__(self, int_drawings: Sequence[Sequence[np.ndarray]], canvas_size: int = CANVAS_SIZE) -> None:
        self.canvas_size = canvas_size
        self.orders = [ink_order(strokes, canvas_size) for strokes in int_drawings]
        self.stroke_of_pixel = [
            np.searchsorted(stroke_ends, steps, side="left").astype(np.int32)
            for _, steps, stroke_ends, _ in self.orders
        ]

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
        """Augmented canvases uint8 ``[B, M, M]`` and a bool ``[B]`` mask of the empty ones.

        Per canvas, in this order: a prefix of the replay (``truncate_prob``: the first strokes or
        the first pen moves), strokes left out (``stroke_dropout``, never all), each stroke moved
        by a few pixels (``stroke_jitter``), a random scale per axis and rotation about the canvas
        centre (``max_scale``, ``max_rotation_deg``), and a shift of the whole canvas (``max_shift``).
        A pixel belongs to the stroke that inks it first, so a kept stroke loses the few pixels
        where it crosses a left-out earlier one.
        """
        size = self.canvas_size
        canvases = np.zeros((len(indices), size, size), np.uint8)
        empty = rng.random(len(indices)) < augmentation.empty_prob
        centre = (size - 1) / 2.0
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
            kept = steps <= moves
            strokes = self.stroke_of_pixel[index]
            if augmentation.stroke_dropout > 0 and len(stroke_ends) > 1:
                dropped = rng.random(len(stroke_ends)) < augmentation.stroke_dropout
                if not dropped.all():
                    kept &= ~dropped[strokes]
            xs, ys = pixels[kept] % size, pixels[kept] // size
            if augmentation.stroke_jitter > 0:
                jitter = rng.integers(-augmentation.stroke_jitter, augmentation.stroke_jitter + 1, size=(len(stroke_ends), 2))
                xs, ys = xs + jitter[strokes[kept], 0], ys + jitter[strokes[kept], 1]
            if augmentation.max_scale > 0 or augmentation.max_rotation_deg > 0:
                scale_x, scale_y = 1.0 + augmentation.max_scale * rng.uniform(-1.0, 1.0, size=2)
                angle = math.radians(augmentation.max_rotation_deg * rng.uniform(-1.0, 1.0))
                cos, sin = math.cos(angle), math.sin(angle)
                dx, dy = (xs - centre) * scale_x, (ys - centre) * scale_y
                xs = np.rint(centre + cos * dx - sin * dy).astype(np.int64)
                ys = np.rint(centre + sin * dx + cos * dy).astype(np.int64)
            shift_x, shift_y = rng.integers(-augmentation.max_shift, augmentation.max_shift + 1, size=2)
            xs, ys = xs + shift_x, ys + shift_y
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
    root: Path, categories: Sequence[str], test_fraction: float, val_fraction: float, limit: int | None,
    canvas_size: int, margin: int,
) -> dict[str, tuple[list[list[np.ndarray]], np.ndarray]]:
    """Canvas strokes and category labels of the train, validation and test splits of every category.

    The key_id hash of :func:`torchrl_sketch.data.split_of`: the validation split is the agent's
    (``data.val_fraction``), so choosing the classifier's settings reads the same sketches as choosing
    the agent's; the test split is the held-out set every reported figure comes from.
    """
    splits: dict[str, tuple[list, list]] = {"train": ([], []), "validation": ([], []), "test": ([], [])}
    for label, category in enumerate(categories):
        drawings = load_category(root, category, limit=limit)
        for split, (strokes, labels) in splits.items():
            chosen = split_drawings(drawings, split, test_fraction=test_fraction, val_fraction=val_fraction)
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
    top3_correct = (full.topk(min(3, len(categories)), dim=-1).indices == labels_t.unsqueeze(-1)).any(-1)
    confusion = torch.zeros(len(categories), len(categories), dtype=torch.int64)
    confusion.index_put_((labels_t, predicted), torch.ones_like(labels_t), accumulate=True)
    per_category = {}
    for label, name in enumerate(categories):
        mask = labels_t == label
        count = int(mask.sum())
        if not count:  # a slice of the categories (evaluate_checkpoint) tests only some
            continue
        per_category[name] = {
            "test_sketches": count,
            "accuracy": float(correct[mask].float().mean()),
            "top3_accuracy": float(top3_correct[mask].float().mean()),
            "prefix_accuracy": float(partial_correct[mask].float().mean()),
            "mean_theta": float(theta[mask].mean()),
        }
    return {
        "test_sketches": len(labels),
        "accuracy": float(correct.float().mean()),
        "top3_accuracy": float(top3_correct.float().mean()),
        "prefix_accuracy": float(partial_correct.float().mean()),
        "prefix_fraction": prefix_fraction,
        "mean_theta": float(theta.mean()),
        "chance": 1.0 / len(categories),
        "majority_baseline": float(np.bincount(labels, minlength=len(categories)).max() / max(len(labels), 1)),
        "most_confused": most_confused(confusion.tolist(), categories),
        "per_category": per_category,
        "confusion_matrix": confusion.tolist(),
    }


def most_confused(
    confusion: Sequence[Sequence[int]], categories: Sequence[str], count: int = 20
) -> list[dict[str, Any]]:
    """The ``count`` largest off-diagonal cells: which true category is most often called which.

    ``rate`` is the share of the true category's test sketches given that wrong name.
    """
    counts = np.asarray(confusion, dtype=np.int64)
    totals = counts.sum(1)
    off_diagonal = counts.copy()
    np.fill_diagonal(off_diagonal, 0)
    flat = np.argsort(-off_diagonal, axis=None, kind="stable")[:count]
    pairs = []
    for true, predicted in zip(*np.unravel_index(flat, counts.shape)):
        if off_diagonal[true, predicted] == 0:
            break
        pairs.append({
            "true": categories[true],
            "predicted": categories[predicted],
            "count": int(counts[true, predicted]),
            "rate": float(counts[true, predicted] / totals[true]),
        })
    return pairs


def evaluate_checkpoint(
    path: str | Path,
    root: str | Path | None = None,
    categories: Sequence[str] | None = None,
    limit_per_category: int | None = None,
    batch_size: int = 512,
    device: torch.device | str = "cpu",
) -> dict[str, Any]:
    """:func:`evaluate` of a saved classifier on its own held-out split, over all its outputs.

    The test split is the one it was trained without (``classifier.test_fraction`` and the canvas
    fitting of its stored config). ``categories`` (default: all it knows) and ``limit_per_category``
    (drawings read per file before the split) pick a slice of the test sketches; each is still
    scored against every category the classifier knows.
    """
    model, checkpoint = load_classifier(repo_path(path), map_location=device)
    known, config = list(checkpoint["categories"]), checkpoint["config"]
    chosen = known if categories is None else list(categories)
    unknown = [name for name in chosen if name not in known]
    if unknown:
        raise ValueError(f"the classifier {path} does not know {unknown}; it knows {len(known)}: {', '.join(known)}")
    test_fraction, margin = float(config["classifier"]["test_fraction"]), int(config["data"]["margin"])
    strokes, labels = [], []
    for category in chosen:
        drawings = split_drawings(load_category(root, category, limit=limit_per_category), "test", test_fraction)
        strokes += [drawing_to_canvas(drawing, model.canvas_size, margin) for drawing in drawings]
        labels += [known.index(category)] * len(drawings)
    if not strokes:
        raise ValueError(f"no test-split drawings of {chosen} (limit_per_category={limit_per_category})")
    return evaluate(
        model, PrefixCanvases(strokes, model.canvas_size), np.asarray(labels, np.int64), known, batch_size,
        float(config["classifier"]["eval"]["prefix_fraction"]), device,
    )


def plot_confusion_matrix(confusion: Sequence[Sequence[int]], categories: Sequence[str], path: Path) -> None:
    """Row-normalised confusion matrix (true category per row) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    counts = np.asarray(confusion, dtype=np.float64)
    rates = counts / np.maximum(counts.sum(1, keepdims=True), 1)
    side = max(4.0, 0.45 * len(categories) + 2.0) if len(categories) <= 40 else 10.0  # beyond 40: no labels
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


def record_metrics(metrics: dict[str, Any]) -> dict[str, Any]:
    """The metrics a checkpoint and its JSON twin keep: all but the full confusion matrix.

    The matrix (``C x C`` counts, 119K numbers for 345 categories) stays in the run directory's
    ``metrics.json`` and ``confusion_matrix.png``; ``most_confused`` summarises it here.
    """
    return {**metrics, **{split: {key: value for key, value in metrics[split].items() if key != "confusion_matrix"}
                          for split in ("validation", "test") if split in metrics}}


def run_classifier_training(cfg: DictConfig, run_dir: str | Path) -> Path:
    """Train the classifier of ``cfg.classifier`` on the train split, test it, save it; returns the checkpoint.

    Reads ``cfg.data`` (root, test_fraction, canvas_size, margin), ``cfg.classifier``, ``cfg.seed``,
    ``cfg.threads`` and ``cfg.device``.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    provenance = {"command": sys.argv, "git": git_commit()}  # the code as it was when training started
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
    preparing = time.perf_counter()
    val_fraction = float(cfg.data.val_fraction)
    splits = load_splits(root, categories, test_fraction, val_fraction, settings.max_per_category, canvas_size,
                         int(cfg.data.margin))
    (train_strokes, train_labels), (test_strokes, test_labels) = splits["train"], splits["test"]
    val_strokes, val_labels = splits["validation"]
    for split, labels in (("train", train_labels), ("test", test_labels)):
        missing = [name for label, name in enumerate(categories) if not (labels == label).any()]
        if missing:
            raise ValueError(
                f"no {split}-split sketches for {missing} under {root} "
                f"(classifier.max_per_category={settings.max_per_category}, classifier.test_fraction={test_fraction})"
            )
    train_canvases = PrefixCanvases(train_strokes, canvas_size)
    test_canvases = PrefixCanvases(test_strokes, canvas_size)
    val_canvases = PrefixCanvases(val_strokes, canvas_size)
    prepare_seconds = time.perf_counter() - preparing

    model = SketchClassifier(len(categories), canvas_size=canvas_size, **OmegaConf.to_container(settings.model, resolve=True))
    model = model.to(device)
    steps, batch_size = int(settings.train.steps), int(settings.train.batch_size)
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=float(settings.train.lr), weight_decay=float(settings.train.weight_decay)
    )
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=float(settings.train.lr), total_steps=steps)
    augmentation = Augmentation(**OmegaConf.to_container(settings.augment, resolve=True))
    labels_t = torch.as_tensor(train_labels)

    log_rows, order, cursor = [], rng.permutation(len(train_canvases)), 0
    started, started_cpu = time.perf_counter(), time.process_time()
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
    train_seconds, train_cpu_seconds = time.perf_counter() - started, time.process_time() - started_cpu

    def held_out(canvases: PrefixCanvases, labels: np.ndarray) -> dict[str, Any]:
        return evaluate(model, canvases, labels, categories, batch_size=int(settings.eval.batch_size),
                        prefix_fraction=float(settings.eval.prefix_fraction), device=device)

    test = held_out(test_canvases, test_labels)
    # A few drawings per category may leave the validation split empty; it is then not reported.
    validation = held_out(val_canvases, val_labels) if len(val_labels) else None
    metrics = {
        "categories": categories,
        "train_sketches": len(train_canvases),
        "steps": steps,
        "prepare_seconds": round(prepare_seconds, 1),
        "train_seconds": round(train_seconds, 1),
        "train_cpu_seconds": round(train_cpu_seconds, 1),  # CPU time of all threads: one core's time at threads=1
        "threads": torch.get_num_threads(),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores, torch {torch.__version__}",
        "parameters": sum(p.numel() for p in model.parameters()),
        "final_train_loss": log_rows[-1]["loss"],
        "test": test,
    }
    if validation is not None:
        metrics["validation"] = validation
    with open(run_dir / "train_log.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=["step", "loss", "accuracy", "lr"])
        writer.writeheader()
        writer.writerows(log_rows)
    write_metrics(metrics, run_dir)
    plot_confusion_matrix(test["confusion_matrix"], categories, run_dir / "confusion_matrix.png")

    config = to_container(cfg)
    checkpoint = repo_path(settings.checkpoint) if settings.checkpoint else run_dir / "classifier.pt"
    record = record_metrics(metrics)
    save_classifier(checkpoint, model.cpu(), categories, config=config, metrics=record)
    checkpoint.with_suffix(".json").write_text(json.dumps({**provenance, "config": config, "metrics": record}, indent=2))
    validation_figures = (f"; validation top-1 {validation['accuracy']:.3f} top-3 {validation['top3_accuracy']:.3f}"
                          if validation else "")
    print(
        f"classifier: {len(categories)} categories, test top-1 {test['accuracy']:.3f} top-3 {test['top3_accuracy']:.3f} "
        f"(chance {test['chance']:.3f}), prefix top-1 {test['prefix_accuracy']:.3f}, "
        f"mean Theta {test['mean_theta']:.3f}{validation_figures}, {train_seconds:.0f} s training -> {checkpoint}"
    )
    return checkpoint
