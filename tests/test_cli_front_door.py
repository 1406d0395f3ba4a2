"""The command's front door: --version, tidy --help, junk inputs refused in one line, progress
when not on a terminal, human output in one unit per quantity and messages that say what a
difference means."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from comgrasp.analysis.synthetic import synthetic_trials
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
    from comgrasp.dataset.session import open_session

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


# The first minute of a new user: quick answers, no stray blank line, plurals, command order --

#: Where the code under test lives: child processes import it, whatever their working folder.
SRC = Path(__file__).resolve().parents[1] / "src"
FIXTURES = Path(__file__).resolve().parents[1] / "datasets" / "fixtures"
#: Modules that take seconds to import; a refused invocation must not wait for any of them.
HEAVY = ("numpy", "polars", "scipy", "pandas", "pyarrow", "open3d", "mujoco", "dask", "rerun")

#: Child: run ``main()`` on argv, then write which HEAVY (and whether typer) got imported.
PROBE = """
import json, sys
report, heavy, argv = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3:]
sys.argv = ["comgrasp", *argv]
from comgrasp.cli import main
code = 0
try:
    main()
except SystemExit as stop:
    code = stop.code if isinstance(stop.code, int) else 1
loaded = sorted(name for name in heavy if name in sys.modules)
with open(report, "w") as f:
    json.dump({"code": code, "heavy": loaded, "typer": "typer" in sys.modules}, f)
