"""Fixtures shared by the test suite."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def quickdraw_root() -> Path:
    """The Quick, Draw! development data: ``$QUICKDRAW_ROOT`` when set (it must then exist), else
    ``<repo root>/../shared/data/quickdraw``; without either the tests that need it skip, saying how
    to get it (a bare clone still runs the rest)."""
    if os.environ.get("QUICKDRAW_ROOT"):
        root = Path(os.environ["QUICKDRAW_ROOT"])
        assert (root / "simplified").is_dir(), f"QUICKDRAW_ROOT={root}: expected Quick, Draw! files in {root}/simplified"
        return root
    root = REPO_ROOT.parent / "shared" / "data" / "quickdraw"
    if not (root / "simplified").is_dir():
        pytest.skip(f"needs the Quick, Draw! data: set QUICKDRAW_ROOT or place it at {root} "
                    "(python -m torchrl_sketch.data.download --categories ... --root DIR fetches official files)")
    return root
