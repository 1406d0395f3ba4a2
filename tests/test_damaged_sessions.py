"""A session with a missing or damaged trial file is never analysed silently.

Every command that reads sessions names each damaged trial (file, trial, reason) on stderr,
one line each, and exits non-zero; with ``--allow-damaged`` it computes without exactly
those trials and its output says which are missing. The rule lives in the library: the
Python API raises :class:`~comgrasp.errors.DamagedSessionError` unless
``allow_damaged=True``, and the result then lists the missing trials.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import polars as pl
import pytest

from comgrasp.analysis import load_trials, replay_stability, summarize
from comgrasp.dataset.session import open_session
from comgrasp.errors import DamagedSessionError
from test_session_reader import record_session

VICTIM = 1  # the second trial of the first episode
VICTIM_FILE = "trial_000001.mcap"


@pytest.fixture(scope="module")
def intact(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_session(tmp_path_factory.mktemp("intact") / "sess", n_trials=4)


def _delete(path: Path) -> None:
    path.unlink()


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


DAMAGES: dict[str, Callable[[Path], None]] = {"deleted": _delete, "truncated": _truncate}


@pytest.fixture(params=sorted(DAMAGES))
def damaged(request: pytest.FixtureRequest, intact: Path, tmp_path: Path) -> tuple[str, Path]:
    """A copy of the intact session with trial 1's file deleted or cut in half."""
    copy = shutil.copytree(intact, tmp_path / "sess")
    DAMAGES[request.param](copy / VICTIM_FILE)
    return request.param, copy


def _run(
    args: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> tuple[int, str, str]:
    """``comgrasp ARGS`` through the console entry point: exit code, stdout, stderr."""
    from comgrasp.cli import main

    monkeypatch.setattr(sys, "argv", ["comgrasp", *args])
    code: int | str | None = 0
    try:
        main()
    except SystemExit as done:
        code = done.code
    out, err = capsys.readouterr()
    return int(code or 0), out, err


def _commands(session: Path, tmp: Path) -> dict[str, list[str]]:
    """Every command that reads sessions, with what it writes under ``tmp``."""
    s = str(session)
    return {
        "summary": ["summary", s],
        "summary --json": ["summary", s, "--json"],
        "trials": ["trials", s, "--out", str(tmp / "t.parquet")],
        "trials --units": ["trials", s, "--units", "--out", str(tmp / "u.csv")],
        "replay stability": ["replay", "stability", s, "--out", str(tmp / "re.parquet")],
        "replay learning": ["replay", "learning", s],
        "com": ["com", s, "--n-boot", "50"],
        "audit": ["audit", s],
        "ablate": ["ablate", s, "--alpha", "0.05,0.1", "--out", str(tmp / "ab.parquet")],
        "report": ["report", s, "--out", str(tmp / "report"), "--n-boot", "50"],
    }


COMMANDS = sorted(_commands(Path("s"), Path("t")))


def _problem_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("problem:")]


