"""Where the Quick, Draw! files are: the data root and the category files inside it.

Two layouts are accepted, so the same code reads this repository's development subset and a
folder filled by ``python -m torchrl_sketch.data.download``:

* ``<root>/simplified/<category>.ndjson`` (and ``<root>/raw/<category>.ndjson``), as in
  ``../shared/data/quickdraw``;
* ``<root>/<category>.ndjson``, the layout of the official download bucket.

Loading only reads: nothing is ever written into the data root.
"""

from __future__ import annotations

import os
from pathlib import Path

from torchrl_sketch.data.drawing import Drawing
from torchrl_sketch.data.formats import IterStats, iter_drawings

ROOT_ENV_VAR = "QUICKDRAW_ROOT"
REPO_ROOT = Path(__file__).resolve().parents[2]


class UnknownCategoryError(LookupError):
    """A category that has no file under the data root."""


def default_data_root() -> Path:
    """``$QUICKDRAW_ROOT`` if set, else ``<repo root>/../shared/data/quickdraw``.

    Computed from this file's location, not from the working directory, so it holds wherever a
    script (or Hydra) runs.
    """
    from_env = os.environ.get(ROOT_ENV_VAR)
    if from_env:
        return Path(from_env).expanduser().resolve()
    return (REPO_ROOT.parent / "shared" / "data" / "quickdraw").resolve()


def resolve_root(root: str | Path | None) -> Path:
    """The data root to use: ``None`` (the config default) means :func:`default_data_root`."""
    path = default_data_root() if root is None else Path(root).expanduser().resolve()
    if not path.is_dir():
        raise FileNotFoundError(
            f"Quick, Draw! data root {path} does not exist; set data.root or ${ROOT_ENV_VAR}, or fetch "
            "categories with `python -m torchrl_sketch.data.download --categories ... --root DIR`"
        )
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
