"""Shared pytest fixtures and paths."""

from __future__ import annotations

import os
from functools import lru_cache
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


#: Set in the child process of a test re-run under the fixtures' numeric settings.
_UNDER_FIXTURE_ENV = "COMGRASP_TEST_UNDER_FIXTURE_ENV"


def _stored_platform() -> dict[str, object] | None:
    import json

    stored = FIXTURES.parent / f"{FIXTURES.name}.platform.json"
    return json.loads(stored.read_text()) if stored.is_file() else None


@pytest.fixture(scope="session")
def fixtures_platform_differences() -> list[str]:
    """How this process differs from the one that made datasets/fixtures/ (empty: the same).

    Bit equality with the committed fixtures is promised only where this is empty; elsewhere
    replayed values agree within ``comgrasp.numeric_platform.REPLAY_TOLERANCE_*``. A test
    marked ``fixture_bits`` is re-run in a child process under the fixtures' numeric settings
    where that makes this empty (see ``pytest_pyfunc_call``), so on a machine that can
    produce the fixtures' bits it runs as on the machine that made them.
    """
    from comgrasp.numeric_platform import numeric_platform, platform_differences

    stored = _stored_platform()
    if stored is None:
        return ["datasets/fixtures.platform.json is missing: run make fixtures"]
    return platform_differences(stored, numeric_platform())


@lru_cache(maxsize=1)
def _differences_under_fixture_env() -> tuple[str, ...]:
    """How a child process under ``FIXTURE_ENV`` differs from the fixtures' platform."""
    import json
    import subprocess
    import sys

    from comgrasp.numeric_platform import FIXTURE_ENV, platform_differences

    stored = _stored_platform()
    if stored is None:
        return ("datasets/fixtures.platform.json is missing",)
    child = subprocess.run(
        [sys.executable, "-m", "comgrasp.numeric_platform"],
        env=os.environ | FIXTURE_ENV,
        capture_output=True,
        text=True,
        check=True,
    )
    return tuple(platform_differences(stored, json.loads(child.stdout)))


def _differs_here() -> bool:
    from comgrasp.numeric_platform import numeric_platform

    return _stored_platform() != numeric_platform()


@pytest.hookimpl(tryfirst=True)
def pytest_pyfunc_call(pyfuncitem: pytest.Function) -> bool | None:
    """Run a ``fixture_bits`` test under the fixtures' numeric settings where they differ here.

    numpy's SIMD targets, OpenBLAS's kernels and numba's target are fixed at import, so the
    test runs again in a child pytest with ``FIXTURE_ENV``; it passes or fails as the child
    does. Where even those settings cannot give the fixtures' platform (another CPU level,
    other library versions), the test runs here and takes its documented other-platform path.
    """
    if pyfuncitem.get_closest_marker("fixture_bits") is None or os.environ.get(_UNDER_FIXTURE_ENV):
        return None
    if not _differs_here() or _differences_under_fixture_env():
        return None
    import subprocess
    import sys

    from comgrasp.numeric_platform import FIXTURE_ENV

    child = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", pyfuncitem.nodeid],
        cwd=REPO_ROOT,
        env=os.environ | FIXTURE_ENV | {_UNDER_FIXTURE_ENV: "1"},
        capture_output=True,
        text=True,
    )
    if child.returncode == 0 and " passed" not in child.stdout:
        reasons = [line for line in child.stdout.splitlines() if line.startswith("SKIPPED")]
        pytest.skip("under the fixtures' numeric settings: " + " ".join(reasons or ["no pass"]))
    if child.returncode != 0:
        pytest.fail(
            "under the fixtures' numeric settings (FIXTURE_ENV) this test failed:\n"
            + child.stdout[-4000:]
            + child.stderr[-2000:],
            pytrace=False,
        )
    return True
