"""Centre of mass along the major axis: the sign bracket and the friction-pivot model.

Gravity pulls an off-CoM grasp into a pitch whose sign tells on which side of the grasp the
CoM lies and whose magnitude tells how far (seed file 000_9de0d789c8269500.txt, 4.3 and 5.2;
:mod:`comgrasp.analysis.com.model` for the pivot model). The estimate and its interval come
from that model (``ci_m``); the *sign bracket* (``lower_bound_m`` / ``upper_bound_m``: the
farthest offsets that pitched either way) rests on the signs alone and is kept beside it, a
one-sided bound where only one side pitched. The Theil-Sen line of pitch against offset
(``crossing_m``, its bootstrap ``bootstrap_ci_m``) is kept for comparison: a line through a
dead zone is biased, and its bootstrap measures sampling noise, not that bias.

Not identifiable (no point, a reason instead) with fewer than 2 measured trials or 2
offsets, when the pitch signs disagree, when no offset pitched short of a limit (held or
stopped by the table: the magnitudes say nothing of the arm), or with one pitched offset and
no d0 prior. docs/stability.md, "CoM", has the calibration against the twin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats as sps

from comgrasp.analysis.com.model import Geometry, PivotParams, fit_pivot

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class AxisComEstimate:
    """CoM along the major axis (metres from the candidates' reference point).

    ``ci_m`` is the pivot model's interval within the sign bracket (``model_bounds_m``: its
    ends, None where unbounded); ``offset_classes`` says how each offset entered the model.
    """

    n: int
    identifiable: bool
    reason: str
    com_offset_m: float | None = None
    ci_m: tuple[float, float] | None = None
    crossing_m: float | None = None
    slope_deg_per_m: float | None = None
    slope_ci: tuple[float, float] | None = None
    intercept_deg: float | None = None
    offset_range_m: tuple[float, float] | None = None
    level: float = 0.95
    truth_m: float | None = None
    error_m: float | None = None
    #: Sign bracket: the CoM lies above ``lower_bound_m`` and below ``upper_bound_m`` (None:
    #: that side was not seen); ``bound`` is "two-sided", "lower", "upper" or "none".
    lower_bound_m: float | None = None
    upper_bound_m: float | None = None
    bound: str = "none"
    bootstrap_ci_m: tuple[float, float] | None = None
    model_bounds_m: tuple[float | None, float | None] | None = None
    dead_zone_m: float | None = None
    offset_classes: tuple[tuple[float, str], ...] = ()
    #: Where ``ci_m`` comes from: the pivot model, or (the model contradicted) the sign
    #: bracket inside the object's extent.
    interval_source: str = "pivot model"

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
            **(
                {} if self.interval_source == "pivot model" else {"interval_source": "sign bracket"}
            ),
            "model_bounds_m": None if self.model_bounds_m is None else list(self.model_bounds_m),
            "dead_zone_m": self.dead_zone_m,
            "offset_classes": [[x, k] for x, k in self.offset_classes],
            "crossing_m": self.crossing_m,
            "slope_deg_per_m": self.slope_deg_per_m,
            "slope_ci": _lst(self.slope_ci),
            "intercept_deg": self.intercept_deg,
            "offset_range_m": _lst(self.offset_range_m),
            "level": self.level,
            "truth_m": self.truth_m,
            "error_m": self.error_m,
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
    side_sign: float | None = None,
    model: PivotParams | None = None,
    geometry: Geometry | None = None,
    mass_kg: float | None = None,
) -> AxisComEstimate:
    """CoM offset along the major axis from the pivot model fitted to the median signed pitch
    of each offset (``model``, default :class:`PivotParams`; ``geometry`` for the table limit,
    ``mass_kg`` for the d0 prior), with the sign bracket beside it.

    Trials with NaN pitch (unmeasured: drops, flagged faces) or NaN offset are left out. A
    trial with |pitch| > ``sign_threshold_deg`` tells the CoM's side; which sign means which
    side is ``side_sign`` (+1: dtheta > 0 beyond the CoM along +offset; the caller knows it
    from the gripper's direction, :func:`comgrasp.analysis.com.estimate.com_from_trials`), else the
    Theil-Sen slope's sign where it is significant, else +1 (the twin's convention).
    ``crossing_m`` is the Theil-Sen line's zero crossing, ``bootstrap_ci_m`` its percentile
    bootstrap (``n_boot`` draws from ``rng``): both kept for comparison, both biased by the
    dead zone.
    ``level`` is reported; the model interval's width comes from the model's tolerance.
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
    info: dict[str, Any] = {"n": n, "level": level, "truth_m": truth_offset_m}
    if n:
        info["offset_range_m"] = (float(x.min()), float(x.max()))

    def result(reason: str, **kw: Any) -> AxisComEstimate:
        fields = {**info, **kw}
        point = fields.get("com_offset_m")
        if point is not None and truth_offset_m is not None:
            fields["error_m"] = point - truth_offset_m
        return AxisComEstimate(identifiable=point is not None, reason=reason, **fields)

    if n < 2:
        return result(f"needs >= 2 trials with a measured pitch, has {n}")
    if np.unique(x).size < 2:
        return result("needs trials at >= 2 distinct offsets")
    res = sps.theilslopes(y, x, alpha=level)
    slope, intercept = float(res.slope), float(res.intercept)
    slope_ci = (float(res.low_slope), float(res.high_slope))
    crossing = -intercept / slope if slope != 0.0 else None
    info.update(
        slope_deg_per_m=slope, slope_ci=slope_ci, intercept_deg=intercept, crossing_m=crossing
    )
    significant = slope_ci[0] > 0.0 or slope_ci[1] < 0.0
    if side_sign is not None:
        side = math.copysign(1.0, side_sign)
    else:
        side = math.copysign(1.0, slope) if significant else 1.0
    bracket = sign_bracket(x, y, threshold_deg=sign_threshold_deg, side_sign=side)
    bracket.pop("_pitches")
    lower, upper = bracket["lower_bound_m"], bracket["upper_bound_m"]
    if lower is not None and upper is not None and lower >= upper:
        info.update(bound="none")
        return result("pitch signs disagree about the side of the CoM")
    info.update(bracket)
    if crossing is not None and significant:
        crossings = _bootstrap_axis(x, y, rng=rng, n_boot=n_boot)
        if crossings.size:
            tail = (1.0 - level) / 2.0 * 100.0
            info["bootstrap_ci_m"] = (
                float(np.percentile(crossings, tail)),
                float(np.percentile(crossings, 100.0 - tail)),
            )
    levels, inverse = np.unique(x, return_inverse=True)
    medians = np.array([float(np.median(y[inverse == i])) for i in range(levels.size)])
    fit = fit_pivot(
        levels,
        medians,
        side_sign=side,
        params=model if model is not None else PivotParams(),
        geometry=geometry,
        mass_kg=mass_kg,
    )
    info["offset_classes"] = tuple(zip(levels.tolist(), fit.classes, strict=True))
    if fit.interval_m is not None:
        lo, hi = fit.interval_m
        lo = lower if lo is None else (lo if lower is None else max(lo, lower))
        hi = upper if hi is None else (hi if upper is None else min(hi, upper))
        if lo is not None and hi is not None:
            info["ci_m"] = (lo, hi)
        info["model_bounds_m"] = (lo, hi)
    if "ci_m" not in info and geometry is not None:
        # the model is contradicted: the signs alone, inside the object's extent
        ext = geometry.bounds()[0]
        lo = ext[0] if lower is None else max(lower, ext[0])
        hi = ext[1] if upper is None else min(upper, ext[1])
        if lo < hi and (lower is not None or upper is not None):
            info["ci_m"] = (lo, hi)
            info["interval_source"] = "sign bracket"
    if fit.point_m is None:
        return result(fit.reason)
    point = fit.point_m[0]
    ci = info.get("ci_m")
    if ci is not None:
        point = min(max(point, ci[0]), ci[1])
    return result("", com_offset_m=point, dead_zone_m=fit.dead_zone_m)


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
