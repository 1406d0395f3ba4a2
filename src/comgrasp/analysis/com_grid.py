"""Centre of mass on the footprint (grid sessions): a 2-D fit inside the pitch signs' region.

The torque about the grasp line gives pitch ~ k ((c - p) . x_g), linear in (k c, k); least
squares gives c = (k c) / k. The interval is the region the pitch signs allow (each trial
pitched beyond the threshold puts the CoM in a half-plane), clipped to the object's
footprint, so it is never wider than the object; an estimate off the object, an empty or an
unbounded region is refused with the reason. docs/learning.md, "CoM", has the rules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from comgrasp.analysis.com.axis import _check_rng, _lst
from comgrasp.analysis.com.model import Geometry, PivotParams, fit_pivot_nd

FloatArray = npt.NDArray[np.float64]

#: Per-trial columns the grid estimate needs (object frame: metres, radians).
GRID_COLUMNS = ("grasp_x_obj_m", "grasp_y_obj_m", "grasp_yaw_obj_rad")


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
    #: The pivot model's dead zone at the fit, and how each distinct grasp entered the model.
    dead_zone_m: float | None = None
    grasp_classes: tuple[str, ...] = ()
    #: Where the region comes from: "pivot model" or, where the model failed, "sign region".
    region: str = ""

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
            "dead_zone_m": self.dead_zone_m,
            "grasp_classes": list(self.grasp_classes),
            "region": self.region,
        }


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
    model: PivotParams | None = None,
    mass_kg: float | None = None,
    lift_height_m: float | None = None,
    side_sign: float = -1.0,
    height_m: float | None = None,
) -> GridComEstimate:
    """CoM (x, y) on the footprint from the pivot model with arm (c - p) . x_g, x_g = (cos yaw,
    sin yaw), fitted to the median pitch of each distinct grasp (point and direction).

    The region is the box of the CoMs the model allows (:func:`fit_pivot_nd`), inside
    ``footprint_m`` (((x_min, x_max), (y_min, y_max)), object frame) when given, so never
    wider than the object; where the model is contradicted, the sign region
    (:func:`sign_region`) instead, with no point. ``side_sign`` -1: the pitch has the sign of
    the arm (c - p) . x_g, the stability pipeline's convention (dtheta = -phi about the TCP
    y axis; the twin's truth follows it on every trial). ``k_deg_per_m`` / ``k_t``: the
    linear torque fit pitch ~ k ((c - p) . x_g), a diagnostic only (a line through the dead
    zone: its sign is not trusted to set the convention). A point
    needs pitched grasps in two gripper directions (or one with the d0 prior, ``mass_kg``).
    ``height_m``: the object's height, the bound of the grasp height the model fits under
    ``PivotParams(height_rule="fit")``. ``rng`` and ``n_boot`` are kept for the signature's
    sake.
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
    info: dict[str, Any] = {"level": level, "truth_xy_m": truth_xy_m}

    def fail(reason: str, k: float | None = None, k_t: float | None = None) -> GridComEstimate:
        return GridComEstimate(n, False, reason, None, None, None, k, k_t, **info)

    if n < 3:
        return fail(f"needs >= 3 trials with pose and measured pitch, has {n}")
    k, k_t = _linear_k(px, py, yaw, y, level)
    side = math.copysign(1.0, side_sign)
    points, dirs, medians = _per_grasp(px, py, yaw, y)
    geometry = None
    if footprint_m is not None and lift_height_m is not None:
        geometry = Geometry.footprint(footprint_m[0], footprint_m[1], lift_height_m)
    fit = fit_pivot_nd(
        points,
        dirs,
        medians,
        side_sign=side,
        params=model if model is not None else PivotParams(),
        geometry=geometry,
        mass_kg=mass_kg,
        bounds_m=None if footprint_m is None else list(footprint_m),
        height_m=height_m,
    )
    info["grasp_classes"] = fit.classes
    if fit.box_m is None:  # the model is contradicted: the signs alone
        region = sign_region(
            px, py, yaw, y, k_sign=-side, threshold_deg=sign_threshold_deg, footprint_m=footprint_m
        )
        if isinstance(region, str):
            return fail(f"{fit.reason}; {region}", k, k_t)
        info.update(region="sign region")
        return GridComEstimate(n, False, fit.reason, None, region[0], region[1], k, k_t, **info)
    box = [
        _clip(b, None if footprint_m is None else footprint_m[i]) for i, b in enumerate(fit.box_m)
    ]
    ci_x, ci_y = box[0], box[1]
    info.update(region="pivot model")
    if fit.point_m is None or ci_x is None or ci_y is None:
        reason = fit.reason or "the model leaves the CoM unbounded on the footprint"
        return GridComEstimate(n, False, reason, None, ci_x, ci_y, k, k_t, **info)
    c = (fit.point_m[0], fit.point_m[1])
    err = None if truth_xy_m is None else (c[0] - truth_xy_m[0], c[1] - truth_xy_m[1])
    return GridComEstimate(
        n, True, "", c, ci_x, ci_y, k, k_t, error_xy_m=err, dead_zone_m=fit.dead_zone_m, **info
    )


def _clip(
    ends: tuple[float | None, float | None], limits: tuple[float, float] | None
) -> tuple[float, float] | None:
    """A box side inside the footprint (None where unbounded and no footprint)."""
    lo, hi = ends
    if limits is not None:
        lo = limits[0] if lo is None else max(lo, limits[0])
        hi = limits[1] if hi is None else min(hi, limits[1])
    return None if lo is None or hi is None else (lo, hi)


def _per_grasp(
    px: FloatArray, py: FloatArray, yaw: FloatArray, pitch: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One (point, direction, median pitch) per distinct grasp (0.1 mm, 1 mrad)."""
    key = np.column_stack([np.round(px * 1e4), np.round(py * 1e4), np.round(yaw * 1e3)])
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    groups = range(int(inverse.max()) + 1)
    points = np.array([[px[inverse == g].mean(), py[inverse == g].mean()] for g in groups])
    angle = np.array([float(np.median(yaw[inverse == g])) for g in groups])
    dirs = np.column_stack([np.cos(angle), np.sin(angle)])
    medians = np.array([float(np.median(pitch[inverse == g])) for g in groups])
    return points, dirs, medians


def _linear_k(
    px: FloatArray, py: FloatArray, yaw: FloatArray, y: FloatArray, level: float
) -> tuple[float | None, float | None]:
    """k and its t of the linear torque fit, None where the design is rank-deficient."""
    design = _grid_design(px, py, yaw)
    sol, _, rank, _ = np.linalg.lstsq(design, y, rcond=None)
    dof = y.size - 3
    if rank < 3 or dof <= 0:
        return None, None
    resid = y - design @ sol
    s2 = float(resid @ resid) / dof
    cov = s2 * np.linalg.inv(design.T @ design)
    k = float(sol[2])
    se_k = math.sqrt(cov[2, 2]) if cov[2, 2] > 0 else 0.0
    return k, (k / se_k if se_k > 0 else (math.inf if k != 0 else 0.0))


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
