"""Grasp candidates of the seed's two generators (section 4.1): major-axis and grid.

Both take the object's mesh in its own frame and ``base_from_object`` (4 x 4), and return
:class:`comgrasp.records.GraspCandidate` pairs in link_base: GRASP at the mesh centroid's
height plus ``h_grasp_m``, SAFE straight above it by ``dz_safe_m``, orientation
RPY (pi, 0, pi + yaw) so that the gripper's x (the pads' width) lies along the axis at
``yaw`` and the jaws close across it. ``GraspCandidate.yaw_rad`` holds that ``yaw`` (the
axis yaw; the gripper's own yaw is pi + yaw). The generators do not judge feasibility; the
grid generator asks a ``validate`` callable (see :mod:`comgrasp.grasping.validation`) to
keep the first feasible of its two yaws, as the seed's grid pipeline does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from comgrasp.array_checks import matrix4
from comgrasp.grasping.geometry import (
    axis_extent,
    cells_touching_projection,
    footprint_bounds,
    principal_axes,
    yaw_of,
)
from comgrasp.records import GraspCandidate, Pose
from comgrasp.transforms import apply, matrix_from_tq, quat_from_matrix, rpy_matrix

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Validator = Callable[[GraspCandidate], GraspCandidate]


@dataclass(frozen=True)
class MajorAxisParams:
    """Settings of the major-axis generator (seed 4.1.1, 4.1.3)."""

    n_offsets: int = 5  # NUM_GRASP_ACTIONS
    span_fraction: float = 0.8  # end offsets at this share of the axis half-length
    h_grasp_m: float = 0.005  # GRASP height above the mesh centroid
    dz_safe_m: float = 0.10  # SAFE = GRASP + dz (world z)
    weighting: Literal["surface", "vertices"] = "surface"

    def __post_init__(self) -> None:
        if self.n_offsets < 1:
            msg = f"n_offsets must be >= 1, got {self.n_offsets}"
            raise ValueError(msg)
        if not (0.0 <= self.span_fraction <= 1.0):
            msg = f"span_fraction must lie in [0, 1], got {self.span_fraction}"
            raise ValueError(msg)
        if not (math.isfinite(self.h_grasp_m) and math.isfinite(self.dz_safe_m)):
            msg = "h_grasp_m and dz_safe_m must be finite"
            raise ValueError(msg)
        if self.dz_safe_m <= 0.0:
            msg = f"dz_safe_m must be positive, got {self.dz_safe_m}"
            raise ValueError(msg)
        if self.weighting not in ("surface", "vertices"):
            msg = f"weighting must be 'surface' or 'vertices', got {self.weighting!r}"
            raise ValueError(msg)


@dataclass(frozen=True)
class GridParams:
    """Settings of the grid generator (seed 4.1.2, 4.1.3)."""

    n_target_x: int = 6  # n_x*: desired cells along the object's x
    n_target_y: int = 6  # n_y* (the cell never drops below min_cell_m)
    min_cell_m: float = 0.025  # Δ_min
    kappa: float = 0.8  # jitter of the sample: U(-κ/2, κ/2) · cell size
    h_grasp_m: float = 0.005
    dz_safe_m: float = 0.10
    weighting: Literal["surface", "vertices"] = "surface"  # for the centroid height

    def __post_init__(self) -> None:
        if self.n_target_x < 1 or self.n_target_y < 1:
            msg = f"n_target_x/y must be >= 1, got {self.n_target_x}, {self.n_target_y}"
            raise ValueError(msg)
        if not (math.isfinite(self.min_cell_m) and self.min_cell_m > 0.0):
            msg = f"min_cell_m must be positive, got {self.min_cell_m}"
            raise ValueError(msg)
        if not (0.0 <= self.kappa <= 1.0):
            msg = f"kappa must lie in [0, 1], got {self.kappa}"
            raise ValueError(msg)
        if self.dz_safe_m <= 0.0 or not math.isfinite(self.h_grasp_m):
            msg = "dz_safe_m must be positive and h_grasp_m finite"
            raise ValueError(msg)


def gripper_rotation(yaw_rad: float) -> FloatArray:
    """``link_base`` rotation of the TCP for axis yaw ``yaw_rad``: RPY (pi, 0, pi + yaw)."""
    return rpy_matrix(math.pi, 0.0, math.pi + yaw_rad)


def _pose(position: FloatArray, yaw_rad: float) -> Pose:
    q = quat_from_matrix(gripper_rotation(yaw_rad))
    return Pose(
        position=(float(position[0]), float(position[1]), float(position[2])), orientation_xyzw=q
    )


def _check_pose(base_from_object: FloatArray) -> FloatArray:
    m = matrix4(base_from_object, "base_from_object")
    r = m[:3, :3]
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0.0:
        msg = "base_from_object must be a rigid transform (orthonormal, det +1)"
        raise ValueError(msg)
    return m


def major_axis_offsets(
    vertices: FloatArray, faces: IntArray, params: MajorAxisParams
) -> FloatArray:
    """The signed offsets δ_i (m) from the centroid, ascending: symmetric, within the OBB."""
    pa = principal_axes(vertices, faces, weighting=params.weighting)
    t_min, t_max = axis_extent(vertices, pa.centroid, pa.major_axis)
    half = (t_max - t_min) / 2.0
    if params.n_offsets == 1:
        return np.zeros(1)
    return np.linspace(-1.0, 1.0, params.n_offsets) * params.span_fraction * half


def major_axis_candidates(
    vertices: FloatArray,
    faces: IntArray,
    base_from_object: FloatArray,
    *,
    params: MajorAxisParams | None = None,
) -> list[GraspCandidate]:
    """Seed 4.1.1: b_i = p̄ + δ_i v̂ along the PCA major axis, SAFE = b_i + dz ẑ.

    ``vertices`` (N, 3) and ``faces`` (M, 3) are the STL in the object frame. Action ``i`` is
    the i-th offset in ascending order along the axis (sign convention of
    :func:`comgrasp.grasping.geometry.principal_axes`). GRASP keeps the centroid's height
    (+ ``h_grasp_m``) at every offset, so a slightly tilted axis does not tilt the row.
    All candidates come back ``is_valid=True``: validation is a separate step.
    """
    p = params if params is not None else MajorAxisParams()
    m = _check_pose(base_from_object)
    v = np.asarray(vertices, dtype=np.float64)
    pa = principal_axes(v, faces, weighting=p.weighting)
    axis_base = m[:3, :3] @ pa.major_axis
    yaw = yaw_of(axis_base)
    centroid_base = apply(m, pa.centroid)
    horizontal = np.array([axis_base[0], axis_base[1], 0.0])
    horizontal /= float(np.linalg.norm(horizontal))
    out: list[GraspCandidate] = []
    for i, delta in enumerate(major_axis_offsets(v, faces, p)):
        grasp = centroid_base + float(delta) * horizontal
        grasp[2] = centroid_base[2] + p.h_grasp_m
        safe = grasp + np.array([0.0, 0.0, p.dz_safe_m])
        out.append(
            GraspCandidate(
                index=i,
                safe=_pose(safe, yaw),
                grasp=_pose(grasp, yaw),
                yaw_rad=yaw,
                is_valid=True,
                offset_m=float(delta),
            )
        )
    return out


@dataclass(frozen=True)
class GridLayout:
    """The grid over the footprint (object frame): bounds, cell sizes and counts."""

    x_min: float
    y_min: float
    cell_x_m: float
    cell_y_m: float
    nx: int
    ny: int


def grid_layout(vertices: FloatArray, params: GridParams) -> GridLayout:
    """Seed 4.1.2: Δ = max(extent / n*, Δ_min), n = ceil(extent / Δ) per axis."""
    x_min, x_max, y_min, y_max = footprint_bounds(vertices)

    def axis(extent: float, n_target: int) -> tuple[float, int]:
        cell = max(extent / n_target, params.min_cell_m)
        # guard ceil against rounding: extent / (extent / n) may come out as n + 1e-16
        n = max(1, math.ceil(extent / cell - 1e-9))
        return cell, n

    cx, nx = axis(x_max - x_min, params.n_target_x)
    cy, ny = axis(y_max - y_min, params.n_target_y)
    return GridLayout(x_min=x_min, y_min=y_min, cell_x_m=cx, cell_y_m=cy, nx=nx, ny=ny)


def grid_candidates(
    vertices: FloatArray,
    faces: IntArray,
    base_from_object: FloatArray,
    *,
    rng: np.random.Generator,
    params: GridParams | None = None,
    validate: Validator | None = None,
) -> list[GraspCandidate]:
    """Seed 4.1.2 / 4.1.3: one candidate per grid cell that meets the mesh's xy projection.

    The jitter of every cell (i outer, j inner) is drawn from ``rng`` in one call, kept or
    not, so the stream does not depend on the mesh. Each kept cell tries the object's yaw,
    then yaw + pi/2, and keeps the first pair ``validate`` accepts; when both fail it keeps
    the nominal-yaw candidate with its reason. Without ``validate`` the nominal yaw is kept.
    """
    p = params if params is not None else GridParams()
    m = _check_pose(base_from_object)
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    layout = grid_layout(v, p)
    jitter = rng.uniform(-p.kappa / 2.0, p.kappa / 2.0, size=(layout.nx, layout.ny, 2))
    ii, jj = np.meshgrid(np.arange(layout.nx), np.arange(layout.ny), indexing="ij")
    lo = np.stack(
        [layout.x_min + ii.ravel() * layout.cell_x_m, layout.y_min + jj.ravel() * layout.cell_y_m],
        axis=1,
    )
    hi = lo + np.array([layout.cell_x_m, layout.cell_y_m])
    touching = cells_touching_projection(v, f, lo, hi).reshape(layout.nx, layout.ny)
    centroid_z = float(apply(m, principal_axes(v, f, weighting=p.weighting).centroid)[2])
    yaw_nominal = yaw_of(m[:3, 0])
    out: list[GraspCandidate] = []
    for i in range(layout.nx):
        for j in range(layout.ny):
            if not touching[i, j]:
                continue
            x = layout.x_min + (i + 0.5 + jitter[i, j, 0]) * layout.cell_x_m
            y = layout.y_min + (j + 0.5 + jitter[i, j, 1]) * layout.cell_y_m
            grasp = apply(m, np.array([x, y, 0.0]))
            grasp[2] = centroid_z + p.h_grasp_m
            safe = grasp + np.array([0.0, 0.0, p.dz_safe_m])
            chosen: GraspCandidate | None = None
            for yaw in (yaw_nominal, yaw_nominal + math.pi / 2.0):
                cand = GraspCandidate(
                    index=len(out),
                    safe=_pose(safe, yaw),
                    grasp=_pose(grasp, yaw),
                    yaw_rad=float(math.remainder(yaw, 2.0 * math.pi)),
                    is_valid=True,
                    cell_i=i,
                    cell_j=j,
                    nx=layout.nx,
                    ny=layout.ny,
                )
                if validate is None:
                    chosen = cand
                    break
                checked = validate(cand)
                if chosen is None:
                    chosen = checked
                if checked.is_valid:
                    chosen = checked
                    break
            assert chosen is not None
            out.append(chosen)
    return out


def candidate_matrix(pose: Pose) -> FloatArray:
    """4 x 4 ``link_base_from_tcp`` of a candidate pose."""
    return matrix_from_tq(pose.position, pose.orientation_xyzw)


def valid_indices(candidates: Sequence[GraspCandidate]) -> list[int]:
    """Indices of the valid candidates, in order."""
    return [c.index for c in candidates if c.is_valid]


__all__ = [
    "GridLayout",
    "GridParams",
    "MajorAxisParams",
    "Validator",
    "candidate_matrix",
    "grid_candidates",
    "grid_layout",
    "gripper_rotation",
    "major_axis_candidates",
    "major_axis_offsets",
    "valid_indices",
]
