"""CoM estimates: axis zero crossing and 2-D grid fit, with identifiability checks."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from scipy import stats as sps

from comgrasp.analysis.com.estimate import (
    AxisComEstimate,
    GridComEstimate,
    com_from_trials,
    estimate_com_axis,
    estimate_com_grid,
    theil_sen_batch,
    truth_axis_offset,
)
from comgrasp.analysis.com.model import G_MPS2, TWIN_FRICTION_TORQUE_NM, Geometry, PivotParams
from comgrasp.dataset.trialset import synthetic_trials


def _pivot_pitch(
    c: float,
    x: np.ndarray,
    rng: np.random.Generator,
    *,
    d0: float = 0.025,
    noise_deg: float = 0.3,
    limit_deg: float = 90.0,
) -> np.ndarray:
    """The friction-limited pivot (twin convention: dtheta > 0 beyond the CoM along +x):
    creep inside the dead zone, |d| = d0 / cos(theta) beyond it, stopped at ``limit_deg``."""
    arm = x - c
    turn = np.degrees(np.arccos(np.minimum(1.0, d0 / np.maximum(np.abs(arm), 1e-9))))
    pitch = np.where(np.abs(arm) <= d0, 30.0 * arm, np.sign(arm) * np.minimum(turn, limit_deg))
    return pitch + rng.normal(0.0, noise_deg, x.size)


def _axis_data(c: float, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = np.tile([-0.03, -0.01, 0.01, 0.03, 0.05], n // 5)
    return x, _pivot_pitch(c, x, rng)


def test_axis_recovers_com_with_interval_and_error() -> None:
    x, y = _axis_data(0.0, 30, 1)
    y[3] = math.nan  # a drop
    est = estimate_com_axis(x, y, rng=np.random.default_rng(0), truth_offset_m=0.0)
    assert est.identifiable and est.n == 29, est.reason
    assert est.com_offset_m == pytest.approx(0.0, abs=0.002)
    assert est.dead_zone_m == pytest.approx(0.025, rel=0.1)
    assert est.ci_m is not None and est.ci_m[0] < 0.0 < est.ci_m[1]
    assert est.error_m == pytest.approx(est.com_offset_m)
    kinds = dict(est.offset_classes)
    assert kinds[-0.01] == kinds[0.01] == "held" and kinds[0.05] == "limited"
    assert kinds[-0.03] == kinds[0.03] == "pitched"
    again = estimate_com_axis(x, y, rng=np.random.default_rng(0), truth_offset_m=0.0)
    assert again.ci_m == est.ci_m


def test_axis_outlier_robust() -> None:
    x, y = _axis_data(0.0, 25, 2)
    y[:3] = 90.0  # saturated / corrupted pitches at one offset: its median holds
    est = estimate_com_axis(x, y, rng=np.random.default_rng(0))
    assert est.identifiable
    assert est.com_offset_m == pytest.approx(0.0, abs=0.003)


def test_axis_not_identifiable_cases() -> None:
    rng = np.random.default_rng(3)
    x = np.tile([-0.04, -0.02, 0.0, 0.02, 0.04], 5)
    flat = estimate_com_axis(x, rng.normal(0, 0.5, 25), rng=rng)
    assert not flat.identifiable and "short of a limit" in flat.reason
    assert flat.com_offset_m is None
    # every grasp beyond the CoM, every turn stopped at 30 deg (no geometry to tell a limit):
    # equal turns at offsets 80 mm apart contradict the model; the sign bound stays
    far = estimate_com_axis(x, _pivot_pitch(-0.1, x, rng, limit_deg=30.0), rng=rng)
    assert not far.identifiable and far.com_offset_m is None and "contradict" in far.reason
    assert far.bound == "upper" and far.upper_bound_m == pytest.approx(-0.04)
    few = estimate_com_axis([0.0], [1.0], rng=rng)
    assert not few.identifiable and ">= 2" in few.reason
    # with the object's extent, a contradicted model still leaves the signs' interval on it
    geo = Geometry.along_axis(-0.15, 0.15, 0.1)
    on = estimate_com_axis(x, _pivot_pitch(-0.1, x, rng, limit_deg=30.0), rng=rng, geometry=geo)
    assert "contradict" in on.reason and on.interval_source == "sign bracket"
    assert on.ci_m == pytest.approx((-0.15, -0.04))
    assert on.to_json()["interval_source"] == "sign bracket"
    # two measured trials at two offsets: an interval, never nothing
    two = estimate_com_axis([-0.04, 0.04], [-20.0, 20.0], rng=rng, geometry=geo)
    assert two.ci_m is not None and two.ci_m[0] < 0.0 < two.ci_m[1]
    with pytest.raises(TypeError, match="Generator"):
        estimate_com_axis(x, x, rng=None)  # type: ignore[arg-type]


def test_one_pitched_offset_needs_the_d0_prior() -> None:
    """One offset's turn fixes c only with d0 known: from the friction torque and the mass."""
    rng = np.random.default_rng(6)
    x = np.repeat([-0.04, 0.0, 0.04], 6)
    y = _pivot_pitch(-0.01, x, rng, d0=0.02)  # -0.04: 30 mm short (48 deg), 0.04: beyond
    kw: dict[str, Any] = {"rng": np.random.default_rng(0), "truth_offset_m": -0.01}
    bare = estimate_com_axis(x, y, model=PivotParams(max_deg=45.0), **kw)
    assert not bare.identifiable and bare.com_offset_m is None
    mass = 0.2
    known = PivotParams(friction_torque_nm=0.02 * mass * 9.81, torque_rel_tol=0.1)
    x2 = np.repeat([-0.04, 0.0, 0.015], 6)  # 0.015: 25 mm beyond (36.9 deg)
    y2 = _pivot_pitch(-0.01, x2, rng, d0=0.02)
    alone = estimate_com_axis(x2, y2, model=PivotParams(friction_torque_nm=None), **kw)
    assert not alone.identifiable and "prior" in alone.reason
    est = estimate_com_axis(x2, y2, model=known, mass_kg=mass, **kw)
    assert est.identifiable and est.com_offset_m == pytest.approx(-0.01, abs=0.002)
    assert est.ci_m is not None and est.ci_m[0] < -0.01 < est.ci_m[1]


