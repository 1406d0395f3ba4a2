"""Centre-of-mass estimates from signed in-hand pitch, with bootstrap intervals.

Gravity pulls an off-CoM grasp into a pitch whose sign tells on which side of the grasp the
CoM lies (seed file 000_9de0d789c8269500.txt, 4.3 and 5.2: the stability basin of the
major axis). Major-axis: a robust (Theil-Sen) line of signed ``delta_theta_deg`` against
``grasp_offset``; its zero crossing is the CoM offset. Grid: the torque about the grasp line
gives pitch ~ k ((c - p) . x_g), linear in (k c, k); least squares gives c = (k c) / k.

The axis interval is the *sign bracket*: a grasp that pitched by more than
``sign_threshold_deg`` lies on a known side of the CoM (gravity's torque has the sign of the
lever arm), so the CoM lies between the farthest offset that pitched one way and the nearest
that pitched the other. It rests on that physical monotonicity only, not on a line through a
dead zone (the bootstrap of the crossing is kept as ``bootstrap_ci_m``: it measures sampling
noise and misses the model's bias; docs/stability.md, "CoM", has the calibration). Where
only one side was seen, the bracket is a one-sided bound.

Not identifiable (no point estimate, a reason instead) when there are too few trials or
offsets, when the slope / k is not significantly non-zero at the chosen level, when the
crossing lies outside the sampled offsets (extrapolation: a one-sided bound may still be
given), when no trial pitched both ways, when the grid trials used one gripper direction
only, or when a grid interval is wider than the object.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats as sps

FloatArray = npt.NDArray[np.float64]

#: Per-trial columns the grid estimate needs (object frame: metres, radians).
GRID_COLUMNS = ("grasp_x_obj_m", "grasp_y_obj_m", "grasp_yaw_obj_rad")


@dataclass(frozen=True, slots=True)
class AxisComEstimate:
    """CoM along the major axis (metres from the candidates' reference point)."""

    n: int
    identifiable: bool
    reason: str
    com_offset_m: float | None
    ci_m: tuple[float, float] | None
    crossing_m: float | None
    slope_deg_per_m: float | None
    slope_ci: tuple[float, float] | None
    intercept_deg: float | None
    offset_range_m: tuple[float, float] | None
    level: float = 0.95
    truth_m: float | None = None
    error_m: float | None = None
    #: Sign bracket: the CoM lies above ``lower_bound_m`` and below ``upper_bound_m`` (None:
    #: that side was not seen); ``bound`` is "two-sided", "lower", "upper" or "none".
    lower_bound_m: float | None = None
    upper_bound_m: float | None = None
    bound: str = "none"
    bootstrap_ci_m: tuple[float, float] | None = None

    def to_json(self) -> dict[str, Any]:
        """Plain dict for ``comgrasp com --json``."""
        return {
            "kind": "axis",
            "bound": self.bound,
            "lower_bound_m": self.lower_bound_m,
            "upper_bound_m": self.upper_bound_m,
            "bootstrap_ci_m": _lst(self.bootstrap_ci_m),
            "n": self.n,
            "identifiable": self.identifiable,
            "reason": self.reason,
            "com_offset_m": self.com_offset_m,
            "ci_m": _lst(self.ci_m),
            "crossing_m": self.crossing_m,
            "slope_deg_per_m": self.slope_deg_per_m,
            "slope_ci": _lst(self.slope_ci),
            "intercept_deg": self.intercept_deg,
            "offset_range_m": _lst(self.offset_range_m),
            "level": self.level,
            "truth_m": self.truth_m,
            "error_m": self.error_m,
        }


@dataclass(frozen=True, slots=True)
class GridComEstimate:
    """CoM (x, y) on the footprint, object frame, metres."""

    n: int
    identifiable: bool
    reason: str
    com_xy_m: tuple[float, float] | None
    ci_x_m: tuple[float, float] | None
    ci_y_m: tuple[float, float] | None
    k_deg_per_m: float | None
    k_t: float | None
    level: float = 0.95
    truth_xy_m: tuple[float, float] | None = None
    error_xy_m: tuple[float, float] | None = None

    def to_json(self) -> dict[str, Any]:
        """Plain dict for ``comgrasp com --json``."""
        return {
            "kind": "grid",
            "n": self.n,
            "identifiable": self.identifiable,
            "reason": self.reason,
            "com_xy_m": _lst(self.com_xy_m),
            "ci_x_m": _lst(self.ci_x_m),
            "ci_y_m": _lst(self.ci_y_m),
            "k_deg_per_m": self.k_deg_per_m,
            "k_t": self.k_t,
            "level": self.level,
            "truth_xy_m": _lst(self.truth_xy_m),
            "error_xy_m": _lst(self.error_xy_m),
        }


def _lst(p: tuple[float, float] | None) -> list[float] | None:
    return None if p is None else [float(p[0]), float(p[1])]


def _check_rng(rng: object) -> None:
    if not isinstance(rng, np.random.Generator):
        msg = f"rng must be a numpy.random.Generator, got {type(rng).__name__}"
        raise TypeError(msg)


def theil_sen_batch(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Theil-Sen slope and intercept of each row of (B, N) samples.

    Slope = median of pairwise slopes over pairs with distinct x; intercept = median(y) -
    slope * median(x) (scipy's ``theilslopes`` default). NaN where no pair has distinct x.
    """
    n = x.shape[1]
    i, j = np.triu_indices(n, 1)
    dx = x[:, j] - x[:, i]
    dy = y[:, j] - y[:, i]
    with np.errstate(invalid="ignore", divide="ignore"):
        slopes = np.where(dx != 0, dy / np.where(dx != 0, dx, 1.0), np.nan)
    ok = np.any(~np.isnan(slopes), axis=1)
    slope = np.full(x.shape[0], np.nan)
    if ok.any():
        slope[ok] = np.nanmedian(slopes[ok], axis=1)
    intercept = np.median(y, axis=1) - slope * np.median(x, axis=1)
    return slope, intercept


def estimate_com_axis(
    offset_m: npt.ArrayLike,
    delta_theta_deg: npt.ArrayLike,
    *,
    rng: np.random.Generator,
    n_boot: int = 1000,
    level: float = 0.95,
    truth_offset_m: float | None = None,
    sign_threshold_deg: float = 2.0,
    side_sign: float = 1.0,
) -> AxisComEstimate:
    """CoM offset along the major axis inside the sign bracket, which is the interval (a
    one-sided bound where only one side pitched): the zero of the median signed pitch
    interpolated between the bracket's two offsets.

    Trials with NaN pitch (unmeasured: drops, flagged faces) or NaN offset are left out. A
    trial with |pitch| > ``sign_threshold_deg`` tells the CoM's side; which sign means which
    side follows the Theil-Sen slope where it is significant, else ``side_sign`` (+1:
    dtheta > 0 beyond the CoM along +offset, the twin's convention). ``crossing_m`` is the
    Theil-Sen line's zero crossing, ``bootstrap_ci_m`` its percentile bootstrap (``n_boot``
    draws from ``rng``): both kept for comparison, both biased by the dead zone.
    """
    _check_rng(rng)
    if n_boot < 10:
        msg = f"n_boot must be >= 10, got {n_boot}"
        raise ValueError(msg)
    if not (0.0 < level < 1.0):
        msg = f"level must lie in (0, 1), got {level}"
        raise ValueError(msg)
    x_all = np.asarray(offset_m, dtype=np.float64).ravel()
    y_all = np.asarray(delta_theta_deg, dtype=np.float64).ravel()
    if x_all.shape != y_all.shape:
        msg = f"offset_m and delta_theta_deg differ in length: {x_all.size} vs {y_all.size}"
        raise ValueError(msg)
    keep = np.isfinite(x_all) & np.isfinite(y_all)
    x, y = x_all[keep], y_all[keep]
    n = int(x.size)

    bracket: dict[str, Any] = {}

    def fail(reason: str, **kw: Any) -> AxisComEstimate:
        rng_m = (float(x.min()), float(x.max())) if n else None
        return AxisComEstimate(
            **bracket,
            n=n,
            identifiable=False,
            reason=reason,
            com_offset_m=None,
            ci_m=None,
            crossing_m=kw.get("crossing"),
            slope_deg_per_m=kw.get("slope"),
            slope_ci=kw.get("slope_ci"),
            intercept_deg=kw.get("intercept"),
            offset_range_m=rng_m,
            level=level,
            truth_m=truth_offset_m,
        )

    if n < 3:
        return fail(f"needs >= 3 trials with a measured pitch, has {n}")
    if np.unique(x).size < 2:
        return fail("needs trials at >= 2 distinct offsets")
    res = sps.theilslopes(y, x, alpha=level)
    slope, intercept = float(res.slope), float(res.intercept)
    slope_ci = (float(res.low_slope), float(res.high_slope))
    crossing = -intercept / slope if slope != 0.0 else None
    info: dict[str, Any] = {
        "slope": slope,
        "slope_ci": slope_ci,
        "intercept": intercept,
        "crossing": crossing,
    }
    significant = slope_ci[0] > 0.0 or slope_ci[1] < 0.0
    bracket.update(
        sign_bracket(
            x,
            y,
            threshold_deg=sign_threshold_deg,
            side_sign=math.copysign(1.0, slope) if significant else side_sign,
        )
    )
    at_bounds = bracket.pop("_pitches")
    lower, upper = bracket["lower_bound_m"], bracket["upper_bound_m"]
    if lower is not None and upper is not None and lower >= upper:
        bracket.update(lower_bound_m=None, upper_bound_m=None, bound="none")
        return fail("pitch signs disagree about the side of the CoM", **info)
    if not significant or crossing is None:
        return fail("slope of pitch against offset not significantly non-zero", **info)
    lo_x, hi_x = float(x.min()), float(x.max())
    if not (lo_x <= crossing <= hi_x):
        return fail(
            f"zero crossing {crossing:.4f} m outside the sampled offsets "
            f"[{lo_x:.4f}, {hi_x:.4f}] m",
            **info,
        )
    if bracket["bound"] != "two-sided":
        return fail(
            f"trials pitched to one side of the CoM only ({bracket['bound']} bound)", **info
        )
    crossings = _bootstrap_axis(x, y, rng=rng, n_boot=n_boot)
    tail = (1.0 - level) / 2.0 * 100.0
    boot = (float(np.percentile(crossings, tail)), float(np.percentile(crossings, 100.0 - tail)))
    ci = (float(lower), float(upper))
    # Between the two offsets known to lie on either side, the lever arm changes sign: the
    # median pitches there, interpolated linearly, put the CoM where the arm is zero. Offsets
    # in between that held (the friction's dead zone) carry no magnitude and are not used.
    p_lo, p_hi = at_bounds
    estimate = ci[0] + (ci[1] - ci[0]) * p_lo / (p_lo + p_hi)
    return AxisComEstimate(
        **bracket,
        bootstrap_ci_m=boot,
        n=n,
        identifiable=True,
        reason="",
        com_offset_m=estimate,
        ci_m=ci,
        crossing_m=crossing,
        slope_deg_per_m=slope,
        slope_ci=slope_ci,
        intercept_deg=intercept,
        offset_range_m=(lo_x, hi_x),
        level=level,
        truth_m=truth_offset_m,
        error_m=None if truth_offset_m is None else estimate - truth_offset_m,
    )


def sign_bracket(
    offset_m: FloatArray, pitch_deg: FloatArray, *, threshold_deg: float, side_sign: float
) -> dict[str, Any]:
    """Bounds on the CoM from the pitch signs alone (finite values only).

    Per distinct offset, the median of ``side_sign`` * pitch (so a stray trial cannot move a
    bound): below -threshold, the offset lies before the CoM (a lower bound); above
    +threshold, beyond it (an upper bound). The bounds are the tightest such offsets.
    """
    if not threshold_deg >= 0.0:
        msg = f"sign_threshold_deg must be >= 0, got {threshold_deg}"
        raise ValueError(msg)
    levels, inverse = np.unique(offset_m, return_inverse=True)
    signed = np.array(
        [float(np.median(side_sign * pitch_deg[inverse == i])) for i in range(levels.size)]
    )
    before = np.flatnonzero(signed < -threshold_deg)
    beyond = np.flatnonzero(signed > threshold_deg)
    lower = float(levels[before[-1]]) if before.size else None
    upper = float(levels[beyond[0]]) if beyond.size else None
    pitches = (
        abs(float(signed[before[-1]])) if before.size else None,
        abs(float(signed[beyond[0]])) if beyond.size else None,
    )
    kind = {(True, True): "two-sided", (True, False): "lower", (False, True): "upper"}.get(
        (lower is not None, upper is not None), "none"
    )
    return {"lower_bound_m": lower, "upper_bound_m": upper, "bound": kind, "_pitches": pitches}


def _bootstrap_axis(
    x: FloatArray, y: FloatArray, *, rng: np.random.Generator, n_boot: int
) -> FloatArray:
    n = x.size
    pairs = n * (n - 1) // 2
    per_chunk = max(1, min(n_boot, 4_000_000 // max(pairs, 1)))
    out: list[FloatArray] = []
    done = 0
    while done < n_boot:
        b = min(per_chunk, n_boot - done)
        idx = rng.integers(0, n, size=(b, n))
        slope, intercept = theil_sen_batch(x[idx], y[idx])
        with np.errstate(invalid="ignore", divide="ignore"):
            out.append(-intercept / slope)
        done += b
    crossings = np.concatenate(out)
    return crossings[np.isfinite(crossings)]


def estimate_com_grid(
    grasp_x_obj_m: npt.ArrayLike,
    grasp_y_obj_m: npt.ArrayLike,
    grasp_yaw_obj_rad: npt.ArrayLike,
    delta_theta_deg: npt.ArrayLike,
    *,
    rng: np.random.Generator,
    n_boot: int = 1000,
    level: float = 0.95,
    truth_xy_m: tuple[float, float] | None = None,
    footprint_m: tuple[tuple[float, float], tuple[float, float]] | None = None,
    sign_threshold_deg: float = 2.0,
) -> GridComEstimate:
    """CoM (x, y) on the footprint from pitch ~ k ((c - p) . x_g), x_g = (cos yaw, sin yaw).

    Least squares of pitch on [x_g, -(p . x_g)] gives (k c, k). The interval is the 2-D sign
    bracket (:func:`sign_region`): the box around the CoMs that every trial pitched by more
    than ``sign_threshold_deg`` allows, inside ``footprint_m`` (((x_min, x_max), (y_min,
    y_max)), object frame) when given. The point is the fit where the region allows it, else
    the region's deepest point. Needs two or more gripper directions; an estimate off the
    object, an empty region or an unbounded one is refused with the reason. ``rng`` and
    ``n_boot`` are kept for the signature's sake (no bootstrap: it missed the dead zone's bias).
    """
    _check_rng(rng)
    if n_boot < 10:
        msg = f"n_boot must be >= 10, got {n_boot}"
        raise ValueError(msg)
    cols = [np.asarray(a, dtype=np.float64).ravel() for a in (grasp_x_obj_m, grasp_y_obj_m)]
    yaw = np.asarray(grasp_yaw_obj_rad, dtype=np.float64).ravel()
    pitch = np.asarray(delta_theta_deg, dtype=np.float64).ravel()
    if not (cols[0].size == cols[1].size == yaw.size == pitch.size):
        msg = "grasp_x_obj_m, grasp_y_obj_m, grasp_yaw_obj_rad, delta_theta_deg differ in length"
        raise ValueError(msg)
    keep = np.isfinite(cols[0]) & np.isfinite(cols[1]) & np.isfinite(yaw) & np.isfinite(pitch)
    px, py, yaw, y = cols[0][keep], cols[1][keep], yaw[keep], pitch[keep]
    n = int(y.size)

    def fail(reason: str, k: float | None = None, k_t: float | None = None) -> GridComEstimate:
        return GridComEstimate(n, False, reason, None, None, None, k, k_t, level, truth_xy_m)

    if n < 6:
        # three unknowns: fewer than three residual degrees of freedom leave the bootstrap
        # resampling an (almost) exact fit, whose interval collapses around any value
        return fail(f"needs >= 6 trials with pose and measured pitch, has {n}")
    design = _grid_design(px, py, yaw)
    sol, _, rank, _ = np.linalg.lstsq(design, y, rcond=None)
    if rank < 3:
        return fail("all grasps share one gripper direction: the CoM is not identifiable in 2-D")
    resid = y - design @ sol
    dof = n - 3
    s2 = float(resid @ resid) / dof if dof > 0 else math.nan
    cov = s2 * np.linalg.inv(design.T @ design)
    k = float(sol[2])
    se_k = math.sqrt(cov[2, 2]) if cov[2, 2] > 0 else 0.0
    k_t = k / se_k if se_k > 0 else (math.inf if k != 0 else 0.0)
    t_crit = float(sps.t.ppf(0.5 + level / 2.0, max(dof, 1)))
    if not abs(k_t) > t_crit:
        return fail("pitch does not depend significantly on the grasp point (k ~ 0)", k, k_t)
    c = (float(sol[0] / k), float(sol[1] / k))
    region = sign_region(
        px,
        py,
        yaw,
        y,
        k_sign=math.copysign(1.0, k),
        threshold_deg=sign_threshold_deg,
        footprint_m=footprint_m,
    )
    if isinstance(region, str):
        return fail(region, k, k_t)
    ci_x, ci_y, centre = region
    if not (ci_x[0] <= c[0] <= ci_x[1] and ci_y[0] <= c[1] <= ci_y[1]):
        c = centre  # the fit lies where the signs forbid: the region's deepest point instead
    if footprint_m is not None:
        for name, value, (lo, hi) in (("x", c[0], footprint_m[0]), ("y", c[1], footprint_m[1])):
            if not (lo <= value <= hi):
                return fail(
                    f"estimate {name} = {value:+.4f} m lies off the object "
                    f"[{lo:+.4f}, {hi:+.4f}] m",
                    k,
                    k_t,
                )
    err = None if truth_xy_m is None else (c[0] - truth_xy_m[0], c[1] - truth_xy_m[1])
    return GridComEstimate(
        n=n,
        identifiable=True,
        reason="",
        com_xy_m=c,
        ci_x_m=ci_x,
        ci_y_m=ci_y,
        k_deg_per_m=k,
        k_t=k_t,
        level=level,
        truth_xy_m=truth_xy_m,
        error_xy_m=err,
    )


def sign_region(
    px: FloatArray,
    py: FloatArray,
    yaw: FloatArray,
    pitch_deg: FloatArray,
    *,
    k_sign: float,
    threshold_deg: float,
    footprint_m: tuple[tuple[float, float], tuple[float, float]] | None,
) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]] | str:
    """Box (x, y) and deepest point of the CoMs the pitch signs allow, or why there are none.

    A trial pitched by more than ``threshold_deg`` has k_sign * pitch of the sign of its lever
    arm (c - p) . x_g: a half-plane for c. Linear programs give the extremes of x and y over
    the half-planes (and the footprint) and the centre of the largest inscribed circle.
    """
    from scipy.optimize import linprog

    keep = np.abs(pitch_deg) > threshold_deg
    if not keep.any():
        return "no trial pitched beyond the sign threshold: no side of the CoM seen"
    gx, gy = np.cos(yaw[keep]), np.sin(yaw[keep])
    side = k_sign * np.sign(pitch_deg[keep])
    # side * ((c - p) . g) >= 0  <=>  -side * (g . c) <= -side * (p . g)
    a_ub = np.stack([-side * gx, -side * gy], axis=1)
    b_ub = -side * (px[keep] * gx + py[keep] * gy)
    bounds = [(None, None), (None, None)] if footprint_m is None else list(footprint_m)
    box: list[tuple[float, float]] = []
    for axis in (0, 1):
        ends = []
        for direction in (1.0, -1.0):
            cost = np.zeros(2)
            cost[axis] = direction
            res = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
            if res.status == 2:
                where = "" if footprint_m is None else " on the object"
                return f"the pitch signs disagree: no CoM{where} is on the side every trial says"
            if res.status == 3:
                return f"the pitch signs leave the CoM unbounded in {'xy'[axis]}"
            if res.status != 0:
                return f"the sign region could not be computed ({res.message})"
            ends.append(float(res.x[axis]))
        box.append((min(ends), max(ends)))
    norms = np.hypot(a_ub[:, 0], a_ub[:, 1])
    cheb = linprog(
        [0.0, 0.0, -1.0],
        A_ub=np.column_stack([a_ub, norms]),
        b_ub=b_ub,
        bounds=[*bounds, (0.0, None)],
        method="highs",
    )
    centre = (
        (float(cheb.x[0]), float(cheb.x[1]))
        if cheb.status == 0
        else (sum(box[0]) / 2.0, sum(box[1]) / 2.0)
    )
    return box[0], box[1], centre


def _grid_design(px: FloatArray, py: FloatArray, yaw: FloatArray) -> FloatArray:
    gx, gy = np.cos(yaw), np.sin(yaw)
    return np.stack([gx, gy, -(px * gx + py * gy)], axis=1)


#: Per-trial truth columns of twin sessions: the true CoM in the perceived object frame (the
#: frame the candidates were placed in), metres.
TRUTH_COLUMNS = ("com_x_obj_true_m", "com_y_obj_true_m")


def truth_axis_offset(
    obj: dict[str, Any] | None, com_xy_m: tuple[float, float] | None = None
) -> float | None:
    """Ground-truth CoM offset along the major axis from a ``comgrasp.object`` record.

    With ``com_xy_m`` (the true CoM in the perceived object frame, from the trials' truth
    columns) it is projected on ``major_axis`` relative to ``centroid_m``: the offset along
    the axis the candidates were really placed on, whichever way the pose was perceived.
    Else ``com_axis_offset_m`` if given; else ``com_m`` projected the same way.
    """
    if not obj:
        return None
    axis = np.asarray(obj.get("major_axis", (1.0, 0.0, 0.0)), dtype=np.float64)
    centroid = np.asarray(obj.get("centroid_m", (0.0, 0.0, 0.0)), dtype=np.float64)
    norm = float(np.linalg.norm(axis))
    if norm == 0.0:
        return None
    com = obj.get("com_m")
    if com_xy_m is not None:
        z = float(np.asarray(com, dtype=np.float64).ravel()[2]) if com is not None else 0.0
        point = np.array([com_xy_m[0], com_xy_m[1], z])
        return float((point - centroid) @ (axis / norm))
    if obj.get("com_axis_offset_m") is not None:
        return float(obj["com_axis_offset_m"])
    if com is None:
        return None
    return float((np.asarray(com, dtype=np.float64) - centroid) @ (axis / norm))


def truth_xy(
    obj: dict[str, Any] | None, com_xy_m: tuple[float, float] | None = None
) -> tuple[float, float] | None:
    """Ground-truth CoM (x, y) in the object frame: the trials' truth columns where recorded
    (``com_xy_m``, the perceived frame the grasp points are in), else the object record."""
    if com_xy_m is not None:
        return com_xy_m
    if not obj or obj.get("com_m") is None:
        return None
    com = np.asarray(obj["com_m"], dtype=np.float64).ravel()
    return (float(com[0]), float(com[1]))


__all__ = [
    "GRID_COLUMNS",
    "TRUTH_COLUMNS",
    "AxisComEstimate",
    "GridComEstimate",
    "estimate_com_axis",
    "estimate_com_grid",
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
) -> list[tuple[str, AxisComEstimate | GridComEstimate]]:
    """One CoM estimate per session of a polars trials table (valid, executed training trials).

    Grid sessions need the columns of :data:`GRID_COLUMNS`; without them the estimate says so.
    """
    import polars as pl

    from comgrasp.analysis.trial_tables import has_outcome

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
