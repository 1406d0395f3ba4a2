"""Per-action statistics: t-intervals, Wilson intervals, the tie-aware rule, invalid actions."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
from scipy import stats as sps

from comgrasp.analysis.statistics.stats import (
    GroupStats,
    indistinguishable_from,
    mean_ci,
    select_best,
    summarize_table,
    wilson_interval,
)
from comgrasp.analysis.synthetic import synthetic_trials
from comgrasp.dataset.schema import validate
from comgrasp.errors import ReplayError


def test_mean_ci_matches_scipy_t() -> None:
    x = np.array([1.0, 2.5, 0.5, 4.0, 3.0, 2.0])
    m = mean_ci(x)
    assert m.n == 6
    assert m.mean == pytest.approx(x.mean())
    assert m.var == pytest.approx(x.var(ddof=1))
    assert m.se == pytest.approx(x.std(ddof=1) / math.sqrt(6))
    lo, hi = sps.t.interval(0.95, 5, loc=x.mean(), scale=sps.sem(x))
    assert m.ci95 == pytest.approx((lo, hi))


def test_mean_ci_small_n_and_nan() -> None:
    assert mean_ci([1.0, 2.0]).ci95 is None
    assert mean_ci([1.0, 2.0]).se is not None
    one = mean_ci([3.0, math.nan])
    assert (one.n, one.mean, one.var, one.ci95) == (1, 3.0, None, None)
    assert mean_ci([]).mean is None
    assert mean_ci([1.0, 2.0, 4.0]).ci95 is not None


def test_t_interval_coverage_on_simulated_data() -> None:
    rng = np.random.default_rng(20)
    samples = rng.normal(3.0, 2.0, size=(2000, 6))
    hits = 0
    for s in samples:
        ci = mean_ci(s).ci95
        assert ci is not None
        hits += ci[0] <= 3.0 <= ci[1]
    assert 0.93 <= hits / 2000 <= 0.97


def test_wilson_known_values() -> None:
    lo, hi = wilson_interval(8, 10)
    assert (lo, hi) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    lo, hi = wilson_interval(0, 5)
    assert lo == 0.0 and hi == pytest.approx(0.4345, abs=1e-4)
    assert wilson_interval(5, 5)[1] == 1.0
    # where the formula leaves rounding (5.6e-17 at 0 of 3), the exact ends
    assert wilson_interval(0, 3)[0] == 0.0 and wilson_interval(3, 3)[1] == 1.0
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(3, 2)


def _row(
    key: int, rate: float, reward: float, dz: float, dpitch: float, valid: bool = True, n: int = 5
) -> GroupStats:
    s = round(rate * n)
    return GroupStats(
        key=key,
        n=n,
        valid=valid,
        invalid_reason="" if valid else "ik",
        successes=s,
        success_rate=rate,
        success_wilson95=wilson_interval(s, n),
        reward=mean_ci([reward] * n),
        dz=mean_ci([dz] * n),
        dpitch=mean_ci([dpitch] * n),
    )


def test_tie_aware_rule() -> None:
    # success rate first
    assert select_best([_row(0, 0.6, 500, 0, 0), _row(1, 0.8, 10, 0.01, 9)]) == 1
    # then mean reward
    assert select_best([_row(0, 1.0, 100, 0, 0), _row(1, 1.0, 120, 0.01, 9)]) == 1
    # then -|mean dz|: a negative dz of small magnitude wins over a larger positive one
    assert select_best([_row(0, 1.0, 120, 0.0004, 0), _row(1, 1.0, 120, -0.0001, 9)]) == 1
    # then -mean dpitch
    assert select_best([_row(0, 1.0, 120, 0.0001, 0.2), _row(1, 1.0, 120, -0.0001, 0.1)]) == 1
    # full tie: lowest key
    assert select_best([_row(3, 1.0, 120, 0.0, 0.1), _row(2, 1.0, 120, 0.0, 0.1)]) == 2
    # invalid actions never win
    assert select_best([_row(0, 1.0, 120, 0, 0, valid=False), _row(1, 0.2, -50, 0, 0)]) == 1
    assert select_best([_row(0, 1.0, 120, 0, 0, valid=False)]) is None


def test_indistinguishable_set() -> None:
    rows = [_row(0, 1.0, 120, 0, 0), _row(1, 0.8, 120, 0, 0), _row(2, 0.0, -900, 0, 0)]
    assert select_best(rows) == 0
    assert indistinguishable_from(rows, 0) == (1,)


def test_summary_like_table_5_1_with_candidates() -> None:
    """Actions 0..2 executed (0 unstable, 1 and 2 stable), 3 and 4 invalid: a* = 1."""
    rows = []
    theta = {0: 76.5, 1: 0.1, 2: 0.0467}
    for t in range(15):
        a = t % 3
        rows.append(
            {
                "trial": t,
                "action": a,
                "state_key": "obj|yaw=0|off=0",
                "is_valid": True,
                "theta_deg": theta[a],
                "z_m": 0.02 if a == 0 else 0.000045,
                "delta_theta_deg": theta[a],
                "delta_z_m": 0.02 if a == 0 else 0.000045 + (1e-6 if a == 2 else 0.0),
                "regime": "unstable" if a == 0 else "stable",
                "reward": -3515.0 if a == 0 else 120.0,
            }
        )
    rows.append({**rows[0], "trial": 15, "status": "aborted", "regime": "stable"})
    rows.append({**rows[1], "trial": 16, "phase": "validate"})
    df = validate(pl.DataFrame(rows, infer_schema_length=None), source="t.csv")
    cands = pl.DataFrame(
        {
            "action": [0, 1, 2, 3, 4],
            "is_valid": [True, True, True, False, False],
            "invalid_reason": ["", "", "", "collision", "ik"],
        }
    )
    s = summarize_table(df, by="action", phase="train", candidates=cands)
    assert [r.key for r in s.rows] == [0, 1, 2, 3, 4]
    by = {r.key: r for r in s.rows}
    assert by[0].n == 5 and by[0].success_rate == 0.0  # the aborted trial does not count
    assert by[3].valid is False and by[3].n == 0 and by[3].invalid_reason == "collision"
    assert by[4].invalid_reason == "ik" and by[4].success_rate is None
    assert s.best == 1  # 1 and 2 tie on success and reward; 1 has the smaller |dz|
    assert s.indistinguishable == (2,)
    v = summarize_table(df, by="action", phase="validate")
    assert [(r.key, r.n) for r in v.rows] == [(1, 1)]
    js = s.to_json()
    assert js["best"] == 1 and js["rows"][3]["valid"] is False
    assert js["rows"][1]["reward_ci95"] == [120.0, 120.0]


def test_grid_summary_and_errors() -> None:
    df = synthetic_trials(
        np.random.default_rng(2), n_trials=36, strategy="grid", invalid_cells=((0, 1),)
    )
    s = summarize_table(df, by="cell")
    by = {r.key: r for r in s.rows}
    assert by[(0, 1)].valid is False and by[(0, 1)].reward.mean == -5000.0
    assert s.best is not None and s.best != (0, 1)
    assert s.to_json()["best"] == list(s.best)  # type: ignore[arg-type]
    with pytest.raises(ReplayError, match="cell_i"):
        summarize_table(synthetic_trials(np.random.default_rng(2)), by="cell")


def test_an_outcome_not_logged_is_recomputed_under_the_sessions_own_constants() -> None:
    """A table without regime/reward (a lab's CSV of metrics only) is scored with the reward
    constants its session recorded, not the seed's: a stricter stability threshold in the
    config means fewer successes."""
    from comgrasp.analysis.pipeline import summarize
    from comgrasp.dataset.trialset import TrialSet

    df = synthetic_trials(np.random.default_rng(5), n_trials=40)
    bare = df.with_columns(
        pl.lit(None, pl.String).alias("regime"), pl.lit(None, pl.Float64).alias("reward")
    )
    name = str(df["session"][0])
    seed_rule = summarize(TrialSet(bare, configs={name: {}}))
    strict = summarize(TrialSet(bare, configs={name: {"reward": {"theta_stab_deg": 0.01}}}))
    assert sum(r.successes for r in strict.rows) < sum(r.successes for r in seed_rule.rows)
    logged = summarize(TrialSet(df, configs={name: {"reward": {"theta_stab_deg": 0.01}}}))
    assert [r.successes for r in logged.rows] == [
        r.successes for r in summarize(TrialSet(df)).rows
    ]  # a logged outcome is the session's own: never re-scored
