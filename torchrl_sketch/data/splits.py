"""The paper's categories and deterministic train / validation / test splits (Section 5).

A drawing's split depends only on its ``key_id`` (a SHA-256 hash ``u`` in [0, 1)), never on file
order, Python's salted ``hash`` or a random state: the same drawing is in the same split on every
machine. ``u < test_fraction`` is test, ``u >= 1 - val_fraction`` is validation, the rest is train.
The two held-out splits sit at opposite ends of the hash range, so raising either fraction only
moves drawings out of train, never between validation and test.

Validation is what every choice made while training looks at (periodic evaluations, learning
curves, keeping the best checkpoint, ablations); the test split is reported once, at the end.
"""

from __future__ import annotations

import hashlib
import heapq
from collections.abc import Iterable, Sequence
from pathlib import Path

from torchrl_sketch.data.drawing import Drawing
from torchrl_sketch.data.formats import iter_drawings
from torchrl_sketch.data.root import category_file, load_category

PAPER_TRAIN_CATEGORIES = ("book", "hammer", "chair", "fan", "mountain", "flower", "bus", "whale")
PAPER_TEST_CATEGORIES = ("wine bottle", "dog", "triangle", "sun", "The Mona Lisa")
PAPER_CATEGORIES = PAPER_TRAIN_CATEGORIES + PAPER_TEST_CATEGORIES
PAPER_TRAIN_SIZE = 3000
DEFAULT_TEST_FRACTION = 0.05
DEFAULT_VAL_FRACTION = 0.05
DEFAULT_TRAIN_SIZE = 2800
"""``conf/data/quickdraw.yaml``'s train size: Table 2's 3000 no longer fit the development subset once
validation is held out too (tests/test_gym_env.py checks these constants against the config)."""
SPLITS = ("train", "validation", "test")


def _unit_hash(text: str) -> float:
    """A stable number in [0, 1) from the first 8 bytes of SHA-256."""
    digest = hashlib.sha256(text.encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "big") / 2.0**64


def split_of(key_id: str, test_fraction: float = DEFAULT_TEST_FRACTION, val_fraction: float = 0.0) -> str:
    """``"test"``, ``"validation"`` or ``"train"`` for one drawing (module docstring)."""
    if not 0.0 <= test_fraction <= 1.0:
        raise ValueError(f"test_fraction must be in [0, 1], got {test_fraction}")
    if not 0.0 <= val_fraction <= 1.0 - test_fraction:
        raise ValueError(f"val_fraction must be in [0, 1 - test_fraction={1.0 - test_fraction:g}], got {val_fraction}")
    unit = _unit_hash(key_id)
    if unit < test_fraction:
        return "test"
    return "validation" if unit >= 1.0 - val_fraction else "train"


def split_drawings(
    drawings: Iterable[Drawing], split: str, test_fraction: float = DEFAULT_TEST_FRACTION, val_fraction: float = 0.0
) -> list[Drawing]:
    """The drawings of one split, in their input order."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    return [drawing for drawing in drawings if split_of(drawing.key_id, test_fraction, val_fraction) == split]


def paper_train_drawings(
    root: str | Path | None = None,
    train_size: int = PAPER_TRAIN_SIZE,
    seed: int = 0,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    categories: Sequence[str] = PAPER_TRAIN_CATEGORIES,
    val_fraction: float = 0.0,
) -> list[Drawing]:
    """A training set of ``train_size`` drawings (Table 2: 3000) from the train splits, balanced.

    Categories take turns giving one drawing each (so each gives ``train_size // len(categories)``,
    the first ones one more); a category that runs out of train drawings drops out and the others
    fill its share. Within a category the drawings whose ``(seed, key_id)`` hash is smallest come
    first, so the choice depends on the seed but not on file order; each file is streamed once,
    keeping only the current best candidates. Fewer train drawings than ``train_size`` in all is an
    error rather than a silently smaller set.
    """
    if train_size < len(categories):
        raise ValueError(f"train_size {train_size} is smaller than the {len(categories)} categories")
    ranked: list[list[Drawing]] = []
    for category in categories:
        candidates = (d for d in iter_drawings(category_file(root, category), category=category)
                      if split_of(d.key_id, test_fraction, val_fraction) == "train")
        ranked.append(heapq.nsmallest(train_size, candidates, key=lambda d: _unit_hash(f"{seed}:{d.key_id}")))
    available = sum(len(drawings) for drawings in ranked)
    if available < train_size:
        counts = ", ".join(f"{c}: {len(d)}" for c, d in zip(categories, ranked))
        raise ValueError(
            f"train_size={train_size} needs {train_size} train drawings, but the train splits at "
            f"test_fraction={test_fraction}, val_fraction={val_fraction} hold {available} ({counts}); lower "
            "data.train_size, data.test_fraction or data.val_fraction, or download the full category files"
        )
    per_category = [0] * len(categories)
    while sum(per_category) < train_size:
        for index, drawings in enumerate(ranked):
            if per_category[index] < len(drawings) and sum(per_category) < train_size:
                per_category[index] += 1
    return [d for drawings, n in zip(ranked, per_category) for d in drawings[:n]]


def first_split_drawings(
    root: str | Path | None,
    categories: Sequence[str],
    per_category: int,
    split: str,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    val_fraction: float = 0.0,
    limit_per_category: int | None = None,
) -> list[Drawing]:
    """The first ``per_category`` drawings of each category's ``split``, in file order.

    Table 3 reads the test split this way and every evaluation during training the validation split,
    so a smaller ``per_category`` gives a subset of the same sketches.
    """
    if per_category < 1:
        raise ValueError(f"per_category must be >= 1, got {per_category}")
    chosen = []
    for category in categories:
        read = load_category(root, category, limit=limit_per_category)
        drawings = split_drawings(read, split, test_fraction, val_fraction)[:per_category]
        if not drawings:
            raise ValueError(
                f"category {category!r} has no {split}-split drawing among the {len(read)} read "
                f"(data.limit_per_category={limit_per_category}, data.test_fraction={test_fraction}, "
                f"data.val_fraction={val_fraction})"
            )
        chosen.extend(drawings)
    return chosen


def first_test_drawings(
    root: str | Path | None,
    categories: Sequence[str],
    per_category: int,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    limit_per_category: int | None = None,
) -> list[Drawing]:
    """The evaluation sketches of Table 3: the first ``per_category`` test-split drawings of each category.

    The test split does not depend on ``val_fraction`` (module docstring).
    """
    return first_split_drawings(root, categories, per_category, "test", test_fraction, 0.0, limit_per_category)
