"""Centre-of-mass estimates per session of a trials table (the entry point of ``comgrasp com``).

Major-axis sessions: :mod:`comgrasp.analysis.com.axis` (the friction-pivot model of
:mod:`comgrasp.analysis.com.model`, with the sign bracket beside it). Grid sessions:
:mod:`comgrasp.analysis.com.grid` (a 2-D fit inside the sign region, on the object). This
module picks the training trials, the truth and what each estimate needs from the session's
records: the object's extent, its mass and the lift height (the table limit and the d0 prior).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from comgrasp.analysis.com.axis import (
    AxisComEstimate,
    estimate_com_axis,
    sign_bracket,
    theil_sen_batch,
    truth_axis_offset,
)
from comgrasp.analysis.com.grid import (
    GRID_COLUMNS,
    GridComEstimate,
    estimate_com_grid,
    sign_region,
    truth_xy,
)
from comgrasp.analysis.com.model import Geometry, PivotParams

#: Per-trial truth columns of twin sessions: the true CoM in the perceived object frame (the
#: frame the candidates were placed in), metres.
TRUTH_COLUMNS = ("com_x_obj_true_m", "com_y_obj_true_m")

#: The estimates' reasons in plain words, for people: each technical phrase (also kept in
#: the JSON and the report's CoM table) and what it means.
PLAIN_REASONS: dict[str, str] = {
    "no grasp pitched short of a limit: the magnitudes say nothing of the arm": (
        "every grasp either held the object level or let it tip until it touched the table, "
        "so how far it tipped does not tell how far the CoM is from the grasp"
    ),
    "the fit runs to the edge of the object or of d0: the turns do not fix the arm": (
        "the best fit puts the CoM at the very end of the object, so the tilts do not pin "
        "down where it is"
    ),
    "every pitched grasp had one gripper direction: the CoM is fixed along it only": (
        "every grasp that tilted the object had the gripper pointing the same way, so the "
        "CoM is located along that direction only"
    ),
    "too few pitched grasps and no d0 prior (friction torque, mass): not identifiable": (
        "too few grasps tilted the object to locate the CoM without knowing the object's "
        "mass and the gripper's friction"
    ),
    "the pitches contradict the pivot model": (
        "the measured tilts contradict each other: no single CoM position explains them all"
    ),
    "pitch signs disagree about the side of the CoM": (
        "the tilts disagree about which side of the grasps the CoM is on"
    ),
    "the L1 fit did not converge": "the fit did not converge",
}


def plain_reason(reason: str) -> str:
    """An estimate's reason with its technical phrases in plain words."""
    for technical, plain in PLAIN_REASONS.items():
        reason = reason.replace(technical, plain)
    return reason


def _mm(x_m: float | None) -> str:
    """Metres as signed millimetres to 0.1 mm ("+0.0", never "-0.0")."""
    if x_m is None:
        return "-"
    mm = round(1000.0 * x_m, 1)
    return f"{mm + 0.0:+.1f}"


def _frame_text(obj: dict[str, Any] | None) -> str:
    """Where an axis estimate's numbers are measured from, in the object frame."""
    centroid = (obj or {}).get("centroid_m")
    axis = np.asarray((obj or {}).get("major_axis", (1.0, 0.0, 0.0)), dtype=np.float64)
    norm = float(np.sqrt(np.sum(axis * axis))) if axis.shape == (3,) else 0.0
    if centroid is None or norm == 0.0:
        return (
            "along the object's major axis, from the candidates' reference point (the "
            "object's centroid; its place in the object frame is not recorded here)"
        )
    c = [float(v) for v in centroid]
    unit = axis / norm
    if abs(unit[0]) > 0.99:
        along = "the object frame's x axis" + ("" if unit[0] > 0 else " (pointing to -x)")
        return (
            f"along the object's major axis ({along}), from the candidates' reference point "
            f"at x = {_mm(c[0])} mm of the object frame"
        )
    return (
        f"along the object's major axis (direction ({unit[0]:.2f}, {unit[1]:.2f}, "
        f"{unit[2]:.2f}) of the object frame), from the candidates' reference point at "
        f"(x, y) = ({_mm(c[0])}, {_mm(c[1])}) mm of the object frame"
    )


