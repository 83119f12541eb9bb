"""Cost of the classifier behind Theta and the page's guesses: ``python -m torchrl_sketch.bench classifier``.

For each ``--checkpoints`` entry: its parameters and file size, and the time of one Theta call
(:class:`~torchrl_sketch.models.classifier.ClassifierReward`: unpack the canvases, forward pass,
softmax, the true category's probability) on real test sketches at batch 1 and at batch 64, with
torch at ``--threads`` threads (1: what one environment worker or the server gets). The median of
``--repeats`` calls, after a few warm-up calls.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from torchrl_sketch.data import build_references, first_test_drawings
from torchrl_sketch.models.classifier import load_classifier_reward
from torchrl_sketch.runs import REPO_ROOT

BATCHES = (1, 64)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m torchrl_sketch.bench classifier", description=__doc__)
    p.add_argument("--checkpoints", nargs="+", default=["checkpoints/classifier_paper13.pt", "checkpoints/classifier_all.pt"],
                   help="classifier checkpoints, relative to the repository root")
    p.add_argument("--threads", type=int, default=1, help="torch.set_num_threads")
    p.add_argument("--repeats", type=int, default=50, help="timed calls per batch size")
    return p


def time_theta(path: Path, repeats: int) -> dict:
    theta = load_classifier_reward(path)
    categories = theta.categories[: max(BATCHES)]
    drawings = first_test_drawings(None, categories, per_category=-(-max(BATCHES) // len(categories)))[: max(BATCHES)]
    references = build_references(drawings, categories)
    figures = {
        "categories": len(theta.categories),
        "parameters": sum(p.numel() for p in theta.model.parameters()),
        "file_mb": path.stat().st_size / 2**20,
    }
    for batch in BATCHES:
        packed, labels = references["reference"][:batch], references["category"][:batch]
        for _ in range(5):
            theta(packed, labels)
        seconds = []
        for _ in range(repeats):
            start = time.perf_counter()
            theta(packed, labels)
            seconds.append(time.perf_counter() - start)
        median = float(np.median(seconds))
        figures[f"batch_{batch}"] = {"ms_per_call": 1e3 * median, "ms_per_image": 1e3 * median / batch}
    return figures


def run(args) -> dict:
    torch.set_num_threads(args.threads)
    figures = {"threads": args.threads, "checkpoints": {}}
    for name in args.checkpoints:
        figures["checkpoints"][name] = time_theta(REPO_ROOT / name, args.repeats)
    print(f"Theta (unpack + forward + softmax), torch threads={args.threads}, median of {args.repeats} calls")
    print(f"{'checkpoint':<38} {'categories':>10} {'parameters':>10} {'MB':>5} {'batch 1':>9} {'batch 64':>9} {'per image':>9}")
    for name, f in figures["checkpoints"].items():
        print(f"{name:<38} {f['categories']:>10} {f['parameters']:>10} {f['file_mb']:>5.2f} "
              f"{f['batch_1']['ms_per_call']:>7.2f}ms {f['batch_64']['ms_per_call']:>7.2f}ms {f['batch_64']['ms_per_image']:>7.3f}ms")
    return figures
