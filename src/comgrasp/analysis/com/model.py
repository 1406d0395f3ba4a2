"""The friction-limited pivot: what a pitch's magnitude says about the lever arm.

A grasp at distance |d| from the CoM along the major axis holds while the pads' friction
torque tau exceeds gravity's, m g |d| cos(theta): inside the dead zone |d| <= d0 = tau / (m g)
the object stays (the pitch is the pads' creep, a degree or less); beyond it the object turns
until m g |d| cos(theta) = tau, i.e. |d| = d0 / cos(theta). Two limits end that relation: the
far end of the object meets the table (sin(theta) = lift height / distance to that end: the
pitch then only says |d| >= d0 / cos(theta)), and at large turns the relation no longer fits
the twin (above ``max_deg`` a pitch is a sign only). docs/stability.md, "CoM", has the check
of this model against the twin's ground truth.

Every distinct grasp (an offset on the axis, or a cell's point and gripper direction on the
footprint: the arm is then (c - p) . x_g) gives linear constraints on (c, d0), the CoM and the
dead zone, widened by ``rel_tol`` and ``abs_tol_m``, the model's error measured on the twin.
The interval is the range of c over all (c, d0) that satisfy them (linear programs); the
point is the L1 fit of the pitched grasps' equations, with a prior on d0 (from the friction
torque and the mass) where one is given. Not a likelihood: the tolerance is set so that the
interval covers the twin's truth (docs/stability.md has the coverage). Seed file
000_9de0d789c8269500.txt, 4.3 and 5.2, for the basin itself.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog

from comgrasp.analysis.com.options import COM_DEFAULTS, HEIGHT_RULES, HELD_RULES

FloatArray = npt.NDArray[np.float64]

#: Gravity (m/s^2) for d0 = tau / (m g).
G_MPS2 = 9.81
#: The twin gripper's friction torque about the grasp line (N m), measured on twin sessions
#: of known CoM (seeds 21-23 of the study in docs/stability.md, none of the tests' seeds).
TWIN_FRICTION_TORQUE_NM = 0.041


#: The point fit's cost per metre of grasp height, against 1 per metre of residual: the
#: height the turns need, no more (a free height would leave the point wherever the L1
#: program's vertex falls).
HEIGHT_COST = 1e-3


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
    #: How the held / pitched line is drawn: ``fixed`` (at ``held_deg``) or ``evidence``
    #: (:func:`held_threshold`: from the creep this session's clearly held grasps show).
    held_rule: str = COM_DEFAULTS.held_rule  # one of HELD_RULES (analysis.com.options)
    #: ``evidence``: the smallest ratio between consecutive |pitch| values that counts as
    #: the gap between creep and pivot (:func:`held_threshold`).
    creep_ratio: float = 2.0
    #: ``none``: the CoM on the grasp line's height (the seed's lever, |d| cos(theta) = d0).
    #: ``fit``: a height h of the grasp line above the CoM, one per session, fitted with c and
    #: d0 within the object's height (|d| cos(theta) = d0 + h sin(theta): a pendulum's turn
    #: grows the apparent d0 with the turn), so the turns' spread sets the tolerance.
    height_rule: str = COM_DEFAULTS.height_rule  # one of HEIGHT_RULES

    def __post_init__(self) -> None:
        if self.held_rule not in HELD_RULES:
            msg = f"PivotParams.held_rule must be one of {HELD_RULES}, got {self.held_rule!r}"
            raise ValueError(msg)
        if self.height_rule not in HEIGHT_RULES:
            msg = f"PivotParams.height_rule must be one of {HEIGHT_RULES}, got {self.height_rule!r}"
            raise ValueError(msg)
        if not (math.isfinite(self.creep_ratio) and self.creep_ratio >= 1.0):
            msg = f"PivotParams.creep_ratio must be >= 1 and finite, got {self.creep_ratio}"
            raise ValueError(msg)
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
    """What the table limit and the CoM's bounds need: the corners of the object's extent
    (along the axis: 1-D; on the footprint: 2-D) relative to the frame the grasps are given in,
    each also turned by 180 degrees (a pose perceived the other way round swaps the ends, so
    the longer reach is taken), and the lift height."""

    corners_m: tuple[tuple[float, ...], ...]
    lift_height_m: float
    #: The object's height (its record's z extent), the bound on the fitted grasp height.
    height_m: float | None = None

    @classmethod
    def along_axis(
        cls,
        axis_min_m: float,
        axis_max_m: float,
        lift_height_m: float,
        height_m: float | None = None,
    ) -> Geometry:
        """The extent [axis_min_m, axis_max_m] along the major axis."""
        ends = (axis_min_m, axis_max_m, -axis_min_m, -axis_max_m)
        return cls(tuple((e,) for e in ends), lift_height_m, height_m)

    @classmethod
    def footprint(
        cls,
        x_m: tuple[float, float],
        y_m: tuple[float, float],
        lift_height_m: float,
        height_m: float | None = None,
    ) -> Geometry:
        """The footprint box x_m x y_m (object frame)."""
        box = [(x, y) for x in x_m for y in y_m]
        return cls(tuple(box + [(-x, -y) for x, y in box]), lift_height_m, height_m)

    def bounds(self) -> list[tuple[float, float]]:
        """Per coordinate, the range of the corners: where a CoM can lie."""
        arr = np.array(self.corners_m, dtype=np.float64)
        return [(float(lo), float(hi)) for lo, hi in zip(arr.min(0), arr.max(0), strict=True)]

    def table_deg(self, point_m: FloatArray, toward: FloatArray) -> float:
        """Smallest turn at which the object's far end in direction ``toward`` (a unit vector
        from the grasp ``point_m``) meets the table."""
        arr = np.array(self.corners_m, dtype=np.float64)
        reach = float(np.max(np.sum((arr - point_m) * toward, axis=1)))
        if reach <= self.lift_height_m:
            return 90.0
        return math.degrees(math.asin(self.lift_height_m / reach))


@dataclass(frozen=True, slots=True)
class PivotFit:
    """Box (per coordinate; None where unbounded), point, d0, the classes of the grasps
    (``held``, ``pitched``, ``limited``) and the reason where there is no point."""

    box_m: tuple[tuple[float | None, float | None], ...] | None
    point_m: tuple[float, ...] | None
    dead_zone_m: float | None
    classes: tuple[str, ...]
    reason: str
    #: The grasp line's height above the CoM at the point (``height_rule="fit"``), else None.
    height_m: float | None = None

    @property
    def interval_m(self) -> tuple[float | None, float | None] | None:
        """The first coordinate's range (the axis estimate's interval)."""
        return None if self.box_m is None else self.box_m[0]


def held_ceiling_deg(params: PivotParams) -> float:
    """The largest turn a held classification can never contradict the model at: a grasp
    pitched by theta sits at |d| = d0 / cos(theta), inside the held constraint |d| <=
    (1 + rel_tol) d0 while cos(theta) >= 1 / (1 + rel_tol). Calling such a grasp held loses
    its magnitude, never the truth; calling a creeping held grasp pitched puts it at the
    dead zone's edge, which is what misses the truth."""
    return math.degrees(math.acos(1.0 / (1.0 + params.rel_tol)))


