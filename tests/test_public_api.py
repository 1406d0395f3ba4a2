"""What a notebook user of ``comgrasp.analysis`` relies on: one path as a str, summaries as
tables, one-line reprs, grid sessions summarized per cell, the CLI's sweep strings, and CoM
figures in millimetres with their frame."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp.analysis import (
    AblationGrid,
    ablate,
    load_trials,
    open_session,
    replay_stability,
    summarize,
)
from comgrasp.analysis.stability.replay import remeasure_table
from comgrasp.analysis.synthetic import synthetic_trials
from comgrasp.cli import app
from comgrasp.errors import ReplayError
from conftest import FIXTURES
from test_session_reader import record_session

runner = CliRunner()


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_session(tmp_path_factory.mktemp("api") / "sess", n_trials=4)


@pytest.fixture(scope="module")
def tables(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("api_tables")
    major = synthetic_trials(np.random.default_rng(1), n_trials=30, session="bar_run")
    grid = synthetic_trials(  # the friction-limited pivot the CoM estimate models
        np.random.default_rng(2), n_trials=48, strategy="grid", session="tee_run", dead_zone_m=0.015
    )
    paths = {"major": d / "major.parquet", "grid": d / "grid.parquet"}
    major.write_parquet(paths["major"])
    grid.write_parquet(paths["grid"])
    return paths


def test_one_path_may_be_a_str_or_a_path(session_dir: Path) -> None:
    listed = load_trials([session_dir]).trials
    assert load_trials(str(session_dir)).trials.equals(listed)
    assert load_trials(session_dir).trials.equals(listed)
    replayed = replay_stability([session_dir]).trials
    assert replay_stability(str(session_dir)).trials.equals(replayed)
    assert replay_stability(open_session(session_dir)).trials.equals(replayed)


def test_a_misspelt_replay_keyword_is_refused_as_python_refuses_it(
    session_dir: Path, tables: dict[str, Path]
) -> None:
    """The replay keywords are typed ``**options``: a name that is none of them must still
    fail at once (not be ignored), the keywords spelt right still work, and each is read."""
    calls = {
        "load_trials": lambda **kw: load_trials(tables["major"], **kw),
        "replay_stability": lambda **kw: replay_stability(session_dir, **kw),
        "remeasure_table": lambda **kw: remeasure_table([session_dir], **kw),
        "ablate": lambda **kw: ablate(tables["major"], **kw),
    }
    for name, call in calls.items():
        with pytest.raises(
            TypeError, match=rf"^{name}\(\) got an unexpected keyword argument 'worker'$"
        ):
            call(worker=2)
    with pytest.raises(ReplayError, match="--workers must be >= 1, got 0"):
        replay_stability(session_dir, workers=0)
    changed = replay_stability(session_dir, reward=["r_drop=-7"], workers=1, scheduler=None)
    assert changed.configs[changed.trials["session"][0]]["reward"]["r_drop"] == -7.0


def test_summary_as_polars_and_pandas(tables: dict[str, Path]) -> None:
    result = summarize(load_trials(tables["major"]))
    frame = result.to_polars()
    rows = result.to_json()["rows"]
    assert frame.height == len(rows)
    assert frame["action"].to_list() == [r["key"] for r in rows]
    assert frame["n"].to_list() == [r["n"] for r in rows]
    for got, row in zip(frame["dz_mean_mm"].to_list(), rows, strict=True):
        assert got == pytest.approx(1000 * row["dz_mean"])  # millimetres, named so
    assert frame.filter(pl.col("best"))["action"].to_list() == [result.best]
    assert frame.schema["success_rate"] == pl.Float64
    pandas = result.to_pandas()
    assert list(pandas.columns) == frame.columns and len(pandas) == frame.height
    grid = summarize(load_trials(tables["grid"])).to_polars()
    assert {"cell_i", "cell_j"} <= set(grid.columns) and "action" not in grid.columns


def test_reprs_are_one_short_line(session_dir: Path, tables: dict[str, Path]) -> None:
    session = open_session(session_dir)
    ts = load_trials(session_dir)
    result = summarize(ts)
    for obj, words in (
        (session, ("Session", "'sess'", "4 trials", "2 episode")),
        (ts, ("TrialSet", "4 trials", "1 session", "sess")),
        (result, ("Summary by action", "trials", "a* =")),
    ):
        text = repr(obj)
        assert "\n" not in text and len(text) < 200, text
        assert all(w in text for w in words), text
        assert "shape:" not in text and "┌" not in text  # no table dump


def test_summarize_groups_a_grid_session_by_cell_by_default(tables: dict[str, Path]) -> None:
    grid = load_trials(tables["grid"])
    assert summarize(grid).by == "cell"
    assert summarize(grid.trials).by == "cell"
    assert all(isinstance(r.key, tuple) for r in summarize(grid).rows)
    assert summarize(load_trials(tables["major"])).by == "action"
    both = load_trials([tables["grid"], tables["major"]])
    with pytest.raises(ReplayError, match="several strategies"):
        summarize(both)
    assert summarize(both, by="action").by == "action"


def test_ablate_takes_the_cli_strings(tables: dict[str, Path], tmp_path: Path) -> None:
    ts = load_trials(tables["major"])
    from_strings = ablate(ts, alpha="0.05,0.1", reward=["r_drop=-500,-1000"])
    grid = AblationGrid(alpha=(0.05, 0.1), reward={"r_drop": (-500.0, -1000.0)})
    assert from_strings.equals(ablate(tables["major"], grid))
    out = tmp_path / "ab.parquet"
    args = ["ablate", str(tables["major"]), "--alpha", "0.05,0.1", "--reward", "r_drop=-500,-1000"]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert pl.read_parquet(out).equals(from_strings)
    # one grammar: the same malformed string, the same message from both
    with pytest.raises(ReplayError) as api_err:
        ablate(ts, reward=["r_drop"])
    cli = runner.invoke(
        app,
        [
            "ablate",
            str(tables["major"]),
            "--reward",
            "r_drop",
            "--out",
            str(tmp_path / "x.parquet"),
        ],
    )
    assert isinstance(cli.exception, ReplayError)
    assert str(cli.exception) == str(api_err.value)
    assert "NAME=VALUE" in str(api_err.value)


def test_ablate_sweeps_stability_strings_from_a_trial_set(session_dir: Path) -> None:
    frame = ablate(load_trials(session_dir), stability=["sor_k=8,16"])
    assert sorted(frame["sor_k"].to_list()) == [8, 16]
    assert frame["stability_config"].to_list() == [0, 1]


# CoM: millimetres, the frame, the truth, plain words -----------------------------------------

_UNITLESS = re.compile(r"[+-]\d+\.\d+(?! mm| to |, |\))")


def _com_lines(*paths: Path) -> list[str]:
    result = runner.invoke(app, ["com", *map(str, paths), "--n-boot", "100"])
    assert result.exit_code == 0, result.output
    return result.stdout.strip().splitlines()


def test_com_speaks_mm_states_its_frame_and_the_truth() -> None:
    (line,) = _com_lines(FIXTURES / "major_axis_handle_b_right")
    assert "CoM along the major axis at +" in line
    assert "along the object's major axis" in line
    assert "from the candidates' reference point at x = +0.0 mm of the object frame" in line
    assert "true CoM (the twin's ground truth): +51.0 mm" in line
    assert not re.search(r"\d m\b", line) and _UNITLESS.findall(line) == [], line


def test_com_says_why_in_plain_words_and_what_is_known() -> None:
    (line,) = _com_lines(FIXTURES / "major_axis_bar_a_right")
    assert "not located" in line and "say nothing of the arm" not in line
    assert "touched the table" in line
    assert "reference point at x = +29.1 mm of the object frame" in line
    assert "above -104.1 mm" in line and "True CoM (the twin's ground truth): +13.7 mm" in line
    assert not re.search(r"\d m\b", line) and _UNITLESS.findall(line) == [], line


def test_com_of_a_table_without_records_says_what_it_does_not_know(
    tables: dict[str, Path],
) -> None:
    (grid, major) = _com_lines(tables["grid"], tables["major"])
    assert "CoM (x, y) at (" in grid and "mm of the object frame" in grid
    assert "not recorded here" in major and "true CoM is not known" in major
    for line in (grid, major):
        assert not re.search(r"\d m\b", line) and _UNITLESS.findall(line) == [], line
