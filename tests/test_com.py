"""CoM estimates: axis zero crossing and 2-D grid fit, with identifiability checks."""

from __future__ import annotations

import math

import numpy as np
import polars as pl
import pytest
from scipy import stats as sps

from comgrasp.analysis.com import (
    com_from_trials,
    estimate_com_axis,
    estimate_com_grid,
    theil_sen_batch,
    truth_axis_offset,
)
from comgrasp.analysis.trial_tables import synthetic_trials


def _axis_data(c: float, k: float, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.tile([-0.04, -0.02, 0.0, 0.02, 0.04], n // 5)
    y = k * (c - x) + rng.normal(0, 1.0, x.size)
    return x, y


def test_axis_recovers_com_with_interval_and_error() -> None:
    x, y = _axis_data(0.013, 400.0, 30, 1)
    y[3] = math.nan  # a drop
    est = estimate_com_axis(x, y, rng=np.random.default_rng(0), truth_offset_m=0.013)
    assert est.identifiable and est.n == 29
    assert est.com_offset_m == pytest.approx(0.013, abs=0.002)
    assert est.ci_m is not None and est.ci_m[0] < 0.013 < est.ci_m[1]
    assert est.error_m == pytest.approx(est.com_offset_m - 0.013)  # type: ignore[operator]
    again = estimate_com_axis(x, y, rng=np.random.default_rng(0), truth_offset_m=0.013)
    assert again.ci_m == est.ci_m


def test_axis_outlier_robust() -> None:
    x, y = _axis_data(-0.01, 300.0, 25, 2)
    y[:3] = 90.0  # saturated / corrupted pitches
    est = estimate_com_axis(x, y, rng=np.random.default_rng(0))
    assert est.identifiable
    assert est.com_offset_m == pytest.approx(-0.01, abs=0.003)


def test_axis_not_identifiable_cases() -> None:
    rng = np.random.default_rng(3)
    x = np.tile([-0.04, -0.02, 0.0, 0.02, 0.04], 5)
    flat = estimate_com_axis(x, rng.normal(0, 1, 25), rng=rng)
    assert not flat.identifiable and "not significantly" in flat.reason
    assert flat.com_offset_m is None
    far = estimate_com_axis(x, 300.0 * (0.2 - x), rng=rng)
    assert not far.identifiable and "outside the sampled offsets" in far.reason
    assert far.crossing_m == pytest.approx(0.2)
    few = estimate_com_axis([0.0, 0.01], [1.0, 2.0], rng=rng)
    assert not few.identifiable and ">= 3" in few.reason
    with pytest.raises(TypeError, match="Generator"):
        estimate_com_axis(x, x, rng=None)  # type: ignore[arg-type]


def test_theil_sen_batch_matches_scipy() -> None:
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, (4, 12))
    y = 2.0 * x + rng.normal(0, 0.3, x.shape)
    slope, intercept = theil_sen_batch(x, y)
    for b in range(4):
        res = sps.theilslopes(y[b], x[b])
        assert slope[b] == pytest.approx(res.slope)
        assert intercept[b] == pytest.approx(res.intercept)


def test_grid_recovers_2d_com() -> None:
    df = synthetic_trials(
        np.random.default_rng(7), n_trials=48, strategy="grid", com_m=(0.012, -0.008), noise_deg=0.5
    )
    ((name, est),) = com_from_trials(
        df, objects={"synthetic": {"com_m": [0.012, -0.008, 0.02]}}, rng=np.random.default_rng(0)
    )
    assert name == "synthetic"
    d = est.to_json()
    assert d["kind"] == "grid" and d["identifiable"]
    cx, cy = d["com_xy_m"]
    assert cx == pytest.approx(0.012, abs=0.002) and cy == pytest.approx(-0.008, abs=0.002)
    assert d["ci_x_m"][0] < cx < d["ci_x_m"][1]
    assert d["error_xy_m"] == pytest.approx([cx - 0.012, cy + 0.008])


def test_grid_single_yaw_and_missing_columns() -> None:
    rng = np.random.default_rng(8)
    px, py = rng.uniform(-0.03, 0.03, 20), rng.uniform(-0.02, 0.02, 20)
    pitch = 400 * (0.01 - px)
    est = estimate_com_grid(px, py, np.zeros(20), pitch, rng=rng)
    assert not est.identifiable and "one gripper direction" in est.reason
    df = synthetic_trials(rng, n_trials=24, strategy="grid").drop("grasp_yaw_obj_rad")
    ((_, est2),) = com_from_trials(df, rng=rng)
    assert not est2.identifiable and "grasp_yaw_obj_rad" in est2.reason


def test_major_axis_table_and_truth_projection() -> None:
    df = synthetic_trials(np.random.default_rng(9), n_trials=30, com_m=(0.01, 0.0))
    ((_, est),) = com_from_trials(
        df, objects={"synthetic": {"com_m": [0.01, 0.002, 0.03]}}, rng=np.random.default_rng(1)
    )
    d = est.to_json()
    assert d["kind"] == "axis" and d["identifiable"] and d["truth_m"] == pytest.approx(0.01)
    assert abs(d["error_m"]) < 0.003
    assert truth_axis_offset({"com_axis_offset_m": 0.5}) == 0.5
    assert truth_axis_offset(
        {"com_m": [1.0, 1.0, 0.0], "major_axis": [0.0, 2.0, 0.0], "centroid_m": [0, 0.5, 0]}
    ) == pytest.approx(0.5)
    assert truth_axis_offset({}) is None


# The sign bracket, truth in the perceived frame, refusals ------------------------------------


def _dead_zone_pitch(
    c: float, x: np.ndarray, rng: np.random.Generator, *, zone: float = 0.025
) -> np.ndarray:
    """Friction holds within ``zone`` of the CoM; beyond, the pitch grows and saturates."""
    arm = x - c
    pitch = np.sign(arm) * np.minimum(45.0, 900.0 * np.maximum(0.0, np.abs(arm) - zone))
    return pitch + rng.normal(0.0, 0.5, x.size)


def test_sign_bracket_covers_the_com_where_the_line_is_biased() -> None:
    """A dead zone makes the crossing's bootstrap interval miss; the bracket does not."""
    covered, boot_covered, runs = 0, 0, 40
    offsets = np.array([-0.1, -0.05, 0.0, 0.05, 0.1])
    for seed in range(runs):
        rng = np.random.default_rng(seed)
        c = float(rng.uniform(-0.06, 0.06))
        x = np.repeat(offsets, 5) + rng.uniform(-0.002, 0.002, 25)  # re-placement error
        est = estimate_com_axis(x, _dead_zone_pitch(c, x, rng), rng=rng, n_boot=200)
        lo, hi = est.lower_bound_m, est.upper_bound_m
        covered += (lo is None or lo < c) and (hi is None or c < hi)
        boot = est.bootstrap_ci_m
        boot_covered += boot is not None and boot[0] < c < boot[1]
        if est.identifiable:
            assert est.ci_m == (lo, hi) and lo <= est.com_offset_m <= hi  # type: ignore[operator]
    assert covered / runs >= 0.9
    assert boot_covered < covered  # what the bracket is for


def test_one_sided_bound_where_every_grasp_lies_on_one_side() -> None:
    x = np.repeat([-0.1, -0.05, 0.0], 6)
    rng = np.random.default_rng(4)
    est = estimate_com_axis(x, _dead_zone_pitch(0.04, x, rng), rng=rng)
    assert not est.identifiable and est.com_offset_m is None
    assert est.bound == "lower" and est.lower_bound_m == pytest.approx(0.0, abs=0.003)
    assert est.upper_bound_m is None
    d = est.to_json()
    assert d["bound"] == "lower" and d["lower_bound_m"] == est.lower_bound_m


def test_truth_follows_the_frame_the_candidates_were_placed_in() -> None:
    """A pose perceived turned by 180 degrees flips the axis: the truth columns follow it."""
    obj = {"com_m": [0.03, 0.0, 0.01], "major_axis": [1.0, 0.0, 0.0], "com_axis_offset_m": 0.03}
    assert truth_axis_offset(obj) == pytest.approx(0.03)
    assert truth_axis_offset(obj, (-0.03, 0.0)) == pytest.approx(-0.03)
    df = synthetic_trials(np.random.default_rng(9), n_trials=30, com_m=(-0.01, 0.0))
    df = df.with_columns(
        pl.lit(-0.01).alias("com_x_obj_true_m"), pl.lit(0.0).alias("com_y_obj_true_m")
    )
    ((_, est),) = com_from_trials(df, objects={"synthetic": obj}, rng=np.random.default_rng(1))
    assert est.to_json()["truth_m"] == pytest.approx(-0.01)


def test_grid_estimate_off_the_object_is_refused_and_the_interval_stays_on_it() -> None:
    df = synthetic_trials(
        np.random.default_rng(7), n_trials=48, strategy="grid", com_m=(0.012, -0.008), noise_deg=0.5
    )
    # an object record whose footprint lies away from where every pitch says the CoM is
    tiny = {"com_m": [0.012, -0.008, 0.0], "bounds_m": [[-0.06, -0.06, 0], [-0.05, -0.05, 0]]}
    ((_, est),) = com_from_trials(df, objects={"synthetic": tiny}, rng=np.random.default_rng(0))
    assert not est.identifiable and "on the object" in est.reason
    wide = {**tiny, "bounds_m": [[-0.2, -0.2, 0.0], [0.2, 0.2, 0.0]]}
    ((_, ok),) = com_from_trials(df, objects={"synthetic": wide}, rng=np.random.default_rng(0))
    assert ok.identifiable and ok.ci_x_m is not None and ok.ci_y_m is not None
    assert -0.2 <= ok.ci_x_m[0] <= 0.012 <= ok.ci_x_m[1] <= 0.2  # covers the truth, on the object
    assert -0.2 <= ok.ci_y_m[0] <= -0.008 <= ok.ci_y_m[1] <= 0.2
