"""Shared pytest fixtures and paths."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings

# Every run draws the same examples (derandomize) and keeps no example database, so a test
# fails or passes the same way on every machine and every run (docs/determinism.md).
settings.register_profile("comgrasp", derandomize=True, database=None, print_blob=True)
settings.load_profile("comgrasp")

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


# Determinism (docs/determinism.md) -----------------------------------------------------------


@pytest.fixture(scope="session")
def fixtures_platform_differences() -> list[str]:
    """How this machine differs from the one that made datasets/fixtures/ (empty: the same).

    Bit equality with the committed fixtures is promised only where this is empty; elsewhere
    replayed values agree within ``comgrasp.numeric_platform.REPLAY_TOLERANCE_*``.
    """
    import json

    from comgrasp.numeric_platform import numeric_platform, platform_differences

    stored = FIXTURES.parent / f"{FIXTURES.name}.platform.json"
    if not stored.is_file():
        return [f"{stored.name} is missing: run make fixtures"]
    return platform_differences(json.loads(stored.read_text()), numeric_platform())
