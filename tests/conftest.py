"""Fixtures shared by the test suite."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def quickdraw_root() -> Path:
    """The read-only Quick, Draw! development subset, ``<repo root>/../shared/data/quickdraw``."""
    root = REPO_ROOT.parent / "shared" / "data" / "quickdraw"
    assert (root / "simplified").is_dir(), f"Quick, Draw! test data missing: expected {root}/simplified"
    return root
