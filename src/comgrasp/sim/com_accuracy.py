"""The CoM estimate checked against the twin's truth: calibration, coverage, the grid's a*.

Three studies over recorded twin sessions (the trials carry the true CoM in the perceived
object frame):

- :func:`model_check`: per distinct offset of the major-axis sessions, the measured pitch
  against the true lever arm, the class the pivot model gives it, and the dead zone d0 =
  |d| cos(theta) and friction torque tau = m g d0 it implies (the check of
  :mod:`comgrasp.analysis.com.model` and the measurement of ``TWIN_FRICTION_TORQUE_NM``);
- :func:`com_rows` / :func:`com_table`: per session and per object, the point estimates, their
  error, whether the interval (or bound) covers the truth and how wide it is;
- :func:`astar_rows`: per grid session, how far a* and the nearest valid cell lie from the CoM;
- :func:`rule_figures`: per strategy, what a model setting (``held_rule``, ``height_rule``)
  buys and costs: coverage, point estimates and the size of every region, not of the points'
  only (docs/stability.md, "The held line on seeds the fit never saw").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
import polars as pl

from comgrasp.analysis.com.estimate import (
    AxisComEstimate,
    GridComEstimate,
    com_from_trials,
    geometry_of,
)
from comgrasp.analysis.com.model import G_MPS2, TWIN_FRICTION_TORQUE_NM, PivotParams, classify
from comgrasp.dataset.trialset import TrialSet

#: Columns of :func:`com_table`.
COM_TABLE_COLUMNS: Final = (
    "strategy",
    "object_id",
    "sessions",
    "points",
    "median_abs_error_mm",
    "max_abs_error_mm",
    "with_interval",
    "covered",
    "coverage",
    "median_width_mm",
)


def _seed(ts: TrialSet, name: str) -> int | None:
    seed = ts.configs.get(name, {}).get("seed")
    return int(seed) if isinstance(seed, int) else None


def _train(ts: TrialSet) -> pl.DataFrame:
    return ts.trials.filter(pl.col("is_valid") & (pl.col("phase").fill_null("train") == "train"))


def model_check(ts: TrialSet, params: PivotParams | None = None) -> pl.DataFrame:
    """One row per (major-axis session, offset) with a measured pitch: the true arm, the
    class, and the d0 (mm) and tau (mN m) that |d| = d0 / cos(theta) implies."""
    from comgrasp.analysis.com.estimate import TRUTH_COLUMNS, truth_axis_offset

    params = params or PivotParams()
    train = _train(ts).filter(pl.col("strategy") != "grid")
    rows: list[dict[str, Any]] = []
    for name in train["session"].unique(maintain_order=True).to_list():
        part = train.filter(pl.col("session") == name)
        obj = ts.objects.get(name, {})
        if not all(c in part.columns for c in TRUTH_COLUMNS):
            continue
        com = (float(part[TRUTH_COLUMNS[0]].mean()), float(part[TRUTH_COLUMNS[1]].mean()))  # type: ignore[arg-type]
        truth = truth_axis_offset(obj, com)
        mass = obj.get("mass_kg")
        if truth is None or not isinstance(mass, (int, float)):
            continue
        geometry = geometry_of(obj, ts.configs.get(name))
        for x in sorted(part["grasp_offset"].drop_nulls().unique().to_list()):
            v = part.filter(pl.col("grasp_offset") == x)["delta_theta_deg"]
            measured = v.drop_nulls().drop_nans().to_numpy()
            if not measured.size:
                continue
            pitch = float(np.median(measured))
            toward = np.array([-math.copysign(1.0, pitch)])
            (kind,) = classify(
                np.array([pitch]), np.array([[x]]), toward[None, :], params, geometry
            )
            arm = abs(truth - x)
            d0 = arm * math.cos(math.radians(abs(pitch)))
            rows.append(
                {
                    "object_id": obj.get("object_id", name),
                    "session": name,
                    "seed": _seed(ts, name),
                    "offset_m": float(x),
                    "trials": int(measured.size),
                    "pitch_deg": pitch,
                    "arm_mm": 1000.0 * arm,
                    "side_ok": (truth - x) * pitch < 0 or abs(pitch) <= params.held_deg,
                    "class": kind,
                    "d0_mm": 1000.0 * d0,
                    "tau_mNm": 1000.0 * float(mass) * G_MPS2 * d0,
                }
            )
    return pl.DataFrame(rows)


def calibrate_torque(check: pl.DataFrame) -> dict[str, float]:
    """The friction torque (N m) of the pitched offsets: median and the largest relative
    deviation from it (what ``TWIN_FRICTION_TORQUE_NM`` / ``torque_rel_tol`` rest on)."""
    tau = check.filter(pl.col("class") == "pitched")["tau_mNm"].to_numpy() / 1000.0
    if not tau.size:
        return {"n": 0, "tau_nm": math.nan, "max_rel_dev": math.nan}
    med = float(np.median(tau))
    return {"n": int(tau.size), "tau_nm": med, "max_rel_dev": float(np.max(np.abs(tau / med - 1)))}


def _axis_row(est: AxisComEstimate) -> dict[str, Any]:
    bounds = est.model_bounds_m
    lo, hi = bounds if bounds is not None else (est.lower_bound_m, est.upper_bound_m)
    t = est.truth_m
    covered = None
    if t is not None and (lo is not None or hi is not None):
        covered = (lo is None or lo <= t) and (hi is None or t <= hi)
    width = None if lo is None or hi is None else 1000.0 * (hi - lo)
    err = None if est.error_m is None else 1000.0 * abs(est.error_m)
    return {
        "error_mm": err,
        "covered": covered,
        "width_mm": width,
        "bound": est.bound,
        "area_mm2": None,
    }


def _grid_row(est: GridComEstimate) -> dict[str, Any]:
    t, bx, by = est.truth_xy_m, est.ci_x_m, est.ci_y_m
    covered = None
    if t is not None and bx is not None and by is not None:
        covered = bx[0] <= t[0] <= bx[1] and by[0] <= t[1] <= by[1]
    width = area = None
    if bx is not None and by is not None:
        width = 1000.0 * max(bx[1] - bx[0], by[1] - by[0])
        area = 1e6 * (bx[1] - bx[0]) * (by[1] - by[0])
    err = None if est.error_xy_m is None else 1000.0 * math.hypot(*est.error_xy_m)
    return {
        "error_mm": err,
        "covered": covered,
        "width_mm": width,
        "bound": est.region,
        "area_mm2": area,
    }


def com_rows(ts: TrialSet, *, model: PivotParams | None = None, rng_seed: int = 0) -> pl.DataFrame:
    """One row per session: the estimate through :func:`com_from_trials` against the truth."""
    estimates = com_from_trials(
        ts.trials,
        objects=ts.objects,
        configs=ts.configs,
        model=model,
        rng=np.random.default_rng(rng_seed),
        n_boot=200,
    )
    strategy = dict(ts.trials.group_by("session").agg(pl.col("strategy").first()).iter_rows())
    rows = []
    for name, est in estimates:
        part = _axis_row(est) if isinstance(est, AxisComEstimate) else _grid_row(est)
        rows.append(
            {
                "session": name,
                "object_id": ts.objects.get(name, {}).get("object_id", name),
                "strategy": strategy.get(name),
                "seed": _seed(ts, name),
                "point": est.identifiable,
                "reason": est.reason,
                **part,
            }
        )
    floats = {"error_mm": pl.Float64, "width_mm": pl.Float64, "area_mm2": pl.Float64}
    return pl.DataFrame(rows, schema_overrides=floats)


def rule_figures(rows: pl.DataFrame) -> dict[str, dict[str, Any]]:
    """Per strategy of :func:`com_rows`' rows: sessions with a region (or bound) against the
    truth, how many cover it, the point estimates and their median / max error, and the
    median width (grid: the longer side of the box) and area (grid only, mm^2) over every
    two-sided region, not the points' only: the figures that show whether a looser model
    buys coverage with regions too wide to use. None where nothing was measured."""
    out: dict[str, dict[str, Any]] = {}

    def median(values: pl.Series) -> float | None:
        values = values.drop_nulls()
        return float(values.median()) if values.len() else None  # type: ignore[arg-type]

    for strategy in sorted(rows["strategy"].unique().to_list()):
        part = rows.filter(pl.col("strategy") == strategy)
        judged = part.filter(pl.col("covered").is_not_null())
        errors = part["error_mm"].drop_nulls()
        out[str(strategy)] = {
            "with_interval": judged.height,
            "covered": int(judged["covered"].sum()),
            "points": int(part["point"].sum()),
            "median_abs_error_mm": median(part["error_mm"]),
            "max_abs_error_mm": float(errors.max()) if errors.len() else None,  # type: ignore[arg-type]
            "median_width_mm": median(judged["width_mm"]),
            "median_area_mm2": median(judged["area_mm2"]),
            "misses": judged.filter(~pl.col("covered"))["session"].to_list(),
        }
    return out


def _summary(strategy: str, object_id: str, part: pl.DataFrame) -> dict[str, Any]:
    err = part["error_mm"].drop_nulls()
    with_interval = part.filter(pl.col("covered").is_not_null())
    covered = int(with_interval["covered"].sum())
    widths = part.filter(pl.col("point"))["width_mm"].drop_nulls()
    return {
        "strategy": strategy,
        "object_id": object_id,
        "sessions": part.height,
        "points": int(part["point"].sum()),
        "median_abs_error_mm": float(err.median()) if err.len() else math.nan,  # type: ignore[arg-type]
        "max_abs_error_mm": float(err.max()) if err.len() else math.nan,  # type: ignore[arg-type]
        "with_interval": with_interval.height,
        "covered": covered,
        "coverage": covered / with_interval.height if with_interval.height else math.nan,
        "median_width_mm": float(widths.median()) if widths.len() else math.nan,  # type: ignore[arg-type]
    }


def com_table(rows: pl.DataFrame) -> pl.DataFrame:
    """Per strategy and object, then per strategy over all objects ("all")."""
    out = []
    for strategy in sorted(rows["strategy"].unique().to_list()):
        part = rows.filter(pl.col("strategy") == strategy)
        for oid in sorted(part["object_id"].unique().to_list()):
            out.append(_summary(strategy, oid, part.filter(pl.col("object_id") == oid)))
        out.append(_summary(strategy, "all", part))
    return pl.DataFrame(out, orient="row").select(COM_TABLE_COLUMNS)


def com_figures(table: pl.DataFrame) -> dict[str, dict[str, Any]]:
    """The "all" rows as plain numbers, per strategy (for a bench's JSON line)."""
    out: dict[str, dict[str, Any]] = {}
    for row in table.filter(pl.col("object_id") == "all").iter_rows(named=True):
        out[str(row["strategy"])] = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in row.items()
            if k not in ("strategy", "object_id")
        }
    return out