def test_the_twins_friction_prior_applies_to_twin_sessions_only() -> None:
    """The d0 prior's friction torque was measured on the twin's gripper: a lab's session with the
    same turns gets its interval from its own data and no point, a twin session the point."""
    mass = 0.2
    d0 = TWIN_FRICTION_TORQUE_NM / (mass * G_MPS2)  # 20.9 mm; offset -0.04 turns 33 deg
    df = synthetic_trials(
        np.random.default_rng(6), n_trials=18, com_m=(-0.015, 0.0), dead_zone_m=d0
    )
    objects = {"synthetic": {"mass_kg": mass}}

    def estimate(configs: dict[str, dict[str, Any]] | None) -> Any:
        ((_, est),) = com_from_trials(
            df, objects=objects, configs=configs, rng=np.random.default_rng(0)
        )
        return est

    lab = estimate({"synthetic": {"seed": 1}})
    assert not lab.identifiable and "prior" in lab.reason and lab.ci_m is not None
    measured = PivotParams(friction_torque_nm=TWIN_FRICTION_TORQUE_NM)
    ((_, lab_measured),) = com_from_trials(
        df,
        objects=objects,
        configs={"synthetic": {"seed": 1}},
        model=measured,
        rng=np.random.default_rng(0),
    )
    assert lab_measured.identifiable  # the lab passed its own gripper's torque
    twin = estimate({"synthetic": {"twin": {"physics": {}}}})
    assert twin.identifiable and twin.com_offset_m == pytest.approx(-0.015, abs=0.002)
    assert twin.ci_m[0] < -0.015 < twin.ci_m[1]