def held_threshold(pitch_deg: npt.ArrayLike, params: PivotParams) -> float:
    """The |pitch| at or below which a grasp counts as held, for these grasps' pitches.

    ``fixed``: ``held_deg``. ``evidence``: from the session's own grasps. Creep and pivot
    are told apart by a gap: a held grasp creeps a few degrees at most, growing smoothly as
    the arm nears d0, while a pivot settles at acos(d0 / |d|), already 8 deg at 1 % beyond
    d0. Over the consecutive |pitch| values from the smallest up to
    :func:`held_ceiling_deg` (the ceiling itself closing the list), the line goes to the
    lower end of the widest gap by ratio that ends above ``held_deg``, if that ratio is at
    least ``creep_ratio``; never below ``held_deg``. Below the ceiling a held class cannot
    contradict the model, so a line drawn too high loses a magnitude, never the truth."""
    if params.held_rule == "fixed":
        return params.held_deg
    values = np.sort(np.abs(np.asarray(pitch_deg, dtype=np.float64)))
    values = values[np.isfinite(values)]
    ceiling = min(held_ceiling_deg(params), params.max_deg)
    steps = [float(v) for v in values if v <= ceiling]
    if not steps:
        return params.held_deg
    steps.append(ceiling)
    best_ratio, line = params.creep_ratio, params.held_deg
    for low, high in itertools.pairwise(steps):
        if high <= params.held_deg:  # a line there would be held_deg anyway
            continue
        ratio = high / max(low, 1e-3)
        if ratio > best_ratio:
            best_ratio, line = ratio, max(params.held_deg, low)
    return line


