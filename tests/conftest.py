"""Shared pytest fixtures and paths."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO_ROOT.parent / "shared" / "data"
FIXTURES = REPO_ROOT / "datasets" / "fixtures"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def shared_bags() -> Path:
    """Bags written by others for interop tests; skip where they are absent (a user's clone)."""
    bags = SHARED_DATA / "bags"
    if not bags.is_dir():
        pytest.skip(f"interop bags not present at {bags}")
    return bags