def test_table_limit_turns_a_pitch_into_a_bound() -> None:
    """A turn stopped by the table says |d| >= d0 / cos(theta) only, never = ."""
    geo = Geometry.along_axis(-0.1, 0.1, 0.1)
    # 0.1 m lift, the far end 0.2 m away (either way round): asin(0.5) = 30 deg
    assert geo.table_deg(np.array([0.1]), np.array([-1.0])) == pytest.approx(30.0)
    assert (
        geo.table_deg(np.array([0.0]), np.array([1.0])) == 90.0
    )  # 0.1 m: the end cannot reach the table
    x = np.repeat([-0.05, 0.0, 0.1], 5)
    rng = np.random.default_rng(2)
    y = _pivot_pitch(0.0, x, rng, d0=0.03)
    y[x == 0.1] = 28.0 + rng.normal(0.0, 0.3, 5)  # stopped by the table short of acos(0.3)
    est = estimate_com_axis(x, y, rng=rng, geometry=geo, model=PivotParams(friction_torque_nm=None))
    assert dict(est.offset_classes)[0.1] == "limited"
    assert dict(est.offset_classes)[-0.05] == "limited"  # 53 deg: beyond max_deg
    assert not est.identifiable  # no turn short of a limit: a bound, no point
    assert est.ci_m is not None and est.ci_m[0] < 0.0 < est.ci_m[1]


def test_theil_sen_batch_matches_scipy() -> None:
    rng = np.random.default_rng(5)
    x = rng.uniform(-1, 1, (4, 12))
    y = 2.0 * x + rng.normal(0, 0.3, x.shape)
    slope, intercept = theil_sen_batch(x, y)
    for b in range(4):
        res = sps.theilslopes(y[b], x[b])
        assert slope[b] == pytest.approx(res.slope)
        assert intercept[b] == pytest.approx(res.intercept)


def _grid_pivot(
    com: tuple[float, float], seed: int, *, n: int = 48, d0: float = 0.015, cell_m: float = 0.025
) -> pl.DataFrame:
    """A grid trials table whose pitches follow the pivot model with arm (c - p) . x_g (the
    twin's convention: the pitch has the arm's sign)."""
    rng = np.random.default_rng(seed)
    df = synthetic_trials(rng, n_trials=n, strategy="grid", com_m=com, cell_m=cell_m)
    yaw = df["grasp_yaw_obj_rad"].to_numpy()
    arm = (com[0] - df["grasp_x_obj_m"].to_numpy()) * np.cos(yaw) + (
        com[1] - df["grasp_y_obj_m"].to_numpy()
    ) * np.sin(yaw)
    turn = np.degrees(np.arccos(np.minimum(1.0, d0 / np.maximum(np.abs(arm), 1e-9))))
    pitch = np.where(np.abs(arm) <= d0, 30.0 * arm, np.sign(arm) * turn)
    return df.with_columns(pl.Series("delta_theta_deg", pitch + rng.normal(0.0, 0.3, arm.size)))


def test_grid_recovers_2d_com() -> None:
    df = _grid_pivot((0.012, -0.008), 7)
    ((name, est),) = com_from_trials(
        df, objects={"synthetic": {"com_m": [0.012, -0.008, 0.02]}}, rng=np.random.default_rng(0)
    )
    assert name == "synthetic"
    d = est.to_json()
    assert d["kind"] == "grid" and d["identifiable"], d["reason"]
    cx, cy = d["com_xy_m"]
    assert cx == pytest.approx(0.012, abs=0.003) and cy == pytest.approx(-0.008, abs=0.003)
    assert d["ci_x_m"][0] <= 0.012 <= d["ci_x_m"][1] and d["ci_y_m"][0] <= -0.008 <= d["ci_y_m"][1]
    assert d["error_xy_m"] == pytest.approx([cx - 0.012, cy + 0.008])
    assert d["region"] == "pivot model" and "pitched" in d["grasp_classes"]