def astar_rows(paths: Sequence[str | Path]) -> pl.DataFrame:
    """Per grid session: a* (the seed's selection over the training trials), its distance to
    the true CoM and its arm along the gripper's direction (against the d0 prior), and the
    nearest valid cell's distance (every valid candidate placed in the object frame by the
    rigid map from the executed cells' base-frame to object-frame points)."""
    from comgrasp.dataset.session import open_sessions, trials_table
    from comgrasp.analysis.statistics.stats import summarize

    rows = []
    for session in open_sessions(paths):
        trials = trials_table([session])
        train = trials.filter(pl.col("phase").fill_null("train") == "train")
        if train.is_empty() or "grid" not in set(train["strategy"].to_list()):
            continue
        best = summarize(train, by="cell", phase="train").best
        cells = (
            train.filter(pl.col("is_valid"))
            .group_by("cell_i", "cell_j")
            .agg(
                pl.col("grasp_x_obj_m").mean(),
                pl.col("grasp_y_obj_m").mean(),
                pl.col("com_x_obj_true_m").mean(),
                pl.col("com_y_obj_true_m").mean(),
                pl.col("stable").mean().alias("success"),
                pl.col("grasp_yaw_obj_rad").median().alias("yaw"),
            )
        )
        com = (float(cells["com_x_obj_true_m"].mean()), float(cells["com_y_obj_true_m"].mean()))  # type: ignore[arg-type]
        candidates = session.candidates(int(train["trial"].min()))  # type: ignore[arg-type]
        base = {(c.cell_i, c.cell_j): c.grasp.position[:2] for c in candidates if c.is_valid}
        obj = {(i, j): (x, y) for i, j, x, y, *_ in cells.iter_rows()}
        placed = _place(base, obj)
        dist = {k: math.hypot(p[0] - com[0], p[1] - com[1]) for k, p in placed.items()}
        nearest = min(dist, key=lambda k: dist[k]) if dist else None
        key = None if not isinstance(best, tuple) else (int(best[0]), int(best[1]))
        arm = None
        if key is not None and key in obj:
            row = cells.filter((pl.col("cell_i") == key[0]) & (pl.col("cell_j") == key[1]))
            yaw = float(row["yaw"][0])
            dx, dy = com[0] - obj[key][0], com[1] - obj[key][1]
            arm = 1000.0 * abs(dx * math.cos(yaw) + dy * math.sin(yaw))
        mass = session.metadata.get("comgrasp.object", {}).get("mass_kg")
        d0 = None if not mass else 1000.0 * TWIN_FRICTION_TORQUE_NM / (float(mass) * G_MPS2)
        rows.append(
            {
                "session": session.name,
                "astar": None if key is None else f"{key[0]},{key[1]}",
                "astar_mm": None if key is None else 1000.0 * dist.get(key, math.nan),
                "nearest": None if nearest is None else f"{nearest[0]},{nearest[1]}",
                "nearest_mm": None if nearest is None else 1000.0 * dist[nearest],
                "nearest_tried": nearest in obj,
                "astar_arm_mm": arm,
                "d0_prior_mm": d0,
                "valid_cells": len(base),
                "tried_cells": len(obj),
            }
        )
    return pl.DataFrame(rows)