"""


def _env() -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]),
    }


def _probe(
    args: list[str], tmp_path: Path
) -> tuple[dict[str, Any], subprocess.CompletedProcess[str]]:
    report = tmp_path / "probe.json"
    done = subprocess.run(
        [sys.executable, "-c", PROBE, str(report), json.dumps(HEAVY), *args],
        capture_output=True,
        text=True,
        check=False,
        env=_env(),
        cwd=tmp_path,
    )
    assert report.is_file(), done.stderr
    return json.loads(report.read_text()), done


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["summary", "missing"], "missing: no such file or directory"),
        (["summary", "missing", "--by", "bogus"], "--by must be 'action' or 'cell'"),
        (["record", "--trials", "-3", "--out", "new"], "--trials -3: must be at least 1"),
        (["info", "missing"], "missing: no such session directory or trial file"),
        (["com", "missing"], "missing: no such file or directory"),
        (["com", "x", "--height-rule", "up"], "--height-rule 'up': must be one of none, fit"),
        (["record", "--out", "n", "--policy", "identify", "--strategy", "grid"], "major axis"),
        (["replay", "stability", "missing", "--out", "x.parquet"], "missing: no such session"),
        (["replay", "learning", "missing"], "missing: no such file or directory"),
        (["ablate", "missing", "--out", "x.parquet"], "missing: no such file or directory"),
        (["ablate", "missing", "--out", "x.txt"], "x.txt: output must end in .parquet"),
        (["report", "missing", "--out", "rep"], "missing: no such file or directory"),
        (["view", "missing", "--save", "v.rrd"], "missing: no such session directory"),
        (["trials", "missing", "--out", "t.csv"], "missing: no such session directory"),
        (["doctor", "missing"], "missing: no such session directory"),
        (["audit", "missing"], "missing: no such file or directory"),
        (["import", "csv", "missing.csv", "-o", "s"], "missing.csv: cannot read: No such file"),
        (["import", "bag", "missing.bag", "-o", "s"], "missing.bag: no such bag"),
        (["sim", "accuracy", "missing"], "missing: no such session directory"),
        (["replay", "perception", "missing", "--out", "p.csv"], "missing: no such session"),
        (["grasps", "export", "missing", "--out", "g.json"], "missing: no such session"),
    ],
)
def test_a_refused_invocation_answers_before_the_heavy_imports(
    args: list[str], says: str, tmp_path: Path
) -> None:
    """Arguments are checked before numpy, open3d, mujoco, dask...: the refusal is at once,
    one line naming the file or flag, and nothing is left behind."""
    probe, done = _probe(args, tmp_path)
    assert probe["code"] == 2 and probe["heavy"] == [], (probe, done.stderr)
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0], lines
    assert done.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["probe.json"]


def test_help_and_version_import_nothing_heavy_and_version_not_even_typer(tmp_path: Path) -> None:
    from comgrasp import __version__

    helped, done = _probe(["--help"], tmp_path)
    assert helped["code"] == 0 and helped["heavy"] == [], helped
    assert "record" in done.stdout
    version, done = _probe(["--version"], tmp_path)
    assert version == {"code": 0, "heavy": [], "typer": False}
    assert done.stdout == f"comgrasp {__version__}\n"
    module = subprocess.run(
        [sys.executable, "-m", "comgrasp.cli", "--version"],
        capture_output=True,
        text=True,
        check=False,
        env=_env(),
    )
    assert module.returncode == 0 and module.stdout == f"comgrasp {__version__}\n"


def test_importing_the_app_imports_no_heavy_module(tmp_path: Path) -> None:
    code = (
        "import json, sys, typer; from comgrasp.cli import app; typer.main.get_command(app); "
        f"print(json.dumps(sorted(n for n in {list(HEAVY)!r} if n in sys.modules)))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=_env()
    )
    assert json.loads(done.stdout) == []


def test_help_lists_the_commands_in_workflow_order() -> None:
    import re

    result = runner.invoke(app, ["--help"], terminal_width=100)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    start = next(i for i, line in enumerate(lines) if "Commands" in line)
    names = [m.group(1) for line in lines[start:] if (m := re.match(r"(?:│ |  )([\w-]+) ", line))]
    workflow = ["record", "info", "summary", "replay", "ablate", "com", "report", "view"]
    assert names[: len(workflow)] == workflow
    assert {"trials", "doctor", "audit", "sim", "import", "grasps"} <= set(names[len(workflow) :])


@pytest.mark.skipif(not FIXTURES.is_dir(), reason="no fixture sessions (make fixtures)")
@pytest.mark.parametrize(
    "args",
    [
        ["info", "{major}"],
        ["summary", "{major}"],
        ["summary", "{grid}"],
        ["com", "{major}"],
        ["doctor", "{major}"],
        ["audit", "{major}"],
        ["replay", "learning", "{major}"],
        ["trials", "{major}", "--out", "{tmp}/t.csv"],
        ["sim", "objects"],
    ],
)
def test_no_command_opens_its_output_with_a_blank_line(args: list[str], tmp_path: Path) -> None:
    """Piped or logged output starts with its first line of content (a transient progress bar
    off a terminal used to leave an empty line first, on stdout or before an error)."""
    names = {
        "major": str(FIXTURES / "major_axis_bar_a_right"),
        "grid": str(FIXTURES / "grid_hammer_a"),
        "tmp": str(tmp_path),
    }
    argv = [a.format(**names) for a in args]
    done = subprocess.run(
        [*MAIN, *argv], capture_output=True, text=True, check=False, env=_env(), cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip(), done.stderr
    assert done.stdout.splitlines()[0].strip(), done.stdout[:200]
    assert not done.stderr.startswith("\n"), done.stderr[:200]


def test_a_transient_bar_off_a_terminal_writes_nothing() -> None:
    from rich.console import Console

    from comgrasp.cli.progress import transient_bar

    out = io.StringIO()
    with transient_bar(console=Console(file=out)) as bar:
        bar.add_task("working", total=2)
    assert out.getvalue() == ""


def test_counts_read_in_the_right_number(tmp_path: Path) -> None:
    from comgrasp.wording import counted

    assert counted(1, "episode") == "1 episode" and counted(0, "episode") == "0 episodes"
    assert counted(2, "entity", "entities") == "2 entities"
    if FIXTURES.is_dir():  # the fixture sessions hold one episode each
        result = runner.invoke(app, ["info", str(FIXTURES / "major_axis_bar_a_right")])
        assert result.exit_code == 0, result.output
        assert "in 1 episode " in result.output and "1 episodes" not in result.output
