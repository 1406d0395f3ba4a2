"""Accuracy of the stability measurement against the twin's truth (``comgrasp.sim.accuracy``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp.cli import app
from comgrasp.sim.accuracy import TABLE_COLUMNS, accuracy_table, study_sessions, trial_errors
from comgrasp.sim.cell import true_delta_z_m


def _tables() -> tuple[pl.DataFrame, pl.DataFrame]:
    trials = pl.DataFrame(
        {
            "session": ["s"] * 5,
            "trial": [0, 1, 2, 3, 4],
            "object_id": ["bar", "bar", "bar", "ell", "ell"],
            "is_valid": [True, True, True, True, False],
            "pitch_true_deg": [1.0, -20.0, 30.0, 35.0, math.nan],  # turn phi about tcp y
            "dz_true_m": [0.001, 0.002, -0.003, 0.0, math.nan],
        }
    )
    measured = pl.DataFrame(
        {
            "session": ["s"] * 5,
            "trial": [0, 1, 2, 3, 4],
            "delta_theta_deg": [-1.1, 20.5, math.nan, 53.0, math.nan],  # reads -phi
            "delta_z_m": [0.0012, 0.0015, math.nan, 0.03, math.nan],
            "n_lift": [9000, 5000, 4000, 2500, 0],
            "flag": ["", "", "inconsistent_face", "", "not_executed"],
        }
    )
    return trials, measured


def test_errors_compare_with_minus_the_physics_turn() -> None:
    errors = trial_errors(*_tables())
    assert errors.height == 4  # the invalid, unexecuted trial has no truth
    by_trial = {r["trial"]: r for r in errors.iter_rows(named=True)}
    assert by_trial[0]["dtheta_err_deg"] == pytest.approx(0.1)
    assert by_trial[0]["dz_err_mm"] == pytest.approx(0.2)
    assert by_trial[0]["stable_true"] and not by_trial[1]["stable_true"]
    assert math.isnan(by_trial[2]["dtheta_err_deg"]) and not by_trial[2]["is_measured"]


def test_table_counts_flags_and_wrong_faces_per_object() -> None:
    table = accuracy_table(trial_errors(*_tables()))
    assert table.columns == list(TABLE_COLUMNS)
    rows = {r["object_id"]: r for r in table.iter_rows(named=True)}
    assert set(rows) == {"bar", "ell", "all"}
    assert (rows["bar"]["trials"], rows["bar"]["measured"], rows["bar"]["flagged"]) == (3, 2, 1)
    assert rows["ell"]["wrong_face"] == 1 and rows["bar"]["wrong_face"] == 0  # 53 vs -35: 88 deg
    assert rows["all"]["wrong_face"] == 1 and rows["all"]["stable"] == 1
    assert rows["bar"]["median_dtheta_err_stable_deg"] == pytest.approx(0.1)


def test_missing_truth_is_an_error_not_a_zero() -> None:
    trials, measured = _tables()
    with pytest.raises(ValueError, match="dz_true_m"):
        trial_errors(trials.drop("dz_true_m"), measured)


def test_true_dz_is_the_seed_formula_on_the_true_motion() -> None:
    """dz = -(R_y(dtheta) slip) . z with dtheta = -phi: a pure slip s along tcp z reads -s, a
    turn alone reads 0, and a slip along x shows up in z once the object is turned."""
    assert true_delta_z_m(0.0, np.array([0.0, 0.0, 0.004])) == pytest.approx(-0.004)
    assert true_delta_z_m(20.0, np.zeros(3)) == pytest.approx(0.0)
    assert true_delta_z_m(90.0, np.array([0.004, 0.0, 0.0])) == pytest.approx(-0.004)


def test_a_directory_without_a_session_is_not_recorded_over(tmp_path: Path) -> None:
    (tmp_path / "bar_a_center_major-axis_s1").mkdir()
    with pytest.raises(FileExistsError, match="holds no session"):
        study_sessions(tmp_path, objects=(("bar_a_center", "major-axis"),), seeds=(1,))
    assert study_sessions(tmp_path, objects=(("x", "grid"),), seeds=(1,), record=False) == []


@pytest.mark.slow
def test_sim_accuracy_prints_the_per_object_table(tmp_path: Path) -> None:
    from comgrasp.sim.cell import TwinConfig, run_twin_session

    config = TwinConfig(object_id="bar_a_center", trials=3, validate=0, seed=1)
    session = run_twin_session(config, tmp_path / "bar")
    runner = CliRunner()
    result = runner.invoke(app, ["sim", "accuracy", str(session.path)], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "estimator seed" in result.output and "estimator consistent" in result.output
    lines = [line.split() for line in result.output.splitlines()]
    row = next(line for line in lines if line and line[0] == "bar_a_center")
    assert row[1] == "3" and row[-1] == "0"  # three trials, no wrong face
    empty = runner.invoke(app, ["sim", "accuracy"])
    assert empty.exit_code == 2 and "give sessions" in empty.output