def _truth_text(has: bool, twin: bool, where: str, error: str | None) -> str:
    if not has:
        return "the true CoM is not known (no twin ground truth, no CoM in the object record)"
    source = "the twin's ground truth" if twin else "the object record"
    tail = "" if error is None else f", error {error} (estimate - truth)"
    return f"true CoM ({source}): {where}{tail}"


def _axis_geometry(obj: dict[str, Any] | None) -> tuple[Any, Any] | None:
    """(centroid, unit major axis) of an object record, None where not recorded."""
    centroid = (obj or {}).get("centroid_m")
    axis = np.asarray((obj or {}).get("major_axis", (1.0, 0.0, 0.0)), dtype=np.float64)
    norm = float(np.sqrt(np.sum(axis * axis))) if axis.shape == (3,) else 0.0
    if centroid is None or norm == 0.0:
        return None
    return np.asarray(centroid, dtype=np.float64), axis / norm


def _in_object(offset_m: float | None, obj: dict[str, Any] | None) -> str:
    """An offset along the axis as its place in the object frame, e.g. "x = +42.8 mm"."""
    geo = _axis_geometry(obj)
    if offset_m is None or geo is None:
        return ""
    point = geo[0] + offset_m * geo[1]
    if abs(float(geo[1][0])) > 0.99:
        return f"x = {_mm(float(point[0]))} mm"
    return f"(x, y) = ({_mm(float(point[0]))}, {_mm(float(point[1]))}) mm"


def _at(offset_m: float | None, obj: dict[str, Any] | None) -> str:
    """Signed mm along the axis with the object-frame place beside it."""
    where = _in_object(offset_m, obj)
    return f"{_mm(offset_m)} mm" + (f" (object frame {where})" if where else "")


def _span_at(ends: tuple[float, float], obj: dict[str, Any] | None) -> str:
    lo, hi = _in_object(ends[0], obj), _in_object(ends[1], obj)
    frame = f" (object frame {lo} to {hi.split('= ')[-1]})" if lo and hi else ""
    return f"{_mm(ends[0])} to {_mm(ends[1])} mm{frame}"


def axis_reversed(
    est: AxisComEstimate | GridComEstimate, obj: dict[str, Any] | None
) -> bool | None:
    """Whether the frame the candidates were placed in (the perceived pose) is the object's
    own turned by 180 degrees: the truth in the perceived frame (the trials' truth columns)
    against the record's own CoM. None where either is unknown or the CoM is too near the
    reference point (within 1 mm) to tell."""
    own = (obj or {}).get("com_m")
    if own is None:
        return None
    if isinstance(est, AxisComEstimate):
        geo = _axis_geometry(obj)
        if est.truth_m is None or geo is None:
            return None
        t = (geo[0] + est.truth_m * geo[1])[:2]
    elif est.truth_xy_m is not None:
        t = np.asarray(est.truth_xy_m, dtype=np.float64)
    else:
        return None
    o = np.asarray(own, dtype=np.float64)[:2]
    if float(np.hypot(*o)) < 1e-3:  # at the origin: a turn moves nothing
        return None
    return float(np.hypot(*(t + o))) < float(np.hypot(*(t - o)))


_REVERSED = (
    " The perceived pose is the object's own turned by 180 degrees: the axis (and the object "
    "frame above) points the other way than the object record's, so its signs are reversed "
    "against the record's CoM; the truth above is given in the perceived frame."
)


