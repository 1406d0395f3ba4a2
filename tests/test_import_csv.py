"""Legacy CSV logs of the seed's stack: checked import, direct use, tidy export."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from collections.abc import Callable
from pathlib import Path

import pandas as pd  # type: ignore[import-untyped]
import polars as pl
import pytest
from polars.testing import assert_frame_equal
from typer.testing import CliRunner

from comgrasp.dataset.legacy_files import read_qtable_csv
from comgrasp.dataset.legacy_log import TOPIC_LEGACY_ROW
from comgrasp.dataset.session import open_session
from comgrasp.dataset.trialset import load_trials
from comgrasp.cli import app
from comgrasp.errors import ImportDataError
from comgrasp.importers import import_legacy_csv, is_legacy_csv, read_legacy_csv
from same_bytes import assert_same_trees

DATA = Path(__file__).parent / "data" / "legacy"
MAJOR = DATA / "major_axis_episodes.csv"
GRID = DATA / "grid_episodes.csv"
QTABLE = DATA / "major_axis_qtable.csv"
runner = CliRunner()


def _rewrite(
    src: Path,
    dst: Path,
    *,
    bom: bool = False,
    crlf: bool = False,
    edit: Callable[[list[list[str]]], list[list[str]]] | None = None,
) -> Path:
    """Copy a CSV with a BOM, CRLF line ends, reordered columns or edited cells."""
    rows = list(csv.reader(src.read_text(encoding="utf-8").splitlines()))
    if edit is not None:
        rows = edit(rows)
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\r\n" if crlf else "\n").writerows(rows)
    dst.write_bytes((b"\xef\xbb\xbf" if bom else b"") + buf.getvalue().encode())
    return dst


def _set(rows: list[list[str]], line: int, column: str, value: str) -> list[list[str]]:
    rows[line - 1][rows[0].index(column)] = value
    return rows


def _compare(a: pl.DataFrame, b: pl.DataFrame) -> None:
    cols = [c for c in a.columns if c not in ("session", "file")]
    assert_frame_equal(a.select(cols), b.select(cols))


def test_layouts_are_detected() -> None:
    assert is_legacy_csv(MAJOR) and is_legacy_csv(GRID)
    assert not is_legacy_csv(QTABLE)
    assert read_legacy_csv(MAJOR).strategy == "major-axis"
    assert read_legacy_csv(GRID).strategy == "grid"


def test_import_writes_one_trial_per_row_with_config_and_qtable(tmp_path: Path) -> None:
    out = tmp_path / "s"
    result = import_legacy_csv(MAJOR, out, qtable=QTABLE)
    assert (result.trials, result.episodes) == (10, 1)
    session = open_session(out)
    trials = session.trials
    assert trials.height == 10 and trials["file"].to_list()[0] == "trial_000000.mcap"
    assert session.config["source"] == "legacy-csv"
    assert session.config["input"]["sha256"] == hashlib.sha256(MAJOR.read_bytes()).hexdigest()
    assert session.config["reward"]["r_drop"] == -1000.0
    assert set(session.attachments) == {"legacy/qtable.csv", "legacy/qtable.json"}
    # the table's Q goes to the last visit of each (state, action)
    q = dict(zip(trials["trial"].to_list(), trials["q_after"].to_list(), strict=True))
    assert (q[6], q[8], q[9]) == (-420.5, 27.1, 29.6)
    assert all(math.isnan(q[t]) for t in (0, 1, 2, 3, 4, 5, 7))
    row = trials.row(0, named=True)
    assert row["state_key"] == "bar_a|yaw=0|off=0" and row["grasp_offset"] == -0.04
    assert row["theta_deg"] == pytest.approx(76.551) and row["z_m"] == pytest.approx(0.023256)
    assert row["reward"] == pytest.approx(-3546.2012) and row["regime"] == "unstable"
    assert trials.filter(pl.col("trial") == 6)["regime"].item() == "drop"  # NaN metrics
    # each row verbatim, extra columns included
    (_, _, msg), *_ = list(session.messages(0, [TOPIC_LEGACY_ROW]))
    raw = json.loads(msg.data)  # type: ignore[attr-defined]
    assert raw["operator"] == "ana" and raw["line"] == 2
    assert trials["operator"].to_list()[0] == "ana"  # extra columns stay columns


@pytest.mark.parametrize("source", [MAJOR, GRID], ids=["major-axis", "grid"])
def test_direct_use_equals_the_imported_session(source: Path, tmp_path: Path) -> None:
    import_legacy_csv(source, tmp_path / "s")
    imported = load_trials([tmp_path / "s"])
    direct = load_trials([source])
    _compare(imported.trials, direct.trials.select(imported.trials.columns))
    assert imported.candidates is not None and direct.candidates is not None
    assert_frame_equal(
        imported.candidates.drop("session"), direct.candidates.drop("session"), check_dtypes=False
    )


def test_grid_rows_keep_cells_invalid_rows_and_extras() -> None:
    trials = load_trials([GRID]).trials
    assert trials["state_key"][0] == "tee|yaw=45|off=0|i=0|j=0|nx=4|ny=3"
    assert trials["is_valid"].to_list() == [True, False, False, True, True, True, True]
    assert trials["phase"].to_list()[-1] == "validate"
    invalid = trials.filter(~pl.col("is_valid"))
    assert invalid["regime"].to_list() == ["invalid", "invalid"]
    assert invalid["reward"].is_nan().to_list() == [True, False]  # empty reward kept empty
    assert trials["legacy_action"].to_list() == ["0", "1", "2", "3", "3", "3", "3"]
    assert load_trials([MAJOR]).trials["operator"].to_list()[-1] == "ben"


def test_bom_crlf_and_column_order_do_not_matter(tmp_path: Path) -> None:
    def shuffle(rows: list[list[str]]) -> list[list[str]]:
        order = list(reversed(range(len(rows[0]))))
        return [[r[i] for i in order] for r in rows]

    variant = _rewrite(
        MAJOR, tmp_path / "major_axis_episodes.csv", bom=True, crlf=True, edit=shuffle
    )
    assert variant.read_bytes().startswith(b"\xef\xbb\xbf") and b"\r\n" in variant.read_bytes()
    _compare(load_trials([MAJOR]).trials, load_trials([variant]).trials)


@pytest.mark.parametrize(
    ("line", "column", "value", "reason"),
    [
        (3, "delta_z", "abc", "not a number"),
        (4, "delta_pitch", "181", "beyond 180"),
        (2, "episode", "-1", "impossible value"),
        (5, "action", "7", "impossible value"),
        (6, "success", "maybe", "0/1 flag"),
        (2, "pose_qw", "0", "zero norm"),
        (7, "delta_z", "", "empty value"),
    ],
)
def test_bad_values_name_file_line_column_and_write_nothing(
    tmp_path: Path, line: int, column: str, value: str, reason: str
) -> None:
    bad = _rewrite(MAJOR, tmp_path / "bad.csv", edit=lambda r: _set(r, line, column, value))
    out = tmp_path / "s"
    with pytest.raises(ImportDataError, match=reason) as err:
        import_legacy_csv(bad, out)
    assert (err.value.path, err.value.line, err.value.column) == (bad, line, column)
    assert str(bad) in str(err.value) and f"line {line}" in str(err.value)
    assert not out.exists()


def test_grid_impossible_cells_and_negative_sizes(tmp_path: Path) -> None:
    for column, value, reason in (("nx", "-4", ">= 1"), ("cell_i", "4", "nx = 4")):
        bad = _rewrite(GRID, tmp_path / "g.csv", edit=lambda r: _set(r, 3, column, value))  # noqa: B023
        with pytest.raises(ImportDataError, match=reason) as err:
            read_legacy_csv(bad)
        assert (err.value.line, err.value.column) == (3, column)


def test_missing_required_column_is_named(tmp_path: Path) -> None:
    def drop(rows: list[list[str]]) -> list[list[str]]:
        k = rows[0].index("reward")
        return [r[:k] + r[k + 1 :] for r in rows]

    bad = _rewrite(MAJOR, tmp_path / "m.csv", edit=drop)
    with pytest.raises(ImportDataError) as err:
        read_legacy_csv(bad)
    assert err.value.column == "reward" and "missing required column" in str(err.value)
    with pytest.raises(ImportDataError, match="cell_i"):
        read_legacy_csv(MAJOR, strategy="grid")


def test_qtable_layouts(tmp_path: Path) -> None:
    one = tmp_path / "q1.csv"
    one.write_text("bar_a|yaw=0|off=0,1,2,3,4,5\n")
    assert read_qtable_csv(one)[0] == {"bar_a|yaw=0|off=0": (1.0, 2.0, 3.0, 4.0, 5.0)}
    grid = tmp_path / "q7.csv"
    grid.write_text("tee,45,0,2,1,4,3,1,0,0,0,0\ntee,45,0,2,1,4,3,9,0,0,0,0\n")  # appended rows
    assert read_qtable_csv(grid)[0] == {"tee|yaw=45|off=0|i=2|j=1|nx=4|ny=3": (9.0, 0, 0, 0, 0)}
    bad = tmp_path / "qb.csv"
    bad.write_text("state,Q0,Q1,Q2,Q3,Q4\ns,1,2,x,4,5\n")
    with pytest.raises(ImportDataError) as err:
        read_qtable_csv(bad)
    assert (err.value.line, err.value.column) == (2, "Q2")


def test_cli_import_summary_learning_and_stability_replay(tmp_path: Path) -> None:
    out = tmp_path / "s"
    args = ["import", "csv", str(MAJOR), "--qtable", str(QTABLE), "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "10 trials in 1 episode from" in result.output
    summary = runner.invoke(app, ["summary", str(MAJOR), "--json"])
    assert summary.exit_code == 0, summary.output
    data = json.loads(summary.output)
    assert data["best"] == 2 and data["audit_flagged"] == 1
    rows = {r["key"]: r for r in data["rows"]}
    assert rows[1]["success_rate"] == 1.0 and rows[0]["success_rate"] == 0.0
    learning = runner.invoke(app, ["replay", "learning", str(out), "--json"])
    assert learning.exit_code == 0, learning.output
    assert json.loads(learning.output)["sessions"][0]["trials"] == 10
    stab = runner.invoke(app, ["replay", "stability", str(out), "--out", str(tmp_path / "r.csv")])
    assert stab.exit_code == 0, stab.output
    replay = pl.read_csv(tmp_path / "r.csv")
    assert replay["flag"].to_list() == ["missing_cloud"] * 10


def test_cli_bad_csv_is_one_clear_line(tmp_path: Path) -> None:
    from comgrasp.cli import main

    bad = _rewrite(MAJOR, tmp_path / "bad.csv", edit=lambda r: _set(r, 4, "delta_pitch", "-200"))
    import sys

    argv = sys.argv
    sys.argv = ["comgrasp", "import", "csv", str(bad), "--out", str(tmp_path / "s")]
    try:
        with pytest.raises(SystemExit) as exit_info:
            main()
    finally:
        sys.argv = argv
    assert exit_info.value.code == 2
    assert not (tmp_path / "s").exists()


def test_tidy_export_has_units_and_loads_in_pandas_and_polars(tmp_path: Path) -> None:
    import_legacy_csv(GRID, tmp_path / "s")
    for suffix in (".parquet", ".csv"):
        out = tmp_path / f"trials{suffix}"
        args = ["trials", str(tmp_path / "s"), str(MAJOR), "--units", "--out", str(out)]
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        assert "17 trials from 2 sessions" in result.output
        frame = pl.read_parquet(out) if suffix == ".parquet" else pl.read_csv(out)
        assert "grasp_offset_m" in frame.columns and "grasp_offset" not in frame.columns
        for col in ("theta_deg", "z_m", "delta_theta_deg", "delta_z_m", "start_ns", "end_ns"):
            assert col in frame.columns
        if suffix == ".parquet":
            assert len(pd.read_parquet(out)) == 17
        # the export reads back as a trials table
        assert load_trials([out]).trials.height == 17


def test_import_is_deterministic(tmp_path: Path) -> None:
    a, b = tmp_path / "a" / "s", tmp_path / "b" / "s"
    for out in (a, b):
        import_legacy_csv(GRID, out)
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir()) and len(names) == 10  # + trials.jsonl, mark
    assert_same_trees(a, b)