def test_grid_single_yaw_and_missing_columns() -> None:
    rng = np.random.default_rng(8)
    px, py = rng.uniform(-0.03, 0.03, 20), rng.uniform(-0.02, 0.02, 20)
    arm = 0.01 - px
    turn = np.degrees(np.arccos(np.minimum(1.0, 0.015 / np.maximum(np.abs(arm), 1e-9))))
    pitch = np.where(np.abs(arm) <= 0.015, 30.0 * arm, np.sign(arm) * turn)
    est = estimate_com_grid(px, py, np.zeros(20), pitch, rng=rng)
    assert not est.identifiable and "one gripper direction" in est.reason
    assert est.ci_x_m is not None and est.ci_x_m[0] <= 0.01 <= est.ci_x_m[1]
    df = synthetic_trials(rng, n_trials=24, strategy="grid").drop("grasp_yaw_obj_rad")
    ((_, est2),) = com_from_trials(df, rng=rng)
    assert not est2.identifiable and "grasp_yaw_obj_rad" in est2.reason


def _pivot_table(c: float, offsets: tuple[float, ...], seed: int) -> pl.DataFrame:
    """A major-axis trials table whose measured pitches follow the pivot model."""
    rng = np.random.default_rng(seed)
    df = synthetic_trials(rng, n_trials=30, com_m=(c, 0.0), offsets_m=offsets)
    x = df["grasp_offset"].to_numpy()
    measured = np.isfinite(df["delta_theta_deg"].to_numpy())
    pitch = np.where(measured, _pivot_pitch(c, x, rng), np.nan)
    return df.with_columns(pl.Series("delta_theta_deg", pitch))


def test_major_axis_table_and_truth_projection() -> None:
    df = _pivot_table(0.01, (-0.02, 0.0, 0.02, 0.04, 0.06), 9)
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
            ci = est.ci_m
            assert ci is not None and lo <= ci[0] <= est.com_offset_m <= ci[1] <= hi  # type: ignore[operator]
    assert covered / runs >= 0.9
    assert boot_covered <= covered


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


def test_grid_region_never_leaves_the_object() -> None:
    """The region is clipped to the footprint; a footprint away from every pitch's CoM is
    refused with the reason."""
    df = _grid_pivot((0.012, -0.008), 7)
    tiny = {"com_m": [0.012, -0.008, 0.0], "bounds_m": [[-0.06, -0.06, 0], [-0.05, -0.05, 0]]}
    ((_, est),) = com_from_trials(df, objects={"synthetic": tiny}, rng=np.random.default_rng(0))
    assert not est.identifiable and est.com_xy_m is None
    assert "contradict" in est.reason or "on the object" in est.reason
    wide = {**tiny, "bounds_m": [[-0.04, -0.03, 0.0], [0.04, 0.03, 0.0]]}
    ((_, ok),) = com_from_trials(df, objects={"synthetic": wide}, rng=np.random.default_rng(0))
    assert ok.identifiable and ok.ci_x_m is not None and ok.ci_y_m is not None
    assert -0.04 <= ok.ci_x_m[0] <= 0.012 <= ok.ci_x_m[1] <= 0.04  # covers the truth, on it
    assert -0.03 <= ok.ci_y_m[0] <= -0.008 <= ok.ci_y_m[1] <= 0.03