@pytest.mark.parametrize("command", COMMANDS)
def test_a_damaged_trial_stops_every_command_naming_file_and_trial(
    command: str,
    damaged: tuple[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _, session = damaged
    out_dir = tmp_path / "out"
    code, out, err = _run(_commands(session, out_dir)[command], capsys, monkeypatch)
    assert code != 0, out
    assert "Traceback" not in err
    (line,) = _problem_lines(err)  # one line, naming the file and the trial
    assert line.startswith(f"problem: {session / VICTIM_FILE}, trial {VICTIM}: ")
    assert "missing" in line if damaged[0] == "deleted" else "truncated" in line
    assert err.strip().splitlines()[-1].startswith("error: ")
    assert "--allow-damaged" in err
    assert not out_dir.exists() or not any(out_dir.rglob("*.*"))  # nothing written


@pytest.mark.parametrize("command", COMMANDS)
def test_allow_damaged_computes_without_the_trial_and_says_so(
    command: str,
    damaged: tuple[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _, session = damaged
    args = [*_commands(session, tmp_path)[command], "--allow-damaged"]
    code, out, err = _run(args, capsys, monkeypatch)
    allowed = (0, 1) if command == "audit" else (0,)  # audit: 1 when a trial is flagged
    assert code in allowed, (out, err)
    assert "Traceback" not in err
    if command == "summary --json":
        doc = json.loads(out)
        assert [(m["trial"], Path(m["file"]).name) for m in doc["missing_trials"]] == [
            (VICTIM, VICTIM_FILE)
        ]
        assert sum(r["n"] for r in doc["rows"]) == 3  # 4 recorded, 1 left out
    else:
        assert "missing trials: 1 trial left out because its file is missing or damaged" in out
        assert f"sess trial {VICTIM} ({VICTIM_FILE})" in out
    if command == "report":
        text = (tmp_path / "report" / "report.md").read_text()
        assert "Missing trials: 1 trial left out" in text and VICTIM_FILE in text


def test_info_exits_non_zero_when_it_lists_a_problem(
    damaged: tuple[str, Path],
    intact: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    code, out, _ = _run(["info", str(damaged[1])], capsys, monkeypatch)
    assert code == 1 and "problem:" in out
    code, out, _ = _run(["info", str(damaged[1]), "--json"], capsys, monkeypatch)
    assert code == 1
    (hit,) = json.loads(out)["damaged_trials"]
    assert hit["trial"] == VICTIM and Path(hit["file"]).name == VICTIM_FILE
    code, out, _ = _run(["info", str(intact)], capsys, monkeypatch)
    assert code == 0 and "problem" not in out


def test_written_tables_carry_the_missing_trial_and_refuse_it_when_read(
    damaged: tuple[str, Path],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A table written with --allow-damaged says what it lacks (a row with status
    ``damaged`` and the reason), and whoever reads it is told again."""
    _, session = damaged
    for out in (tmp_path / "t.parquet", tmp_path / "t.csv"):
        code, _, _ = _run(
            ["trials", str(session), "--out", str(out), "--allow-damaged"], capsys, monkeypatch
        )
        assert code == 0
        table = pl.read_parquet(out) if out.suffix == ".parquet" else pl.read_csv(out)
        row = table.filter(pl.col("trial") == VICTIM).row(0, named=True)
        assert row["status"] == "damaged" and row["file"] == VICTIM_FILE
        assert row["detail"] and math.isnan(row["theta_deg"]) and row["reward"] is None
        assert table.filter(pl.col("status") != "damaged").height == 3
        code, _, err = _run(["summary", str(out)], capsys, monkeypatch)
        assert code == 2 and f"{VICTIM_FILE}, trial {VICTIM}:" in _problem_lines(err)[0]
        ts = load_trials(out, allow_damaged=True)
        assert [(m.trial, m.file.name) for m in ts.missing] == [(VICTIM, VICTIM_FILE)]
        assert VICTIM not in ts.trials["trial"].to_list()


# The Python API ----------------------------------------------------------------------------


def test_load_trials_raises_naming_the_trial_unless_allowed(
    damaged: tuple[str, Path], intact: Path
) -> None:
    kind, session = damaged
    with pytest.raises(DamagedSessionError) as refused:
        load_trials(str(session))
    (hit,) = refused.value.damaged
    assert (hit.file, hit.trial, hit.session) == (session / VICTIM_FILE, VICTIM, "sess")
    assert ("file missing" if kind == "deleted" else "truncated") in hit.reason
    assert str(session / VICTIM_FILE) in str(refused.value)
    ts = load_trials(session, allow_damaged=True)
    assert ts.missing == (hit,)
    assert ts.trials["trial"].to_list() == [0, 2, 3]
    assert load_trials(intact).trials["trial"].to_list() == [0, 1, 2, 3]
    summary = summarize(ts)
    assert summary.missing == (hit,) and sum(r.n for r in summary.rows) == 3
    assert "1 trial(s) missing" in repr(ts) and "1 trial(s) missing" in repr(summary)


def test_replay_stability_raises_unless_allowed_and_the_table_lists_the_trial(
    damaged: tuple[str, Path], tmp_path: Path
) -> None:
    from comgrasp.analysis import write_table

    _, session = damaged
    with pytest.raises(DamagedSessionError) as refused:
        replay_stability(str(session))
    assert [(d.file.name, d.trial) for d in refused.value.damaged] == [(VICTIM_FILE, VICTIM)]
    ts = replay_stability(str(session), allow_damaged=True)
    assert ts.trials["trial"].to_list() == [0, 2, 3]
    assert [d.trial for d in ts.missing] == [VICTIM]
    back = load_trials(write_table(ts, tmp_path / "re.parquet"), allow_damaged=True)
    assert [(d.trial, d.file.name) for d in back.missing] == [(VICTIM, VICTIM_FILE)]
    assert back.trials["trial"].to_list() == [0, 2, 3]


def test_a_bad_chunk_found_while_measuring_is_damage_too(intact: Path, tmp_path: Path) -> None:
    """An indexed file whose chunk fails its check lists nothing on opening; the replay
    finds it when it reads the clouds, and the same rule applies."""
    from comgrasp.analysis import ablate
    from comgrasp.storage.trial_file import TrialFile

    copy = shutil.copytree(intact, tmp_path / "sess")
    victim = copy / VICTIM_FILE
    index = max(TrialFile(victim).chunk_indexes, key=lambda c: c.chunk_length)
    data = bytearray(victim.read_bytes())
    data[index.chunk_start_offset + index.chunk_length - index.compressed_size // 2] ^= 0xFF
    victim.write_bytes(bytes(data))
    assert open_session(copy).damaged == []  # the index still matches: not read yet
    with pytest.raises(DamagedSessionError, match="corrupt chunk") as refused:
        replay_stability(copy)
    assert [(d.file, d.trial) for d in refused.value.damaged] == [(victim, VICTIM)]
    ts = replay_stability(copy, allow_damaged=True)
    assert ts.trials["trial"].to_list() == [0, 2, 3] and ts.missing[0].trial == VICTIM
    with pytest.raises(DamagedSessionError):
        ablate(copy, stability=["sor_k=8,16"])
    frame = ablate(copy, stability=["sor_k=8,16"], allow_damaged=True)
    assert frame.height == 2
    assert set(frame["missing_trials"]) == {f"sess trial {VICTIM} ({VICTIM_FILE})"}
    from comgrasp.analysis.learning.sweep import ablation_summary

    said = ablation_summary(frame)  # what ``comgrasp ablate`` prints: the trial once
    assert said["missing"] == [f"sess trial {VICTIM} ({VICTIM_FILE})"] and said["rows"] == 2
    assert ablation_summary(frame.drop("missing_trials"))["missing"] is None