def _place(
    base: dict[tuple[int, int], tuple[float, float]],
    obj: dict[tuple[int, int], tuple[float, float]],
) -> dict[tuple[int, int], tuple[float, float]]:
    """Every valid cell in the object frame: the 2-D rigid map (Kabsch) that takes the
    executed cells' base-frame grasp points to their object-frame ones."""
    common = [k for k in obj if k in base]
    if len(common) < 2:
        return {k: obj[k] for k in common}
    a = np.array([base[k] for k in common])
    b = np.array([obj[k] for k in common])
    ca, cb = a.mean(0), b.mean(0)
    h = (a - ca).T @ (b - cb)
    angle = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    out = {}
    for k, p in base.items():
        q = rot @ (np.asarray(p) - ca) + cb
        out[k] = (float(q[0]), float(q[1]))
    return out


def markdown_model_check(check: pl.DataFrame) -> str:
    """Per object and class: offsets, |pitch|, true |d| and implied d0 ranges, signs right."""
    lines = [
        "| object | class | offsets | \\|pitch\\| deg | true \\|d\\| mm "
        "| d0 = \\|d\\| cos mm | sign right |",
        "|---|---|---|---|---|---|---|",
    ]
    grouped = check.group_by("object_id", "class").agg(
        pl.len().alias("n"),
        pl.col("pitch_deg").abs().min().alias("p0"),
        pl.col("pitch_deg").abs().max().alias("p1"),
        pl.col("arm_mm").min().alias("a0"),
        pl.col("arm_mm").max().alias("a1"),
        pl.col("d0_mm").min().alias("d0"),
        pl.col("d0_mm").max().alias("d1"),
        pl.col("side_ok").sum().alias("ok"),
    )
    for r in grouped.sort("object_id", "class").iter_rows(named=True):
        lines.append(
            f"| {r['object_id']} | {r['class']} | {r['n']} | {r['p0']:.1f}-{r['p1']:.1f} | "
            f"{r['a0']:.1f}-{r['a1']:.1f} | {r['d0']:.1f}-{r['d1']:.1f} | {r['ok']}/{r['n']} |"
        )
    return "\n".join(lines)


def markdown_table(table: pl.DataFrame) -> str:
    """The calibration table as a markdown table (mm, coverage as covered/with interval)."""
    head = (
        "| strategy | object | sessions | point estimates | median \\|error\\| | max \\|error\\| "
        "| interval covers truth | median width (points) |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|"]

    def mm(v: float) -> str:
        return "-" if not math.isfinite(v) else f"{v:.1f} mm"

    for r in table.iter_rows(named=True):
        lines.append(
            f"| {r['strategy']} | {r['object_id']} | {r['sessions']} | {r['points']} | "
            f"{mm(r['median_abs_error_mm'])} | {mm(r['max_abs_error_mm'])} | "
            f"{r['covered']}/{r['with_interval']} | {mm(r['median_width_mm'])} |"
        )
    return "\n".join(lines)


__all__ = [
    "COM_TABLE_COLUMNS",
    "astar_rows",
    "calibrate_torque",
    "com_figures",
    "com_rows",
    "com_table",
    "markdown_model_check",
    "markdown_table",
    "model_check",
    "rule_figures",
]
