"""The notebooks read ``SESSIONS`` / ``$COMGRASP_SESSIONS`` from where the user started
Jupyter (``$PWD``), else the clone's root, never from ``notebooks/`` where Jupyter starts
the kernel."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from comgrasp.analysis import notebook_sessions
from comgrasp.dataset.notebook_paths import fixture_sessions, resolve_user_path

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = ("explore_session", "reward_ablation", "com_estimation")


@pytest.fixture
def clone(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A clone-like folder (datasets/fixtures/ with one session, notebooks/) whose kernel
    runs in notebooks/, as Jupyter starts it."""
    root = tmp_path / "clone"
    (root / "datasets" / "fixtures" / "fix_a").mkdir(parents=True)
    (root / "datasets" / "fixtures" / "fix_a" / "metadata.yaml").write_text("x: 1\n")
    (root / "notebooks").mkdir()
    monkeypatch.chdir(root / "notebooks")
    monkeypatch.delenv("COMGRASP_SESSIONS", raising=False)
    monkeypatch.delenv("COMGRASP_FIXTURES", raising=False)
    return root


def test_relative_paths_are_read_from_where_jupyter_was_started(
    clone: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    started = tmp_path / "home"
    (started / "sessions" / "bar").mkdir(parents=True)
    (clone / "notebooks" / "sessions" / "bar").mkdir(parents=True)  # a decoy beside the kernel
    monkeypatch.setenv("PWD", str(started))
    monkeypatch.setenv("COMGRASP_SESSIONS", os.pathsep.join(["sessions/bar", str(clone)]))
    assert notebook_sessions() == [started.resolve() / "sessions" / "bar", clone]
    assert notebook_sessions(["sessions/bar"]) == [started.resolve() / "sessions" / "bar"]


def test_else_from_the_clone_root_not_notebooks(
    clone: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (clone / "sessions" / "bar").mkdir(parents=True)
    (clone / "notebooks" / "sessions" / "bar").mkdir(parents=True)  # a decoy beside the kernel
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.setenv("PWD", str(elsewhere))  # started elsewhere, the path is not there
    monkeypatch.setenv("COMGRASP_SESSIONS", "sessions/bar")
    assert notebook_sessions() == [clone.resolve() / "sessions" / "bar"]
    monkeypatch.delenv("PWD")
    assert notebook_sessions() == [clone.resolve() / "sessions" / "bar"]


def test_a_path_found_nowhere_is_one_clear_error(
    clone: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PWD", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="sessions/none") as err:
        resolve_user_path("sessions/none")
    assert str(tmp_path.resolve()) in str(err.value) and str(clone.resolve()) in str(err.value)


def test_empty_means_the_fixture_sessions(
    clone: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert notebook_sessions() == [clone.resolve() / "datasets" / "fixtures" / "fix_a"]
    other = tmp_path / "start" / "fx" / "fix_b"
    other.mkdir(parents=True)
    (other / "metadata.yaml").write_text("x: 1\n")
    monkeypatch.setenv("PWD", str(tmp_path / "start"))
    monkeypatch.setenv("COMGRASP_FIXTURES", "fx")  # relative: from where Jupyter started
    assert fixture_sessions() == [other.resolve()]


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_each_notebook_first_cell_resolves_from_the_start_folder(
    name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The committed first cell, run as Jupyter runs it (cwd notebooks/)."""
    book = json.loads((REPO / "notebooks" / f"{name}.ipynb").read_text(encoding="utf-8"))
    first = next(c for c in book["cells"] if c["cell_type"] == "code")
    started = tmp_path / "start"
    (started / "sessions" / "s1").mkdir(parents=True)
    monkeypatch.chdir(REPO / "notebooks")
    monkeypatch.setenv("PWD", str(started))
    monkeypatch.setenv("COMGRASP_SESSIONS", "sessions/s1")
    namespace: dict[str, object] = {}
    exec("".join(first["source"]), namespace)
    assert namespace["sessions"] == [started.resolve() / "sessions" / "s1"]
