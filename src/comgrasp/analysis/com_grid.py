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
from scipy import stats as sps

from comgrasp.analysis.com_axis import _check_rng, _lst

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
