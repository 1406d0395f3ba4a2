"""The command's front door: --version, tidy --help, junk inputs refused in one line, progress
when not on a terminal, human output in one unit per quantity and messages that say what a
difference means."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from comgrasp.analysis.trial_tables import synthetic_trials
from comgrasp.cli import app
from comgrasp.cli.learning_cmds import _q_difference
from comgrasp.cli.progress import LineProgress, progress
from comgrasp.cli.stability_cmds import _comparison
from comgrasp.errors import ReplayError, SessionError

runner = CliRunner()
MAIN = [sys.executable, "-c", "from comgrasp.cli import main; main()"]


@pytest.fixture(scope="module")
def tables(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("tables")
    major = synthetic_trials(
        np.random.default_rng(1), n_trials=30, n_validate=3, valid_actions=(0, 1, 2, 3)
    )
    grid = synthetic_trials(
        np.random.default_rng(2), n_trials=48, strategy="grid", invalid_cells=((0, 1),)
    )
    paths = {"major": d / "major.parquet", "grid": d / "grid.parquet"}
    major.write_parquet(paths["major"])
    grid.write_parquet(paths["grid"])
    return paths


def test_version() -> None:
    from comgrasp import __version__

    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0, result.output
    assert result.output.strip() == f"comgrasp {__version__}"


def _command_paths(command: Any, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = [prefix]
    for name, sub in getattr(command, "commands", {}).items():
        out.extend(_command_paths(sub, (*prefix, name)))
    return out


def test_help_of_every_command_has_no_type_noise() -> None:
    import typer

    root = typer.main.get_command(app)
    paths = _command_paths(root)
    assert ("summary",) in paths and ("replay", "stability") in paths
    for path in paths:
        result = runner.invoke(app, [*path, "--help"], terminal_width=100)
        assert result.exit_code == 0, (path, result.output)
        for noise in ("<bool>", "<list[", "<str>", "<Path>", "<int>", "<float>"):
            assert noise not in result.output, (path, noise)
    summary_help = runner.invoke(app, ["summary", "--help"]).output
    assert "PATHS" in summary_help and "TEXT" in summary_help


@pytest.mark.parametrize(
    ("args", "name"),
    [
        (["summary", "junk.txt"], "junk.txt"),
        (["trials", "report.png", "--out", "x.csv"], "report.png"),
        (["info", "junk.txt"], "junk.txt"),
        (["com", "report.png"], "report.png"),
    ],
)
def test_junk_input_is_refused_in_one_line(args: list[str], name: str, tmp_path: Path) -> None:
    (tmp_path / "junk.txt").write_text("hello\n")
    (tmp_path / "report.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    done = subprocess.run([*MAIN, *args], cwd=tmp_path, capture_output=True, text=True, check=False)
    assert done.returncode == 2, done.stdout
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {name}: not a session"), lines
    assert not (tmp_path / "x.csv").exists()


def test_a_file_without_mcap_magic_is_refused_alone_and_listed_in_a_session(
    tmp_path: Path,
) -> None:
    """Named alone, a file with no MCAP magic is refused; in a session it is kept and flagged."""
    from comgrasp.analysis.session import open_session

    damaged = tmp_path / "trial_000000.mcap"
    damaged.write_bytes(b"not mcap at all")
    with pytest.raises(SessionError, match="no MCAP magic"):
        open_session(damaged)
    session = open_session(tmp_path)
    assert session.trials.height == 1 and any("magic" in p for p in session.problems)
    other = tmp_path / "x.bin"
    other.write_bytes(b"abc")
    with pytest.raises(SessionError, match="not a session"):
        open_session(other)


def test_line_progress_prints_first_periodic_and_last() -> None:
    now = [0.0]
    out = io.StringIO()
    lines = LineProgress("replaying", out, interval_s=5.0, clock=lambda: now[0])
    for done in range(11):
        now[0] = 1.0 * done
        lines.update(done, 10)
    lines.update(10, 10)
    text = out.getvalue().splitlines()
    assert text == [
        "replaying 0/10 (0 s)",
        "replaying 5/10 (5 s)",
        "replaying 10/10 (10 s)",
    ]


def test_line_progress_names_each_step() -> None:
    out = io.StringIO()
    lines = LineProgress("report", out, clock=lambda: 0.0)
    lines.update(1, 3, "load")
    lines.update(2, 3, "tables")
    assert out.getvalue().splitlines() == ["report: load 1/3 (0 s)", "report: tables 2/3 (0 s)"]


def test_progress_off_a_terminal_writes_lines_to_its_stream() -> None:
    out = io.StringIO()
    with progress("ablating 3 configurations", stream=out) as update:
        update(1, 1, None)
    assert out.getvalue().splitlines() == ["ablating 3 configurations 1/1 (0 s)"]


def test_silent_work_still_prints_a_heartbeat() -> None:
    now = [0.0]
    out = io.StringIO()
    lines = LineProgress("ablating", out, interval_s=5.0, clock=lambda: now[0])
    lines.heartbeat()
    now[0] = 6.0
    lines.heartbeat()
    lines.heartbeat()
    now[0] = 12.0
    lines.update(1, 1)
    now[0] = 20.0
    lines.heartbeat()  # complete: nothing more
    assert out.getvalue().splitlines() == ["ablating ... (6 s)", "ablating 1/1 (12 s)"]


def test_heartbeat_thread_runs_while_the_work_is_silent() -> None:
    import time

    out = io.StringIO()
    with progress("waiting", stream=out, interval_s=0.2):
        time.sleep(0.5)
    assert out.getvalue().startswith("waiting ... (")


def test_summary_groups_grid_by_cell_and_refuses_cell_on_major(
    tables: dict[str, Path],
) -> None:
    grid = runner.invoke(app, ["summary", str(tables["grid"]), "--json"])
    assert grid.exit_code == 0, grid.output
    assert json.loads(grid.stdout)["by"] == "cell"
    major = runner.invoke(app, ["summary", str(tables["major"]), "--by", "cell"])
    assert major.exit_code != 0
    assert isinstance(major.exception, ReplayError) and "grid session" in str(major.exception)


def test_summary_table_shows_validation_se_and_units(tables: dict[str, Path]) -> None:
    result = runner.invoke(app, ["summary", str(tables["major"])], terminal_width=120)
    assert result.exit_code == 0, result.output
    out = result.output
    assert "training, per action" in out and "validation (only a* is executed)" in out
    assert "Δz" in out and "(mm)" in out and "|Δpitch|" in out and "(deg)" in out
    assert " ± " in out
    assert "cannot be told apart from a*" in out and "Wilson" in out


def test_difference_messages_say_what_they_mean() -> None:
    assert "reproduces" in _comparison(0.0, 0.0, [])
    changed = _comparison(1.5, 0.002, ["sor_k=4"])
    assert "2 mm" in changed and "expected" in changed and "sor_k=4" in changed
    assert "another software version" in _comparison(0.1, 0.0, [])
    assert "expected: replayed with other constants, alpha=0.1" in _q_difference(
        189.0, ["alpha=0.1"]
    )
    assert "reproduces" in _q_difference(0.0, [])


def test_com_speaks_millimetres_along_the_axis(tmp_path: Path) -> None:
    # pitches from the friction-limited pivot the estimate models (docs/learning.md)
    major = tmp_path / "major.parquet"
    synthetic_trials(np.random.default_rng(1), n_trials=30, dead_zone_m=0.025).write_parquet(major)
    result = runner.invoke(app, ["com", str(major)])
    assert result.exit_code == 0, result.output
    assert "CoM along the major axis" in result.output and " mm" in result.output