def describe_estimate(
    name: str,
    est: AxisComEstimate | GridComEstimate,
    *,
    obj: dict[str, Any] | None = None,
    config: dict[str, Any] | None = None,
) -> str:
    """What ``comgrasp com`` prints for one session: the estimate in mm, the frame its
    numbers are in with each figure's place in the object frame beside it, the truth where
    it is known, and whether the perceived axis is reversed, in plain words."""
    twin = isinstance((config or {}).get("twin"), dict)
    reversed_note = _REVERSED if axis_reversed(est, obj) else ""
    if isinstance(est, AxisComEstimate):
        frame = f"Positions in mm {_frame_text(obj)}."
        truth = _truth_text(
            est.truth_m is not None,
            twin,
            _at(est.truth_m, obj),
            None if est.error_m is None else f"{_mm(est.error_m)} mm",
        )
        if est.identifiable:
            ci = "" if est.ci_m is None else f" (interval {_span_at(est.ci_m, obj)})"
            at = f"{_at(est.com_offset_m, obj)}{ci}"
            return f"{name}: CoM along the major axis at {at}; {truth}. {frame}{reversed_note}"
        found: list[str] = []
        if est.bound == "lower":
            found.append(
                f"the directions of the tilts put the CoM above {_at(est.lower_bound_m, obj)}"
            )
        elif est.bound == "upper":
            found.append(
                f"the directions of the tilts put the CoM below {_at(est.upper_bound_m, obj)}"
            )
        elif est.bound == "two-sided":
            found.append(
                f"the directions of the tilts put the CoM between {_at(est.lower_bound_m, obj)} "
                f"and {_at(est.upper_bound_m, obj)}"
            )
        if est.ci_m is not None:
            who = (
                "the pivot model allows"
                if est.interval_source == "pivot model"
                else "the pivot model is contradicted; the tilts' directions on the object allow"
            )
            found.append(f"{who} {_span_at(est.ci_m, obj)}")
        known = "; ".join(found)
        known = f" What is known: {known}." if known else ""
        return (
            f"{name}: CoM along the major axis not located: {plain_reason(est.reason)}."
            f"{known}{_evidence(est)} {truth[0].upper()}{truth[1:]}. {frame}{reversed_note}"
        )

    def pair(p: tuple[float, float] | None) -> str:
        return "-" if p is None else f"({_mm(p[0])}, {_mm(p[1])}) mm"

    def span(p: tuple[float, float] | None) -> str:
        return "-" if p is None else f"{_mm(p[0])} to {_mm(p[1])} mm"

    frame = "Positions in mm of the object frame (the frame the candidates were placed in)."
    truth = _truth_text(
        est.truth_xy_m is not None,
        twin,
        pair(est.truth_xy_m),
        None if est.error_xy_m is None else pair(est.error_xy_m),
    )
    region = ""
    if est.ci_x_m is not None and est.ci_y_m is not None:
        region = f"x {span(est.ci_x_m)}, y {span(est.ci_y_m)}"
    if est.identifiable:
        where = f" (region {region})" if region else ""
        return f"{name}: CoM (x, y) at {pair(est.com_xy_m)}{where}; {truth}. {frame}{reversed_note}"
    known = (
        f" What is known: it lies within x {span(est.ci_x_m)}, y {span(est.ci_y_m)}."
        if region
        else ""
    )
    return (
        f"{name}: CoM (x, y) not located: {plain_reason(est.reason)}.{known} "
        f"{truth[0].upper()}{truth[1:]}. {frame}{reversed_note}"
    )


def _evidence(est: AxisComEstimate) -> str:
    """Which offsets the estimate rests on and how (for the case without an interval)."""
    if est.ci_m is not None:
        return ""
    if not est.offset_classes:
        span = est.offset_range_m
        if est.n == 0 or span is None:
            return " Evidence: no trial with a measured pitch."
        if span[0] == span[1]:
            where = f"all at one offset, {_mm(span[0])} mm"
        else:
            where = f"at offsets from {_mm(span[0])} to {_mm(span[1])} mm"
        return f" Evidence: {est.n} measured trial(s), {where}."
    items = ", ".join(f"{_mm(x)} mm {kind}" for x, kind in est.offset_classes)
    return f" Evidence: {est.n} measured trial(s) at {len(est.offset_classes)} offset(s) ({items})."


__all__ = [
    "GRID_COLUMNS",
    "PLAIN_REASONS",
    "TRUTH_COLUMNS",
    "AxisComEstimate",
    "GridComEstimate",
    "PivotParams",
    "axis_reversed",
    "com_from_trials",
    "describe_estimate",
    "estimate_com_axis",
    "estimate_com_grid",
    "geometry_of",
    "plain_reason",
    "sign_bracket",
    "sign_region",
    "theil_sen_batch",
    "truth_axis_offset",
    "truth_xy",
]


