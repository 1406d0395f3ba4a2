"""The friction-limited pivot: what a pitch's magnitude says about the lever arm.

A grasp at distance |d| from the CoM along the major axis holds while the pads' friction
torque tau exceeds gravity's, m g |d| cos(theta): inside the dead zone |d| <= d0 = tau / (m g)
the object stays (the pitch is the pads' creep, a degree or less); beyond it the object turns
until m g |d| cos(theta) = tau, i.e. |d| = d0 / cos(theta). Two limits end that relation: the
far end of the object meets the table (sin(theta) = lift height / distance to that end: the
pitch then only says |d| >= d0 / cos(theta)), and at large turns the relation no longer fits
the twin (above ``max_deg`` a pitch is a sign only). docs/stability.md, "CoM", has the check
of this model against the twin's ground truth.

Every distinct offset gives linear constraints on (c, d0), the CoM offset and the dead zone;
``rel_tol`` and ``abs_tol_m`` are the model's error measured on the twin. The interval is the
range of c over all (c, d0) that satisfy them (linear programs); the point is the L1 fit of
the pitched offsets' equations, with a prior on d0 (from the friction torque and the mass)
where one is given. Seed file 000_9de0d789c8269500.txt, 4.3 and 5.2, for the basin itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog

FloatArray = npt.NDArray[np.float64]

#: Gravity (m/s^2) for d0 = tau / (m g).
G_MPS2 = 9.81
#: The twin gripper's friction torque about the grasp line (N m), measured on twin sessions
#: of known CoM (seeds 21-23 of the study in docs/stability.md, none of the tests' seeds).
TWIN_FRICTION_TORQUE_NM = 0.040


@dataclass(frozen=True, slots=True)
class PivotParams:
    """Constants of the model and of its tolerance (degrees, metres, newton metres)."""

    held_deg: float = 2.0
    max_deg: float = 45.0
    table_margin_deg: float = 5.0
    rel_tol: float = 0.12
    abs_tol_m: float = 0.002
    friction_torque_nm: float | None = TWIN_FRICTION_TORQUE_NM
    torque_rel_tol: float = 0.2

    def __post_init__(self) -> None:
        for name in ("held_deg", "max_deg", "table_margin_deg", "abs_tol_m", "torque_rel_tol"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                msg = f"PivotParams.{name} must be >= 0 and finite, got {value}"
                raise ValueError(msg)
        if not (0.0 <= self.rel_tol < 1.0):
            msg = f"PivotParams.rel_tol must lie in [0, 1), got {self.rel_tol}"
            raise ValueError(msg)
        if not self.held_deg < self.max_deg < 90.0:
            msg = f"PivotParams needs held_deg < max_deg < 90, got {self.held_deg}, {self.max_deg}"
            raise ValueError(msg)
        tau = self.friction_torque_nm
        if tau is not None and not (math.isfinite(tau) and tau > 0.0):
            msg = f"PivotParams.friction_torque_nm must be positive or None, got {tau}"
            raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class Geometry:
    """What the table limit needs: the object's extent along the axis, relative to the
    candidates' reference point (either way round: a pose perceived turned by 180 degrees
    swaps the ends, so the longer reach is taken), and the lift height."""

    axis_min_m: float
    axis_max_m: float
    lift_height_m: float

    def table_deg(self, offset_m: float, toward: float) -> float:
        """Smallest turn at which an end on side ``toward`` (+1 / -1) meets the table."""
        ends = (
            (self.axis_max_m, -self.axis_min_m)
            if toward > 0
            else (-self.axis_min_m, self.axis_max_m)
        )
        reach = max(ends[0] - toward * offset_m, ends[1] - toward * offset_m)
        if reach <= self.lift_height_m:
            return 90.0
        return math.degrees(math.asin(self.lift_height_m / reach))


@dataclass(frozen=True, slots=True)
class PivotFit:
    """Interval, point and the classes of the offsets (``held``, ``pitched``, ``limited``)."""

    interval_m: tuple[float | None, float | None] | None
    point_m: float | None
    dead_zone_m: float | None
    classes: tuple[str, ...]
    reason: str


def classify(
    pitch_deg: FloatArray,
    offsets: FloatArray,
    toward: FloatArray,
    params: PivotParams,
    geometry: Geometry | None,
) -> list[str]:
    """``held`` (in the dead zone), ``pitched`` (|d| = d0 / cos), ``limited`` (a bound only)."""
    out = []
    for p, x, s in zip(np.abs(pitch_deg), offsets, toward, strict=True):
        if p <= params.held_deg:
            out.append("held")
        elif p > params.max_deg or (
            geometry is not None
            and p >= geometry.table_deg(float(x), float(s)) - params.table_margin_deg
        ):
            out.append("limited")
        else:
            out.append("pitched")
    return out


def fit_pivot(
    offsets: npt.ArrayLike,
    pitch_deg: npt.ArrayLike,
    *,
    side_sign: float,
    params: PivotParams,
    geometry: Geometry | None = None,
    mass_kg: float | None = None,
) -> PivotFit:
    """Fit the pivot model to one median pitch per distinct offset (finite values only).

    ``side_sign`` * pitch > 0 means the offset lies beyond the CoM (the CoM at smaller
    offsets). A point needs a pitched offset and either a second one or the d0 prior
    (``params.friction_torque_nm`` and ``mass_kg``).
    """
    x = np.asarray(offsets, dtype=np.float64).ravel()
    p = side_sign * np.asarray(pitch_deg, dtype=np.float64).ravel()
    toward = -np.sign(p)  # from the grasp toward the CoM
    classes = classify(p, x, toward, params, geometry)
    eps, tol = params.rel_tol, params.abs_tol_m
    rows: list[tuple[float, float]] = []
    rhs: list[float] = []
    for xi, pi, si, kind in zip(x, np.abs(p), toward, classes, strict=True):
        sec = 1.0 / math.cos(math.radians(min(pi, params.max_deg)))
        if kind == "held":  # |c - x| <= (1 + eps) d0
            rows += [(1.0, -(1.0 + eps)), (-1.0, -(1.0 + eps))]
            rhs += [xi + tol, -xi + tol]
        elif kind == "pitched":  # (1 - eps) d0 sec <= s (c - x) <= (1 + eps) d0 sec
            rows += [(si, -(1.0 + eps) * sec), (-si, (1.0 - eps) * sec)]
            rhs += [si * xi + tol, -si * xi + tol]
        else:  # s (c - x) >= (1 - eps) d0 sec(theta) (the turn was stopped, or is a sign only)
            sec = sec if pi <= params.max_deg else 1.0
            rows.append((-si, (1.0 - eps) * sec))
            rhs.append(-si * xi + tol)
    prior = None
    if params.friction_torque_nm is not None and mass_kg is not None and mass_kg > 0.0:
        d0p = params.friction_torque_nm / (mass_kg * G_MPS2)
        prior = (d0p, (d0p * (1.0 - params.torque_rel_tol), d0p * (1.0 + params.torque_rel_tol)))
    # The CoM lies on the object and the dead zone is no longer than it: the object's extent
    # where known, else the sampled offsets widened by their span.
    if geometry is not None:
        c_bounds = (
            min(geometry.axis_min_m, -geometry.axis_max_m),
            max(geometry.axis_max_m, -geometry.axis_min_m),
        )
    else:
        span = float(x.max() - x.min())
        c_bounds = (float(x.min()) - span, float(x.max()) + span)
    length = c_bounds[1] - c_bounds[0]
    d0_bounds = prior[1] if prior is not None else (0.0, length)
    a_ub, b_ub = np.array(rows, dtype=np.float64), np.array(rhs, dtype=np.float64)
    ends: list[float | None] = []
    for direction in (1.0, -1.0):
        res = linprog(
            [direction, 0.0],
            A_ub=a_ub,
            b_ub=b_ub,
            bounds=[c_bounds, d0_bounds],
            method="highs",
        )
        if res.status == 2:
            return PivotFit(
                None, None, None, tuple(classes), "the pitches contradict the pivot model"
            )
        ends.append(None if res.status == 3 else float(res.x[0]))
    interval = (ends[0], ends[1])
    pitched = [i for i, k in enumerate(classes) if k == "pitched"]
    if not pitched:
        why = "no offset pitched short of a limit: the magnitudes say nothing of the arm"
        return PivotFit(interval, None, None, tuple(classes), why)
    if prior is None and np.unique(x[pitched]).size < 2:
        why = "one pitched offset and no d0 prior (friction torque, mass): (c, d0) not identifiable"
        return PivotFit(interval, None, None, tuple(classes), why)
    point, d0 = _l1_point(
        x, np.abs(p), toward, pitched, a_ub, b_ub, (c_bounds, d0_bounds), prior, params
    )
    if point is None:
        return PivotFit(interval, None, None, tuple(classes), "the L1 fit did not converge")
    edge = 1e-6 * max(length, 1e-3)
    at_edge = min(point - c_bounds[0], c_bounds[1] - point) <= edge or (
        prior is None and d0 is not None and d0_bounds[1] - d0 <= edge
    )
    if at_edge:
        why = "the fit runs to the edge of the object or of d0: the turns do not fix the arm"
        return PivotFit(interval, None, None, tuple(classes), why)
    return PivotFit(interval, point, d0, tuple(classes), "")


def _l1_point(
    x: FloatArray,
    p: FloatArray,
    toward: FloatArray,
    pitched: list[int],
    a_ub: FloatArray,
    b_ub: FloatArray,
    bounds: tuple[tuple[float, float], tuple[float, float]],
    prior: tuple[float, tuple[float, float]] | None,
    params: PivotParams,
) -> tuple[float | None, float | None]:
    """min sum |s (c - x) cos(theta) - d0| (+ |d0 - prior|) inside the constraints."""
    m = len(pitched) + (1 if prior is not None else 0)
    nv = 2 + 2 * m  # c, d0, then (r+, r-) per term
    eq_rows, eq_rhs = [], []
    for j, i in enumerate(pitched):
        cos = math.cos(math.radians(min(p[i], params.max_deg)))
        row = np.zeros(nv)
        row[0], row[1] = toward[i] * cos, -1.0
        row[2 + 2 * j], row[3 + 2 * j] = -1.0, 1.0
        eq_rows.append(row)
        eq_rhs.append(toward[i] * x[i] * cos)
    if prior is not None:
        row = np.zeros(nv)
        row[1], row[2 * m], row[2 * m + 1] = 1.0, -1.0, 1.0
        eq_rows.append(row)
        eq_rhs.append(prior[0])
    cost = np.concatenate([[0.0, 0.0], np.ones(2 * m)])
    a_full = np.hstack([a_ub, np.zeros((a_ub.shape[0], 2 * m))])
    res = linprog(
        cost,
        A_ub=a_full,
        b_ub=b_ub,
        A_eq=np.array(eq_rows),
        b_eq=np.array(eq_rhs),
        bounds=[*bounds, *([(0.0, None)] * (2 * m))],
        method="highs",
    )
    if res.status != 0:
        return None, None
    return float(res.x[0]), float(res.x[1])


__all__ = [
    "G_MPS2",
    "TWIN_FRICTION_TORQUE_NM",
    "Geometry",
    "PivotFit",
    "PivotParams",
    "classify",
    "fit_pivot",
]
