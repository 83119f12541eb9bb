"""Where the Quick, Draw! files are: the data root and the category files inside it.

Two layouts are accepted, so the same code reads this repository's development subset and a
folder filled by ``python -m torchrl_sketch.data.download``:

* ``<root>/simplified/<category>.ndjson`` (and ``<root>/raw/<category>.ndjson``), as in
  ``../shared/data/quickdraw``;
* ``<root>/<category>.ndjson``, the layout of the official download bucket.

Without ``data.root``, ``$QUICKDRAW_ROOT`` or ``../shared/data/quickdraw`` next to the repository,
the small sample shipped inside the package (:data:`SAMPLE_ROOT`: test-split drawings of the
paper's 13 categories) is used, so a bare clone runs its demo. The log says which root was used.

Loading only reads: nothing is ever written into the data root.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from torchrl_sketch.data.drawing import Drawing
from torchrl_sketch.data.formats import IterStats, iter_drawings
from torchrl_sketch.runs import REPO_ROOT

ROOT_ENV_VAR = "QUICKDRAW_ROOT"
SHARED_ROOT = REPO_ROOT.parent / "shared" / "data" / "quickdraw"
SAMPLE_ROOT = Path(__file__).resolve().parent / "sample"
"""The packaged sample (``sample/README.md``: which drawings, licence)."""

log = logging.getLogger(__name__)
_announced: set[Path] = set()


class UnknownCategoryError(LookupError):
    """A category that has no file under the data root."""


def default_data_root() -> Path:
    """``$QUICKDRAW_ROOT`` if set, else ``<repo root>/../shared/data/quickdraw`` if it exists, else the sample.

    Computed from this file's location, not from the working directory, so it holds wherever a
    script (or Hydra) runs.
    """
    return _default_root()[0]


def _default_root() -> tuple[Path, str]:
    from_env = os.environ.get(ROOT_ENV_VAR)
    if from_env:
        return Path(from_env).expanduser().resolve(), f"${ROOT_ENV_VAR}"
    if SHARED_ROOT.is_dir():
        return SHARED_ROOT.resolve(), "../shared/data/quickdraw next to the repository"
    return SAMPLE_ROOT, (f"the sample shipped in the package (no data.root, no ${ROOT_ENV_VAR}, no "
                         f"{SHARED_ROOT}; a few dozen test drawings per paper category)")


def resolve_root(root: str | Path | None) -> Path:
    """The data root to use: ``None`` (the config default) means :func:`default_data_root`.

    Logs the root (and why it was chosen) the first time it is used in a process.
    """
    if root is None:
        path, reason = _default_root()
    else:
        path, reason = Path(root).expanduser().resolve(), "data.root"
    if not path.is_dir():
        raise FileNotFoundError(
            f"Quick, Draw! data root {path} ({reason}) does not exist; set data.root or ${ROOT_ENV_VAR}, or fetch "
            "categories with `python -m torchrl_sketch.data.download --categories ... --root DIR`"
        )
    if path not in _announced:
        _announced.add(path)
        log.info("Quick, Draw! data root: %s (%s)", path, reason)
    return path


def _search_dirs(root: Path, kind: str) -> list[Path]:
    return [root / kind, root]


def available_categories(root: str | Path | None = None, kind: str = "simplified") -> list[str]:
    """Sorted category names that have a ``.ndjson`` file under the root (either layout)."""
    root = resolve_root(root)
    names = {path.stem for folder in _search_dirs(root, kind) if folder.is_dir() for path in folder.glob("*.ndjson")}
    return sorted(names)


def category_file(root: str | Path | None, category: str, kind: str = "simplified") -> Path:
    """The file of ``category``: ``<root>/<kind>/<category>.ndjson``, else ``<root>/<category>.ndjson``."""
    root = resolve_root(root)
    for folder in _search_dirs(root, kind):
        candidate = folder / f"{category}.ndjson"
        if candidate.is_file():
            return candidate
    available = available_categories(root, kind)
    raise UnknownCategoryError(
        f"unknown Quick, Draw! category {category!r}: no {category}.ndjson in {root / kind} or {root}; "
        f"available ({len(available)}): {', '.join(available) if available else 'none'}"
    )


def load_category(
    root: str | Path | None,
    category: str,
    limit: int | None = None,
    kind: str = "simplified",
    stats: IterStats | None = None,
) -> list[Drawing]:
    """The first ``limit`` valid drawings of a category (all if ``None``), in file order.

    ``kind`` is ``"simplified"`` or ``"raw"`` (the sub-folder looked in first).
    """
    path = category_file(root, category, kind)
    return list(iter_drawings(path, limit=limit, stats=stats, category=category))