def com_from_trials(
    trials: Any,
    *,
    objects: dict[str, dict[str, Any]] | None = None,
    rng: np.random.Generator,
    n_boot: int = 1000,
    level: float = 0.95,
    configs: dict[str, dict[str, Any]] | None = None,
    model: PivotParams | None = None,
    held_rule: str | None = None,
    height_rule: str | None = None,
) -> list[tuple[str, AxisComEstimate | GridComEstimate]]:
    """One CoM estimate per session of a polars trials table (valid, executed training trials).

    Grid sessions need the columns of :data:`GRID_COLUMNS`; without them the estimate says so.
    Major-axis sessions take the table limit from the object record and the session config
    (:func:`geometry_of`) and, on twin sessions, the d0 prior from the record's ``mass_kg``
    (:func:`_prior_mass`). ``held_rule``: the held / pitched line of the model
    (:data:`comgrasp.analysis.com.model.HELD_RULES`; None: the model's own), without making
    the model the caller's (the d0 prior stays the twin's only); ``height_rule`` likewise
    (:data:`comgrasp.analysis.com.model.HEIGHT_RULES`: ``fit`` fits the grasp line's height
    above the CoM within the object record's height).
    """
    import dataclasses

    import polars as pl

    fit_model = model
    if held_rule is not None:
        fit_model = dataclasses.replace(fit_model or PivotParams(), held_rule=held_rule)
    if height_rule is not None:
        fit_model = dataclasses.replace(fit_model or PivotParams(), height_rule=height_rule)

    from comgrasp.dataset.trialset import has_outcome

    train = (pl.col("phase").fill_null("train") == "train") if "phase" in trials.columns else True
    # validation executes a* only: its trials would weigh the estimate toward a*
    df: pl.DataFrame = trials.filter(has_outcome() & pl.col("is_valid") & train)
    out: list[tuple[str, AxisComEstimate | GridComEstimate]] = []
    for name in trials.get_column("session").unique(maintain_order=True).to_list():
        part = df.filter(pl.col("session") == name)
        obj = (objects or {}).get(str(name))
        com_xy = _truth_columns(part)
        pitch = part.get_column("delta_theta_deg").cast(pl.Float64).fill_null(np.nan).to_numpy()
        if "grid" in set(part.get_column("strategy").to_list()):
            missing = [
                c
                for c in GRID_COLUMNS
                if c not in part.columns or part[c].null_count() == part.height
            ]
            if missing:
                reason = f"grid CoM needs per-trial column(s) {missing}, absent in this table"
                est: AxisComEstimate | GridComEstimate = GridComEstimate(
                    part.height,
                    False,
                    reason,
                    None,
                    None,
                    None,
                    None,
                    None,
                    level,
                    truth_xy(obj, com_xy),
                )
            else:
                arrs = [part[c].cast(pl.Float64).fill_null(np.nan).to_numpy() for c in GRID_COLUMNS]
                est = estimate_com_grid(
                    arrs[0],
                    arrs[1],
                    arrs[2],
                    pitch,
                    rng=rng,
                    n_boot=n_boot,
                    level=level,
                    truth_xy_m=truth_xy(obj, com_xy),
                    footprint_m=_footprint(obj),
                    model=fit_model,
                    mass_kg=_prior_mass(obj, configs, name, model),
                    lift_height_m=_lift(configs, name),
                    height_m=_height(obj),
                )
        else:
            offs = part.get_column("grasp_offset").cast(pl.Float64).fill_null(np.nan).to_numpy()
            est = estimate_com_axis(
                offs,
                pitch,
                rng=rng,
                n_boot=n_boot,
                level=level,
                truth_offset_m=truth_axis_offset(obj, com_xy),
                side_sign=_axis_side(part),
                model=fit_model,
                geometry=geometry_of(obj, (configs or {}).get(str(name))),
                mass_kg=_prior_mass(obj, configs, name, model),
            )
        out.append((str(name), est))
    return out