def _twin_like_session(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float, float]:
    """One simulated major-axis session with the twin's departures from the ideal pivot: d0
    grows by up to 10 % with the turn, the far end stops the turn at the table, 25 trials
    spread unevenly over five offsets, drops (NaN), 0.3 deg of noise."""
    mass = float(rng.uniform(0.1, 0.2))
    d0 = 0.041 / (mass * 9.81) * float(rng.uniform(0.9, 1.1))  # the torque known to 10 %
    c = float(rng.uniform(-0.08, 0.08))
    offsets = np.array([-0.1, -0.05, 0.0, 0.05, 0.1])
    x = rng.choice(offsets, size=25, p=rng.dirichlet(np.ones(5)))
    arm = np.abs(x - c)
    turn = np.degrees(np.arccos(np.minimum(1.0, d0 / np.maximum(arm, 1e-9))))
    turn = np.degrees(  # d0 grows with the turn
        np.arccos(np.minimum(1.0, d0 * (1 + 0.1 * turn / 45) / np.maximum(arm, 1e-9)))
    )
    reach = 0.13 + np.where(x > c, x, -x)  # to the far end on the CoM's side
    table = np.degrees(np.arcsin(np.minimum(1.0, 0.1 / reach)))
    pitch = np.where(arm <= d0, 20.0 * (x - c), np.sign(x - c) * np.minimum(turn, table))
    pitch = pitch + rng.normal(0.0, 0.3, x.size)
    pitch[rng.random(x.size) < 0.1] = np.nan
    return x, pitch, c, mass


def test_calibration_on_a_fixed_set_of_simulated_sessions() -> None:
    """The calibration check of docs/stability.md on simulated data: intervals cover the truth
    on >= 90 % of 40 sessions; point estimates within 5 mm (median)."""
    rng = np.random.default_rng(2024)
    geometry = Geometry.along_axis(-0.13, 0.13, 0.1)
    covered, bounded, errors = 0, 0, []
    for _ in range(40):
        x, pitch, c, mass = _twin_like_session(rng)
        est = estimate_com_axis(
            x, pitch, rng=rng, n_boot=20, truth_offset_m=c, geometry=geometry, mass_kg=mass
        )
        if est.model_bounds_m is not None:
            lo, hi = est.model_bounds_m
            bounded += 1
            covered += (lo is None or lo <= c) and (hi is None or c <= hi)
        if est.error_m is not None:
            errors.append(abs(est.error_m))
    assert bounded >= 30 and covered / bounded >= 0.9, (covered, bounded)
    assert len(errors) >= 10 and float(np.median(errors)) <= 0.005, errors


#: Grid tee_a, twin seed 41 (the recorded training trials with a measured pitch: grasp x, y,
#: yaw in the object frame, dtheta): cell (4, 3) sits 15.8 mm from the CoM, inside the dead
#: zone, and creeps ~2.2 deg, past the fixed held line of 2 deg.
TEE_41 = (
    (0.08499, 0.03714, -1.5708, 1.34503),
    (0.045, 0.01635, -3.14159, -2.15102),
    (0.045, 0.01635, -3.14159, -1.85059),
    (0.045, 0.01635, -3.14159, -2.44197),
    (0.045, 0.01635, -3.14159, -2.2687),
    (0.045, 0.01635, -3.14159, -2.16183),
    (0.045, 0.01635, -3.14159, -2.09547),
    (0.045, 0.01635, -3.14159, -1.64728),
    (0.045, 0.01635, -3.14159, -2.47311),
)
TEE_41_TRUTH = (0.06080, 0.02221)


def _tee_41(rule: str) -> GridComEstimate:
    from comgrasp.analysis.com.model import PivotParams

    cols = np.array(TEE_41).T
    return estimate_com_grid(
        cols[0],
        cols[1],
        cols[2],
        cols[3],
        rng=np.random.default_rng(0),
        truth_xy_m=TEE_41_TRUTH,
        footprint_m=((-0.11, 0.11), (-0.08, 0.08)),
        model=PivotParams(held_rule=rule),
        mass_kg=0.12955,
        lift_height_m=0.1,
    )


