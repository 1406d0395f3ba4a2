"""``comgrasp record``: bad options are refused at once in one line; only sessions are replaced."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from comgrasp.cli import app
from comgrasp.dataset.session import open_session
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
        (["--policy", "greedy"], "--policy"),
        (["--policy", "identify", "--strategy", "grid"], "--policy"),
        (["--state-yaw-bins", "round"], "--state-yaw-bins"),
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


def _help_text(command: str) -> str:
    """The help of ``command`` as one line of words (rich's boxes and wrapping removed)."""
    result = runner.invoke(app, [command, "--help"])
    assert result.exit_code == 0, result.output
    return " ".join(result.output.replace("│", " ").split())


def test_record_help_says_stability_and_reward_set_what_is_recorded() -> None:
    """``record --stability`` sets the online measurement (it is no replay); the help says so,
    while the analysis commands keep their re-measuring help."""
    text = _help_text("record")
    assert "measured with it while recording" in text and "re-measures" not in text
    assert "recomputes regime and reward" not in text and "use it while recording" in text
    assert "sor_k" in text and "r_drop" in text  # every name still listed
    assert "re-measures the clouds" in _help_text("summary")


def test_record_without_options_records_the_twins_defaults() -> None:
    """One home per default: ``record`` asks for what ``TwinConfig()`` is, and its help
    shows those values."""
    from comgrasp.sim.cell import TwinConfig
    from comgrasp.sim.record_config import RECORD_DEFAULTS, RecordConfig

    assert RecordConfig().twin_config() == TwinConfig()
    text = _help_text("record")
    for flag, value in (
        ("--trials INTEGER", RECORD_DEFAULTS.trials),
        ("--epsilon-decay NUMBER", RECORD_DEFAULTS.epsilon_decay),
        ("--alpha NUMBER", RECORD_DEFAULTS.alpha),
        ("--object TEXT", RECORD_DEFAULTS.object_id),
    ):
        assert f"{flag} " in text and f"[default: {value}]" in text.split(flag, 1)[1][:120]


FIXTURES = Path(__file__).resolve().parents[1] / "datasets" / "fixtures"


@pytest.mark.skipif(not FIXTURES.is_dir(), reason="no fixture sessions (make fixtures)")
@pytest.mark.parametrize(
    ("name", "strategy", "object_id"),
    [
        ("major_axis_bar_a_right", "major-axis", "bar_a_right"),
        ("grid_hammer_a", "grid", "hammer_a"),
    ],
)
def test_record_closing_table_fits_80_columns(name: str, strategy: str, object_id: str) -> None:
    """The table ``record`` ends with is read in an 80-column terminal: its title and header
    need no more (nothing wrapped, nothing cut to an ellipsis)."""
    from types import SimpleNamespace

    from rich.console import Console
    from rich.measure import Measurement

    from comgrasp.cli.record_cmds import _summary_table

    session = SimpleNamespace(
        path=FIXTURES / name, config=SimpleNamespace(strategy=strategy, object_id=object_id)
    )
    table = _summary_table(session)
    wide = Console(width=200)
    assert Measurement.get(wide, wide.options, table).maximum <= 80
    narrow = Console(width=80, record=True)
    narrow.print(table)
    lines = narrow.export_text().splitlines()
    assert object_id in lines[0] and "…" not in "\n".join(lines)
    header = " ".join(" ".join(lines[1:3]).split())
    assert "key valid N success reward" in header and "validated" in header


@pytest.mark.slow
def test_record_prints_its_table_first_and_counts_in_the_right_number(tmp_path: Path) -> None:
    """Piped, ``record`` opens with its closing table's title (no blank line left by the
    progress bar) and ends with "1 trial", not "1 trials"."""
    src = Path(__file__).resolve().parents[1] / "src"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(src), os.environ.get("PYTHONPATH", "")]),
    }
    record = ["record", "--out", str(tmp_path / "s"), "--trials", "1", "--validate", "0"]
    done = subprocess.run(
        [sys.executable, "-m", "comgrasp.cli", *record],
        capture_output=True,
        text=True,
        check=False,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "training per action" in lines[0], done.stdout
    assert any(line.startswith("1 trial -> ") for line in lines), done.stdout
