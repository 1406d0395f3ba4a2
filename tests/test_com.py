"""CoM estimates: axis zero crossing and 2-D grid fit, with identifiability checks."""

from __future__ import annotations

import math

import numpy as np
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