def _truth_columns(part: Any) -> tuple[float, float] | None:
    """Mean of the trials' truth columns (:data:`TRUTH_COLUMNS`), None where not recorded."""
    import polars as pl

    if not all(c in part.columns for c in TRUTH_COLUMNS):
        return None
    values = [part[c].cast(pl.Float64).fill_null(np.nan).to_numpy() for c in TRUTH_COLUMNS]
    keep = np.isfinite(values[0]) & np.isfinite(values[1])
    if not keep.any():
        return None
    return (float(np.mean(values[0][keep])), float(np.mean(values[1][keep])))


def _footprint(
    obj: dict[str, Any] | None,
) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """((x_min, x_max), (y_min, y_max)) of an object record's ``bounds_m``, None without."""
    bounds = (obj or {}).get("bounds_m")
    if not bounds:
        return None
    lo, hi = bounds
    return ((float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1])))


def _axis_side(part: Any) -> float | None:
    """The pitch convention along the axis from the gripper's direction where recorded: the
    pitch has the sign of the arm (c - p) . x_g, so +1 (dtheta > 0 beyond the CoM) when the
    gripper's x axis points along -offset (cos(yaw) < 0, the twin's), -1 when along it."""
    import polars as pl

    if "grasp_yaw_obj_rad" not in part.columns:
        return None
    yaw = part["grasp_yaw_obj_rad"].cast(pl.Float64).fill_null(np.nan).to_numpy()
    yaw = yaw[np.isfinite(yaw)]
    if not yaw.size:
        return None
    along = float(np.median(np.cos(yaw)))
    return None if abs(along) < 0.5 else -float(np.sign(along))


def _prior_mass(
    obj: dict[str, Any] | None,
    configs: dict[str, dict[str, Any]] | None,
    name: object,
    model: PivotParams | None,
) -> float | None:
    """The object's mass for the d0 prior. The default prior's friction torque
    (``TWIN_FRICTION_TORQUE_NM``) was measured on the twin's gripper and says nothing of a real
    one: without a ``model`` from the caller, only twin sessions get it, and a lab's session is
    estimated from its own turns."""
    twin = isinstance((configs or {}).get(str(name), {}).get("twin"), dict)
    if model is None and not twin:
        return None
    mass = (obj or {}).get("mass_kg")
    return float(mass) if isinstance(mass, (int, float)) and mass > 0 else None


def _height(obj: dict[str, Any] | None) -> float | None:
    """The object's height (its record's ``bounds_m`` z extent), None where unknown."""
    bounds = (obj or {}).get("bounds_m")
    if not bounds or len(bounds[0]) < 3 or len(bounds[1]) < 3:
        return None
    height = float(bounds[1][2]) - float(bounds[0][2])
    return height if height > 0 else None


def _lift(configs: dict[str, dict[str, Any]] | None, name: object) -> float | None:
    twin = (configs or {}).get(str(name), {}).get("twin")
    physics = twin.get("physics") if isinstance(twin, dict) else None
    lift = physics.get("lift_height_m") if isinstance(physics, dict) else None
    return float(lift) if isinstance(lift, (int, float)) and lift > 0 else None


def geometry_of(obj: dict[str, Any] | None, config: dict[str, Any] | None) -> Geometry | None:
    """The table limit's geometry: the object record's ``bounds_m`` projected on its
    ``major_axis`` from ``centroid_m``, and the lift height of the session's config (the
    twin's ``physics.lift_height_m``). None where either is missing."""
    lift = _lift({"s": config} if config else None, "s")
    bounds = (obj or {}).get("bounds_m")
    if lift is None or not bounds:
        return None
    lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
    axis = np.asarray((obj or {}).get("major_axis", (1.0, 0.0, 0.0)), dtype=np.float64)
    norm = float(np.sqrt(np.sum(axis * axis)))
    if lo.shape != (3,) or hi.shape != (3,) or norm == 0.0:
        return None
    centroid = np.asarray((obj or {}).get("centroid_m", (0.0, 0.0, 0.0)), dtype=np.float64)
    corners = np.array([[(lo, hi)[k >> b & 1][b] for b in range(3)] for k in range(8)])
    along = np.sum((corners - centroid) * (axis / norm), axis=1)
    height = float(hi[2] - lo[2])
    return Geometry.along_axis(
        float(along.min()), float(along.max()), float(lift), height if height > 0 else None
    )