def test_the_held_line_from_the_sessions_creep_covers_grid_tee_a_seed_41() -> None:
    fixed, evidence = _tee_41("fixed"), _tee_41("evidence")
    assert fixed.ci_x_m is not None and evidence.ci_x_m is not None
    # the fixed 2-degree line reads the creeping cell as a pivot at d0: the region misses
    assert not fixed.ci_x_m[0] <= TEE_41_TRUTH[0] <= fixed.ci_x_m[1]
    # from the session's own creep (1.35 deg held elsewhere) it stays held: covered
    assert evidence.grasp_classes == ("held", "held")
    assert evidence.ci_x_m[0] <= TEE_41_TRUTH[0] <= evidence.ci_x_m[1]
    assert evidence.ci_y_m is not None
    assert evidence.ci_y_m[0] <= TEE_41_TRUTH[1] <= evidence.ci_y_m[1]


def test_held_threshold_rules() -> None:
    from comgrasp.analysis.com.model import PivotParams, held_ceiling_deg, held_threshold

    fixed, evidence = PivotParams(), PivotParams(held_rule="evidence")
    assert held_threshold([1.35, 2.16, 30.0], fixed) == 2.0
    assert held_threshold([1.35, 2.16, 30.0], evidence) == pytest.approx(2.16)
    # bars: held 0-1.1 deg, pivots from 15 deg: the line stays where it was
    assert held_threshold([0.3, 1.1, 15.0, 32.0], evidence) == 2.0
    # grid hammer_a seed 7006: nothing below 2 deg, a 2.17 deg creep 17 mm from the CoM and
    # one turn of 46 deg: the gap still tells creep from pivot
    assert held_threshold([2.17, 46.47], evidence) == pytest.approx(2.17)
    # a small gap is no evidence: the line stays
    assert held_threshold([8.0, 14.0, 22.0], evidence) == 2.0
    # grid tee_a seed 7001: 23.5 mm from the CoM (d0 ~35 mm) crept 2.44 deg, the pivots 24+
    assert held_threshold([0.0, 0.42, 2.44, 24.49, 34.24], evidence) == pytest.approx(2.44)
    # no gap of at least creep_ratio between creep and pivot: the line stays
    assert held_threshold([1.9, 3.5, 6.0, 11.0, 21.0, 40.0], evidence) == 2.0
    # never past the turn a held class cannot contradict (26.8 deg)
    assert held_ceiling_deg(fixed) == pytest.approx(26.77, abs=0.01)
    assert held_threshold([1.0, 2.5, 26.0], evidence) == pytest.approx(2.5)
    assert held_threshold([1.0, 20.0, 30.0, 40.0], evidence) == 2.0
    with pytest.raises(ValueError, match="held_rule"):
        PivotParams(held_rule="adaptive")


def test_every_axis_figure_has_its_object_frame_place_and_a_reversal_is_said() -> None:
    from comgrasp.analysis.com.estimate import axis_reversed, describe_estimate

    obj = {"centroid_m": [0.0291, 0.0, 0.01], "major_axis": [1.0, 0.0, 0.0]}
    est = AxisComEstimate(
        n=6,
        identifiable=False,
        reason="no grasp pitched short of a limit: the magnitudes say nothing of the arm",
        ci_m=(-0.0353, 0.0353),
        truth_m=0.0137,
        lower_bound_m=-0.1041,
        bound="lower",
    )
    own = {**obj, "com_m": [0.0428, 0.0, 0.01]}
    text = describe_estimate("s", est, obj=own, config={"twin": {}})
    assert "+13.7 mm (object frame x = +42.8 mm)" in text
    assert "-35.3 to +35.3 mm (object frame x = -6.2 mm to +64.4 mm)" in text
    assert "above -104.1 mm (object frame x = -75.0 mm)" in text
    assert axis_reversed(est, own) is False and "turned by 180" not in text
    # handle_b_right as perception turned it: the truth in the perceived frame is the
    # record's CoM turned by 180 degrees about the object frame's origin
    turned = AxisComEstimate(n=6, identifiable=False, reason="", truth_m=-0.0428 - 0.0291)
    assert axis_reversed(turned, own) is True
    assert "turned by 180 degrees" in describe_estimate("s", turned, obj=own)
    assert axis_reversed(turned, obj) is None  # no record CoM: cannot tell
    # no interval: the evidence is listed (offsets, classes, measured trials)
    bare = AxisComEstimate(
        n=4,
        identifiable=False,
        reason="needs trials at >= 2 distinct offsets",
        offset_classes=((0.02, "held"),),
    )
    assert "Evidence: 4 measured trial(s) at 1 offset(s) (+20.0 mm held)" in describe_estimate(
        "s", bare, obj=obj
    )


