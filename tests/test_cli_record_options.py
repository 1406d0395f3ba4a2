"""``comgrasp record``: bad options are refused at once in one line; only sessions are replaced."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from comgrasp.analysis.session import open_session
from comgrasp.cli import app
from comgrasp.errors import ComgraspError
from comgrasp.storage.doctor import check_session

runner = CliRunner()


@pytest.mark.parametrize(
    ("args", "flag"),
    [
        (["--strategy", "bogus"], "--strategy"),
        (["--compression", "brotli"], "--compression"),
        (["--trials", "-1"], "--trials"),
        (["--trials", "0"], "--trials"),
        (["--epsilon", "7"], "--epsilon"),
        (["--epsilon-decay", "0"], "--epsilon-decay"),
        (["--alpha", "7"], "--alpha"),
        (["--gamma", "3"], "--gamma"),
        (["--episodes", "0"], "--episodes"),
        (["--validate", "-1"], "--validate"),
        (["--placement", "x"], "--placement"),
        (["--bootstrap", "x"], "--bootstrap"),
        (["--reward", "bogus=1"], "bogus"),
        (["--reward", "r_drop=x"], "--reward"),
        (["--stability", "bogus=1"], "bogus"),
        (["--overwrite", "--resume"], "--resume"),
    ],
)
def test_bad_record_options_are_one_line_errors_leaving_nothing(
    tmp_path: Path, args: list[str], flag: str
) -> None:
    out = tmp_path / "s"
    result = runner.invoke(app, ["record", "--out", str(out), *args])
    assert result.exit_code != 0
    err = result.exception
    assert isinstance(err, ComgraspError), result.output  # main() prints it as one line
    text = str(err)
    assert len(text.splitlines()) == 1 and flag in text
    assert "epsilon_decay" not in text and "object_id" not in text  # flags, not Python names
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_record_overwrite_refuses_a_directory_that_is_not_a_session(tmp_path: Path) -> None:
    out = tmp_path / "work"
    out.mkdir()
    (out / "data.csv").write_text("1,2,3\n", encoding="utf-8")
    result = runner.invoke(app, ["record", "--out", str(out), "--trials", "1", "--overwrite"])
    assert isinstance(result.exception, ComgraspError)
    assert "not a comgrasp session directory" in str(result.exception)
    assert (out / "data.csv").read_text(encoding="utf-8") == "1,2,3\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]


@pytest.mark.slow
def test_record_resume_appends_episodes(tmp_path: Path) -> None:
    out = tmp_path / "s"
    base = ["record", "--out", str(out), "--trials", "1", "--validate", "0"]
    first = runner.invoke(app, [*base, "--compression", "lz4"])
    assert first.exit_code == 0, first.output
    files = {p.name: p.read_bytes() for p in out.iterdir() if p.suffix == ".mcap"}
    again = runner.invoke(app, [*base, "--compression", "lz4"])
    assert isinstance(again.exception, ComgraspError)  # neither --resume nor --overwrite
    resumed = runner.invoke(app, [*base, "--compression", "lz4", "--resume", "--seed", "4"])
    assert resumed.exit_code == 0, resumed.output
    for name, data in files.items():
        assert (out / name).read_bytes() == data
    trials = open_session(out).trials
    assert trials["trial"].to_list() == [0, 1]
    assert trials["episode"].to_list() == [0, 1]
    assert trials["start_ns"][1] > trials["end_ns"][0]
    assert check_session(out).ok


#: Child: ``comgrasp record`` killed by SIGKILL once the session exists, before any trial.
KILLED_BEFORE_THE_FIRST_TRIAL = """
import os, signal, sys
from typer.testing import CliRunner
from comgrasp.cli import app
from comgrasp.recorder import SessionRecorder

SessionRecorder.begin_episode = lambda self, *a, **k: os.kill(os.getpid(), signal.SIGKILL)
CliRunner().invoke(app, ["record", "--out", sys.argv[1], "--trials", "1", "--validate", "0"])
"""


@pytest.mark.slow
def test_record_resume_of_a_session_killed_before_its_first_trial(tmp_path: Path) -> None:
    out = tmp_path / "s"
    proc = subprocess.run(
        [sys.executable, "-c", KILLED_BEFORE_THE_FIRST_TRIAL, str(out)],
        capture_output=True,
        timeout=120,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert not list(out.glob("trial_*"))  # the session exists, no trial finished
    resumed = runner.invoke(
        app, ["record", "--out", str(out), "--trials", "1", "--validate", "0", "--resume"]
    )
    assert resumed.exit_code == 0, resumed.output
    assert open_session(out).trials["trial"].to_list() == [0]
    assert check_session(out).ok