def classify(
    pitch_deg: FloatArray,
    points: FloatArray,
    toward: FloatArray,
    params: PivotParams,
    geometry: Geometry | None,
) -> list[str]:
    """``held`` (in the dead zone), ``pitched`` (|d| = d0 / cos), ``limited`` (a bound only)."""
    out = []
    line = held_threshold(pitch_deg, params)
    for p, point, u in zip(np.abs(pitch_deg), points, toward, strict=True):
        if p <= line:
            out.append("held")
        elif p > params.max_deg or (
            geometry is not None and p >= geometry.table_deg(point, u) - params.table_margin_deg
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
    """Fit the pivot model to one median pitch per distinct offset on the axis.

    ``side_sign`` * pitch > 0 means the offset lies beyond the CoM (the CoM at smaller
    offsets). A point needs a pitched offset and either a second one or the d0 prior
    (``params.friction_torque_nm`` and ``mass_kg``).
    """
    x = np.asarray(offsets, dtype=np.float64).reshape(-1, 1)
    return fit_pivot_nd(
        x,
        np.ones_like(x),
        pitch_deg,
        side_sign=side_sign,
        params=params,
        geometry=geometry,
        mass_kg=mass_kg,
    )


def fit_pivot_nd(
    points_m: FloatArray,
    directions: FloatArray,
    pitch_deg: npt.ArrayLike,
    *,
    side_sign: float,
    params: PivotParams,
    geometry: Geometry | None = None,
    mass_kg: float | None = None,
    bounds_m: list[tuple[float, float]] | None = None,
    height_m: float | None = None,
) -> PivotFit:
    """The pivot model for grasps at ``points_m`` (n, k) with unit gripper directions
    ``directions`` (n, k): side_sign * pitch > 0 means (p - c) . g > 0 (the CoM behind).
    ``bounds_m``: where the CoM can lie, per coordinate (default: the geometry's extent).
    ``height_m``: the object's height, the bound on |h| under ``height_rule="fit"`` (the
    grasp line and the CoM both lie on the object); None: no height term."""
    pts = np.asarray(points_m, dtype=np.float64)
    dirs = np.asarray(directions, dtype=np.float64)
    p = side_sign * np.asarray(pitch_deg, dtype=np.float64).ravel()
    k = pts.shape[1]
    toward = -np.sign(p)[:, None] * dirs  # from the grasp toward the CoM
    classes = classify(p, pts, toward, params, geometry)
    eps, tol = params.rel_tol, params.abs_tol_m
    if height_m is None and geometry is not None:
        height_m = geometry.height_m
    h_max = height_m if params.height_rule == "fit" and height_m is not None else 0.0
    rows: list[list[float]] = []
    rhs: list[float] = []
    for point, u, g, pi, kind in zip(pts, toward, dirs, np.abs(p), classes, strict=True):
        rad = math.radians(min(pi, params.max_deg))
        sec, tan = 1.0 / math.cos(rad), math.tan(rad)
        at = float(point @ u)
        if kind == "held":  # |(c - p) . g| <= (1 + eps) (d0 + h_max tan(theta)), h at its bound
            gp = float(point @ g)
            rows += [[*g, -(1.0 + eps), 0.0], [*(-g), -(1.0 + eps), 0.0]]
            slack = tol + (1.0 + eps) * h_max * tan
            rhs += [gp + slack, -gp + slack]
        elif kind == "pitched":  # (1 - eps) (d0 sec + h tan) <= (c - p) . u <= (1 + eps) (...)
            rows += [
                [*u, -(1.0 + eps) * sec, -(1.0 + eps) * tan],
                [*(-u), (1.0 - eps) * sec, (1.0 - eps) * tan],
            ]
            rhs += [at + tol, -at + tol]
        else:  # (c - p) . u >= (1 - eps) (d0 sec + h tan): the turn was stopped, or a sign only
            if pi > params.max_deg:
                sec, tan = 1.0, 0.0
            rows.append([*(-u), (1.0 - eps) * sec, (1.0 - eps) * tan])
            rhs.append(-at + tol)
    prior = None
    if params.friction_torque_nm is not None and mass_kg is not None and mass_kg > 0.0:
        d0p = params.friction_torque_nm / (mass_kg * G_MPS2)
        prior = (d0p, (d0p * (1.0 - params.torque_rel_tol), d0p * (1.0 + params.torque_rel_tol)))
    # The CoM lies on the object and the dead zone is no longer than it: the object's extent
    # where known, else the sampled grasps widened by their span.
    if bounds_m is not None:
        c_bounds = list(bounds_m)
    elif geometry is not None:
        c_bounds = geometry.bounds()
    else:
        lo, hi = pts.min(0), pts.max(0)
        span = float(np.max(hi - lo))
        c_bounds = [(float(a) - span, float(b) + span) for a, b in zip(lo, hi, strict=True)]
    length = max(b - a for a, b in c_bounds)
    d0_bounds = prior[1] if prior is not None else (0.0, length)
    # h >= 0: the grasp line at or above the CoM (a top grasp; every turn on the calibration
    # objects grows the apparent d0 with the turn, none shrinks it)
    bounds = [*c_bounds, d0_bounds, (0.0, h_max)]
    a_ub, b_ub = np.array(rows, dtype=np.float64), np.array(rhs, dtype=np.float64)
    box: list[tuple[float | None, float | None]] = []
    for axis in range(k):
        ends: list[float | None] = []
        for direction in (1.0, -1.0):
            cost = np.zeros(k + 2)
            cost[axis] = direction
            res = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
            if res.status == 2:
                why = "the pitches contradict the pivot model"
                return PivotFit(None, None, None, tuple(classes), why)
            ends.append(None if res.status == 3 else float(res.x[axis]))
        box.append((ends[0], ends[1]))
    pitched = [i for i, kind in enumerate(classes) if kind == "pitched"]
    if not pitched:
        why = "no grasp pitched short of a limit: the magnitudes say nothing of the arm"
        return PivotFit(tuple(box), None, None, tuple(classes), why)
    rank = np.linalg.matrix_rank(dirs[pitched]) if k > 1 else 1
    if rank < k:
        why = "every pitched grasp had one gripper direction: the CoM is fixed along it only"
        return PivotFit(tuple(box), None, None, tuple(classes), why)
    distinct = np.unique(np.column_stack([pts[pitched], dirs[pitched]]), axis=0).shape[0]
    if prior is None and distinct < k + 1 + (1 if h_max > 0.0 else 0):
        why = "too few pitched grasps and no d0 prior (friction torque, mass): not identifiable"
        return PivotFit(tuple(box), None, None, tuple(classes), why)
    sol = _l1_point(pts, np.abs(p), toward, pitched, a_ub, b_ub, bounds, prior, params)
    if sol is None:
        return PivotFit(tuple(box), None, None, tuple(classes), "the L1 fit did not converge")
    point, d0 = sol[:k], sol[k]
    edge = 1e-6 * max(length, 1e-3)
    at_edge = any(min(v - a, b - v) <= edge for v, (a, b) in zip(point, c_bounds, strict=True))
    if at_edge or (prior is None and d0_bounds[1] - d0 <= edge):
        why = "the fit runs to the edge of the object or of d0: the turns do not fix the arm"
        return PivotFit(tuple(box), None, None, tuple(classes), why)
    height = sol[k + 1] if h_max > 0.0 else None
    return PivotFit(tuple(box), tuple(point), d0, tuple(classes), "", height)


def _l1_point(
    pts: FloatArray,
    p: FloatArray,
    toward: FloatArray,
    pitched: list[int],
    a_ub: FloatArray,
    b_ub: FloatArray,
    bounds: list[tuple[float, float]],
    prior: tuple[float, tuple[float, float]] | None,
    params: PivotParams,
) -> list[float] | None:
    """min sum |(c - p) . u cos(theta) - d0 - h sin(theta)| (+ |d0 - prior|) + HEIGHT_COST h
    inside the constraints (h pinned to 0 by its bounds unless the height is fitted)."""
    k = pts.shape[1]
    nk = k + 2  # c, d0, h
    m = len(pitched) + (1 if prior is not None else 0)
    nv = nk + 2 * m  # then (r+, r-) per term
    eq_rows, eq_rhs = [], []
    for j, i in enumerate(pitched):
        rad = math.radians(min(p[i], params.max_deg))
        row = np.zeros(nv)
        row[:k], row[k], row[k + 1] = toward[i] * math.cos(rad), -1.0, -math.sin(rad)
        row[nk + 2 * j], row[nk + 2 * j + 1] = -1.0, 1.0
        eq_rows.append(row)
        eq_rhs.append(float(pts[i] @ toward[i]) * math.cos(rad))
    if prior is not None:
        row = np.zeros(nv)
        row[k], row[nv - 2], row[nv - 1] = 1.0, -1.0, 1.0
        eq_rows.append(row)
        eq_rhs.append(prior[0])
    # the smallest height the turns need: h costs a thousandth of a residual, so it only
    # grows where the residuals shrink with it (otherwise the seed's lever, h = 0)
    cost = np.concatenate([np.zeros(k + 1), [HEIGHT_COST], np.ones(2 * m)])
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
        return None
    return [float(v) for v in res.x[:nk]]


__all__ = [
    "G_MPS2",
    "HEIGHT_COST",
    "HEIGHT_RULES",
    "HELD_RULES",
    "TWIN_FRICTION_TORQUE_NM",
    "Geometry",
    "PivotFit",
    "PivotParams",
    "classify",
    "fit_pivot",
    "fit_pivot_nd",
    "held_ceiling_deg",
    "held_threshold",
]
