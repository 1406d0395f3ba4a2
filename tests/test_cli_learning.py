"""CLI: summary, replay learning, ablate and com on synthetic parquet/csv trial tables."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp.analysis.synthetic import synthetic_trials
from comgrasp.cli import app
from comgrasp.errors import ImportDataError, ReplayError
from factories import action_record, outcome_record

runner = CliRunner()


@pytest.fixture(scope="module")
def tables(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("tables")
    major = synthetic_trials(
        np.random.default_rng(1),
        n_trials=30,
        n_validate=3,
        valid_actions=(0, 1, 2, 3),
        session="bar_run",
    )
    grid = synthetic_trials(
        np.random.default_rng(2),
        n_trials=48,
        strategy="grid",
        invalid_cells=((0, 1),),
        session="tee_run",
    )
    paths = {"major": d / "major.parquet", "grid": d / "grid.csv"}
    major.write_parquet(paths["major"])
    grid.write_csv(paths["grid"])
    return paths


def _json(args: list[str]) -> Any:
    result = runner.invoke(app, args)
    assert result.exit_code == 0, (result.output, result.exception)
    return json.loads(result.stdout)


def test_summary_json_by_action(tables: dict[str, Path]) -> None:
    out = _json(["summary", str(tables["major"]), "--by", "action", "--json"])
    rows = out["rows"]
    assert isinstance(rows, list) and [r["key"] for r in rows] == [0, 1, 2, 3]
    assert out["best"] in (2, 3)  # the CoM (0.01 m) lies between offsets 0 and 0.02 m
    first = rows[0]
    for key in (
        "n",
        "valid",
        "success_rate",
        "success_wilson95",
        "reward_mean",
        "reward_se",
        "reward_ci95",
        "dz_mean",
        "dz_se",
        "dz_ci95",
        "dpitch_mean",
        "dpitch_se",
        "dpitch_ci95",
    ):
        assert key in first
    assert sum(r["n"] for r in rows) == 30
    val = _json(["summary", str(tables["major"]), "--phase", "validate", "--json"])
    assert [r["n"] for r in val["rows"]] == [3]


def test_summary_by_cell_csv_and_table_output(tables: dict[str, Path]) -> None:
    out = _json(["summary", str(tables["grid"]), "--by", "cell", "--json"])
    keys = [r["key"] for r in out["rows"]]
    assert [0, 1] in keys and isinstance(out["best"], list)
    invalid = next(r for r in out["rows"] if r["key"] == [0, 1])
    assert invalid["valid"] is False
    text = runner.invoke(app, ["summary", str(tables["grid"]), "--by", "cell"])
    assert text.exit_code == 0 and "a* =" in text.stdout and "invalid" in text.stdout


def test_replay_learning_reproduces_log_and_overrides(
    tables: dict[str, Path], tmp_path: Path
) -> None:
    out_file = tmp_path / "history.parquet"
    out = _json(["replay", "learning", str(tables["major"]), "--json", "--out", str(out_file)])
    (session,) = out["sessions"]
    assert session["max_abs_diff_logged_q"] == 0.0
    assert out["best"] == session["best"]
    q_rows = out["q_table"]
    assert isinstance(q_rows, list) and {"state", "action", "q", "visits"} <= set(q_rows[0])
    hist = pl.read_parquet(out_file)
    assert hist.height == 33 and (hist["q_after"] == hist["logged_q_after"]).all()
    changed = _json(
        [
            "replay",
            "learning",
            str(tables["major"]),
            "--json",
            "--alpha",
            "0.5",
            "--reward",
            "r_drop=-2000",
        ]
    )
    assert changed["sessions"][0]["max_abs_diff_logged_q"] > 0
    assert changed["sessions"][0]["alpha"] == 0.5


def test_ablate_writes_parquet(tables: dict[str, Path], tmp_path: Path) -> None:
    out_file = tmp_path / "ablation.parquet"
    result = runner.invoke(
        app,
        [
            "ablate",
            str(tables["major"]),
            str(tables["grid"]),
            "--alpha",
            "0.01,0.05,0.1",
            "--gamma",
            "0,0.5,0.95",
            "--reward",
            "r_drop=-500,-1000,-2000",
            "--out",
            str(out_file),
        ],
    )
    assert result.exit_code == 0, (result.output, result.exception)
    frame = pl.read_parquet(out_file)
    assert frame.height == 2 * 27
    assert set(frame["session"].unique()) == {"bar_run", "tee_run"}
    assert {"best_action", "best_cell_i", "kendall_tau", "differs", "best_q"} <= set(frame.columns)


def test_com_json(tmp_path: Path) -> None:
    # pitches from the friction-limited pivot the estimate models (docs/learning.md)
    major = synthetic_trials(
        np.random.default_rng(1), n_trials=30, session="bar_run", dead_zone_m=0.025
    )
    grid = synthetic_trials(
        np.random.default_rng(7),
        n_trials=48,
        strategy="grid",
        com_m=(0.012, -0.008),
        session="tee_run",
        dead_zone_m=0.015,
        noise_deg=0.3,
    )
    tables = {"major": tmp_path / "major.parquet", "grid": tmp_path / "grid.csv"}
    major.write_parquet(tables["major"])
    grid.write_csv(tables["grid"])
    out = _json(["com", str(tables["major"]), str(tables["grid"]), "--json", "--n-boot", "200"])
    by = {s["session"]: s for s in out["sessions"]}
    assert by["bar_run"]["kind"] == "axis" and by["bar_run"]["identifiable"]
    assert by["tee_run"]["kind"] == "grid" and by["tee_run"]["identifiable"]
    text = runner.invoke(app, ["com", str(tables["major"])])
    assert text.exit_code == 0 and "CoM along the major axis" in text.stdout
    same = runner.invoke(app, ["com", str(tables["major"]), "--held-rule", "evidence"])
    assert same.exit_code == 0 and "CoM along the major axis" in same.stdout
    bad = runner.invoke(app, ["com", str(tables["major"]), "--held-rule", "loose"])
    assert isinstance(bad.exception, ReplayError) and "--held-rule" in str(bad.exception)


def test_bad_inputs_are_typed_errors(tables: dict[str, Path], tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    pl.read_parquet(tables["major"]).drop("theta_deg").write_csv(bad)
    result = runner.invoke(app, ["summary", str(bad)])
    assert isinstance(result.exception, ImportDataError)
    assert "bad.csv" in str(result.exception) and "theta_deg" in str(result.exception)
    wrong = tmp_path / "wrong.csv"
    pl.read_parquet(tables["major"]).with_columns(pl.lit("x").alias("z_m")).write_csv(wrong)
    result = runner.invoke(app, ["summary", str(wrong)])
    assert isinstance(result.exception, ImportDataError) and "z_m" in str(result.exception)
    result = runner.invoke(
        app, ["replay", "learning", str(tables["major"]), "--reward", "r_dorp=1"]
    )
    assert isinstance(result.exception, ReplayError) and "r_dorp" in str(result.exception)
    result = runner.invoke(
        app,
        ["ablate", str(tables["major"]), "--alpha", "0,x", "--out", str(tmp_path / "o.parquet")],
    )
    assert isinstance(result.exception, ReplayError)
    result = runner.invoke(app, ["summary", str(tmp_path / "missing.parquet")])
    assert isinstance(result.exception, ImportDataError)


def _record_session(path: Path) -> Path:
    """A small major-axis session through the recorder: candidate 4 invalid, Q from QTable."""
    from comgrasp import wellknown as wk
    from comgrasp.analysis.learning.qlearning import QTable
    from comgrasp.dataset.reward import compute_reward
    from comgrasp.recorder import SessionRecorder
    from comgrasp.records import GraspCandidate, Pose

    offsets = (-0.04, -0.02, 0.0, 0.02, 0.04)
    cands = [
        GraspCandidate(
            index=i,
            safe=Pose((0.3, 0.0, 0.2)),
            grasp=Pose((0.3, 0.0, 0.1)),
            yaw_rad=0.0,
            is_valid=i != 4,
            invalid_reason="" if i != 4 else "collision",
            offset_m=offsets[i],
        )
        for i in range(5)
    ]
    state = "bar_a|yaw=0|off=0"
    table = QTable()
    rng = np.random.default_rng(3)
    with SessionRecorder(
        path,
        config={
            "seed": 1,
            "object_id": "bar_a",
            "strategy": wk.STRATEGY_MAJOR_AXIS,
            "qlearning": {"alpha": 0.05, "gamma": 0.95, "q_init": 0.0, "bootstrap": "same_state"},
        },
        # not a twin session: no d0 prior, the two offsets that turned give (c, d0)
        object_info={"object_id": "bar_a", "com_m": [0.01, 0.0, 0.02], "mass_kg": 0.1672},
        session_info={"created_ns": 1},
    ) as rec:
        rec.begin_episode(0, stamp_ns=1)
        rec.log_candidates(cands, object_id="bar_a", strategy=wk.STRATEGY_MAJOR_AXIS, stamp_ns=1)
        for t in range(16):
            stamp = (t + 1) * 1_000_000_000
            a = t % 4
            idx = rec.begin_trial(episode=0, stamp_ns=stamp)
            rec.log_action(action_record(0, idx, a, state_key=state), stamp_ns=stamp + 1)
            arm = 0.01 - offsets[a]  # the friction-limited pivot, d0 = 9 mm
            turn = math.degrees(math.acos(min(1.0, 0.009 / abs(arm))))
            pitch = math.copysign(turn, arm) + float(rng.normal(0, 0.5))
            dz = abs(pitch) * 1e-4
            reward, regime = compute_reward(abs(pitch), dz, n_lift=4000)
            before, after = table.update(state, a, reward)
            rec.log_outcome(
                outcome_record(
                    0,
                    idx,
                    a,
                    delta_theta_deg=pitch,
                    delta_z_m=dz,
                    z_m=dz,
                    n_lift=4000,
                    regime=regime,
                    reward=reward,
                    q_before=before,
                    q_after=after,
                ),
                stamp_ns=stamp + 2,
            )
            rec.end_trial(stamp_ns=stamp + 3)
        rec.begin_trial(episode=0, stamp_ns=100_000_000_000)
        rec.end_trial(stamp_ns=100_000_000_001, aborted=True, detail="operator stop")
    return path


def test_session_directory_paths(tmp_path: Path) -> None:
    session = _record_session(tmp_path / "bar_session")
    out = _json(["summary", str(session), "--json"])
    by = {r["key"]: r for r in out["rows"]}
    assert sorted(by) == [0, 1, 2, 3, 4]
    assert by[4]["valid"] is False and by[4]["n"] == 0
    assert out["best"] in (2, 3)
    assert sum(r["n"] for r in by.values()) == 16  # the aborted 17th trial does not count
    rep = _json(["replay", "learning", str(session), "--json"])
    assert rep["sessions"][0]["max_abs_diff_logged_q"] == 0.0
    com = _json(["com", str(session), "--json", "--n-boot", "200"])
    est = com["sessions"][0]
    assert est["identifiable"] and est["truth_m"] == pytest.approx(0.01)
    assert abs(est["error_m"]) < 0.003


def test_replay_learning_re_runs_the_identify_policy_of_a_session(tmp_path: Path) -> None:
    """A session recorded with ``--policy identify`` has its choices re-made from its logged
    outcomes (a table of it holds no candidate offsets: nothing to re-run there)."""
    session = tmp_path / "s"
    record = ["record", "--out", str(session), "--policy", "identify", "--trials", "3"]
    made = runner.invoke(app, [*record, "--validate", "0", "--compression", "lz4"])
    assert made.exit_code == 0, made.output
    result = runner.invoke(app, ["replay", "learning", str(session)])
    assert result.exit_code == 0, result.output
    assert "policy identify re-run on the logged outcomes: 3 of 3 training choices re-made" in (
        result.output
    )
    table = tmp_path / "t.parquet"
    assert runner.invoke(app, ["trials", str(session), "--out", str(table)]).exit_code == 0
    again = runner.invoke(app, ["replay", "learning", str(table)])
    assert again.exit_code == 0 and "policy identify" not in again.output