#: Grid tee_a, twin seed 7009 (recorded training trials with a measured pitch: grasp x, y, yaw
#: in the object frame, dtheta): the two turns with the gripper at -90 deg (24.2 and 18.0
#: deg) sit 52 and 41 mm from the CoM, an apparent d0 of 48 and 39 mm, beyond the d0 prior's
#: 32 mm + 20 %: the CoM is below the grasp line, so the apparent d0 grows with the turn.
TEE_7009 = (
    *[(0.06519, 0.02278, -3.14159, v) for v in (0.31773, 0.29282, 0.38001, 0.36208, 0.32831)],
    (0.07755, -0.02978, -1.57080, -24.23368),
    (0.02120, 0.00696, -3.14159, -13.79837),
    *[(0.06519, 0.02278, -3.14159, v) for v in (0.05146, 0.28707, 0.39400, 0.36697, 0.25962)],
    (0.08989, 0.06336, -1.57080, 17.96069),
    *[(0.06519, 0.02278, -3.14159, v) for v in (0.31556, 0.35032, 0.29912, 0.23582, 0.44687)],
    (0.06519, 0.02278, -3.14159, 0.37604),
    (0.06519, 0.02278, -3.14159, 0.21260),
)
TEE_7009_TRUTH = (0.060849, 0.022370)


def _tee_7009(height_rule: str, height_m: float | None = 0.03) -> GridComEstimate:
    from comgrasp.analysis.com.model import PivotParams

    cols = np.array(TEE_7009).T
    return estimate_com_grid(
        cols[0],
        cols[1],
        cols[2],
        cols[3],
        rng=np.random.default_rng(0),
        truth_xy_m=TEE_7009_TRUTH,
        footprint_m=((-0.11, 0.11), (-0.08, 0.08)),
        model=PivotParams(held_rule="evidence", height_rule=height_rule),
        mass_kg=0.12955,
        lift_height_m=0.1,
        height_m=height_m,
    )


def _covers(est: GridComEstimate, truth: tuple[float, float]) -> bool:
    assert est.ci_x_m is not None and est.ci_y_m is not None
    return bool(
        est.ci_x_m[0] <= truth[0] <= est.ci_x_m[1] and est.ci_y_m[0] <= truth[1] <= est.ci_y_m[1]
    )


def test_the_fitted_grasp_height_covers_grid_tee_a_seed_7009() -> None:
    flat, fitted = _tee_7009("none"), _tee_7009("fit")
    # the seed's lever (d0 within the prior's 20 %) puts the CoM too near the -90 deg turns:
    # a point 15 x 4 mm wide that misses the truth in y
    assert flat.identifiable and not _covers(flat, TEE_7009_TRUTH)
    # the grasp line's height above the CoM, fitted from the turns within the object's 30 mm
    assert fitted.identifiable and _covers(fitted, TEE_7009_TRUTH)
    assert fitted.grasp_classes == flat.grasp_classes == ("pitched", "held", "pitched", "pitched")
    assert fitted.ci_x_m is not None and fitted.ci_y_m is not None
    # still a region, not the footprint (220 x 160 mm)
    assert fitted.ci_x_m[1] - fitted.ci_x_m[0] < 0.04 and fitted.ci_y_m[1] - fitted.ci_y_m[0] < 0.03
    # without the object's height there is no height term: the seed's lever
    unknown = _tee_7009("fit", height_m=None)
    assert unknown.ci_x_m == flat.ci_x_m and unknown.ci_y_m == flat.ci_y_m


def test_the_height_term_on_the_axis_follows_a_pendulum() -> None:
    from comgrasp.analysis.com.model import Geometry, PivotParams, fit_pivot

    # CoM at 0, d0 = 30 mm, grasp line 25 mm above the CoM: |d| cos(t) = d0 + h sin(t)
    d0, h = 0.030, 0.025
    offsets, pitches = [], []
    for theta in (8.0, 20.0, 32.0):
        t = np.radians(theta)
        d = (d0 + h * np.sin(t)) / np.cos(t)
        offsets += [d, -d]
        pitches += [theta, -theta]
    geometry = Geometry.along_axis(-0.12, 0.12, 0.1, height_m=0.03)
    tight = PivotParams(rel_tol=0.02, abs_tol_m=0.0005, friction_torque_nm=None)
    flat = fit_pivot(offsets, pitches, side_sign=1.0, params=tight, geometry=geometry)
    fitted = fit_pivot(
        offsets,
        pitches,
        side_sign=1.0,
        params=PivotParams(
            rel_tol=0.02, abs_tol_m=0.0005, friction_torque_nm=None, height_rule="fit"
        ),
        geometry=geometry,
    )
    # one d0 cannot explain turns that grow faster than 1 / cos: the seed's lever refuses
    assert flat.box_m is None and "contradict" in flat.reason
    assert fitted.interval_m is not None and fitted.point_m is not None
    lo, hi = fitted.interval_m
    assert lo is not None and hi is not None and lo <= 0.0 <= hi
    assert abs(fitted.point_m[0]) < 0.002
    assert fitted.dead_zone_m == pytest.approx(d0, abs=0.002)
    with pytest.raises(ValueError, match="height_rule"):
        PivotParams(height_rule="free")


def test_the_height_stays_zero_where_the_turns_do_not_need_it() -> None:
    from comgrasp.analysis.com.model import Geometry, PivotParams, fit_pivot

    # one turn short of a limit and the d0 prior leave the height free; the turn the seed's
    # lever explains (h = 0): the fitted height stays 0, the point with it
    mass = 0.169
    d0 = 0.041 / (mass * 9.81)
    com = 0.0037
    offsets = [0.0, 0.03, 0.06]
    pitches = [0.5, float(np.degrees(np.arccos(d0 / (0.03 - com)))), 60.0]
    geometry = Geometry.along_axis(-0.12, 0.12, 0.3, height_m=0.03)
    kwargs = {"side_sign": 1.0, "geometry": geometry, "mass_kg": mass}
    flat = fit_pivot(offsets, pitches, params=PivotParams(), **kwargs)
    fitted = fit_pivot(offsets, pitches, params=PivotParams(height_rule="fit"), **kwargs)
    assert flat.point_m is not None and fitted.point_m is not None
    assert fitted.point_m[0] == pytest.approx(flat.point_m[0], abs=1e-6)
    # the box only widens: the seed's lever is the height 0 inside it
    (flo, fhi), (glo, ghi) = flat.interval_m or (None, None), fitted.interval_m or (None, None)
    assert glo is not None and flo is not None and glo <= flo
    assert ghi is not None and fhi is not None and ghi >= fhi


def test_com_cli_takes_the_height_rule(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from comgrasp.cli import app
    from comgrasp.errors import ReplayError

    table = tmp_path / "bar.parquet"
    synthetic_trials(np.random.default_rng(3), n_trials=24, com_m=(-0.01, 0.0)).write_parquet(table)
    runner = CliRunner()
    fit = runner.invoke(app, ["com", str(table), "--held-rule", "evidence", "--height-rule", "fit"])
    assert fit.exit_code == 0 and "CoM along the major axis" in fit.stdout
    bad = runner.invoke(app, ["com", str(table), "--height-rule", "tall"])
    assert isinstance(bad.exception, ReplayError) and "--height-rule" in str(bad.exception)
