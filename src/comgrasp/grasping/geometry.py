"""Mesh geometry the candidate generators need: PCA major axis, footprint, OBB, projections.

Pure numpy: vertices and triangles in, arrays out. The major axis is computed from the
area-weighted surface of the mesh (exact second moments of every triangle), not from its
raw vertices: a parametric or scanned STL spaces vertices unevenly, the surface does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class PrincipalAxes:
    """Centroid and principal directions of a point distribution (largest variance first)."""

    centroid: FloatArray  # (3,)
    axes: FloatArray  # (3, 3): columns are unit eigenvectors, largest eigenvalue first
    variances: FloatArray  # (3,) eigenvalues, descending

    @property
    def major_axis(self) -> FloatArray:
        """Unit eigenvector of the largest eigenvalue."""
        return np.asarray(self.axes[:, 0], dtype=np.float64)


def _check_mesh(vertices: FloatArray, faces: IntArray | None) -> tuple[FloatArray, IntArray | None]:
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or not np.all(np.isfinite(v)):
        msg = f"vertices must be a finite (N >= 3, 3) array, got shape {v.shape}"
        raise ValueError(msg)
    if faces is None:
        return v, None
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or f.min() < 0 or f.max() >= len(v):
        msg = f"faces must be (M, 3) indices into {len(v)} vertices"
        raise ValueError(msg)
    return v, f


def _orient(axes: FloatArray) -> FloatArray:
    """Sign convention: each axis's largest-magnitude component positive, then right-handed."""
    out = np.array(axes, dtype=np.float64)
    for k in range(3):
        col = out[:, k]
        if col[int(np.argmax(np.abs(col)))] < 0.0:
            out[:, k] = -col
    if np.linalg.det(out) < 0.0:
        out[:, 2] = -out[:, 2]
    return out


def principal_axes(
    vertices: FloatArray,
    faces: IntArray | None = None,
    *,
    weighting: Literal["surface", "vertices"] = "surface",
) -> PrincipalAxes:
    """PCA of a mesh: seed 4.1.1's centroid and covariance, over the surface or the vertices.

    ``surface`` integrates exactly over the triangles (area weighted); ``vertices`` is the
    plain mean/covariance of the vertex list. Axes follow a fixed sign convention so the
    same mesh always gives the same direction.
    """
    v, f = _check_mesh(vertices, faces)
    if weighting == "vertices" or f is None:
        if weighting == "surface":
            msg = "surface weighting needs faces"
            raise ValueError(msg)
        centroid = v.mean(axis=0)
        d = v - centroid
        cov = d.T @ d / len(v)
    elif weighting == "surface":
        tri = v[f]  # (M, 3, 3)
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        total = float(area.sum())
        if total <= 0.0:
            msg = "mesh has zero surface area"
            raise ValueError(msg)
        s = tri.sum(axis=1)  # (M, 3)
        centroid = (area[:, None] * s).sum(axis=0) / (3.0 * total)
        # E[p p^T] over a triangle = (sum_i v_i v_i^T + s s^T) / 12
        second = np.einsum("mij,mik->mjk", tri, tri) + np.einsum("mj,mk->mjk", s, s)
        moment = (area[:, None, None] * second).sum(axis=0) / (12.0 * total)
        cov = moment - np.outer(centroid, centroid)
    else:
        msg = f"weighting must be 'surface' or 'vertices', got {weighting!r}"
        raise ValueError(msg)
    evals, evecs = np.linalg.eigh(cov)
    order = np.argsort(evals)[::-1]
    return PrincipalAxes(
        centroid=centroid, axes=_orient(evecs[:, order]), variances=evals[order].clip(0.0)
    )


def footprint_bounds(vertices: FloatArray) -> tuple[float, float, float, float]:
    """``(x_min, x_max, y_min, y_max)`` of the vertices' xy projection (seed 4.1.2)."""
    v, _ = _check_mesh(vertices, None)
    return (float(v[:, 0].min()), float(v[:, 0].max()), float(v[:, 1].min()), float(v[:, 1].max()))


def axis_extent(vertices: FloatArray, origin: FloatArray, axis: FloatArray) -> tuple[float, float]:
    """Smallest and largest signed distance of the vertices from ``origin`` along ``axis``."""
    v, _ = _check_mesh(vertices, None)
    a = np.asarray(axis, dtype=np.float64)
    a = a / float(np.linalg.norm(a))
    t = (v - np.asarray(origin, dtype=np.float64)) @ a
    return float(t.min()), float(t.max())


@dataclass(frozen=True)
class OrientedBox:
    """An oriented bounding box: ``frame_from_box`` (4 x 4) and full extents (m)."""

    frame_from_box: FloatArray
    extents_m: FloatArray  # (3,) along the box's x, y, z


def pca_obb(
    vertices: FloatArray,
    faces: IntArray | None = None,
    *,
    weighting: Literal["surface", "vertices"] = "surface",
) -> OrientedBox:
    """OBB aligned with the principal axes; its longest edge lies along the major axis."""
    v, _ = _check_mesh(vertices, faces)
    pa = principal_axes(v, faces, weighting=weighting)
    local = (v - pa.centroid) @ pa.axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    m = np.eye(4, dtype=np.float64)
    m[:3, :3] = pa.axes
    m[:3, 3] = pa.centroid + pa.axes @ ((lo + hi) / 2.0)
    return OrientedBox(frame_from_box=m, extents_m=hi - lo)


def yaw_of(direction: FloatArray) -> float:
    """Yaw (rad, about z) of a direction's xy projection; ValueError when it is vertical."""
    d = np.asarray(direction, dtype=np.float64)
    if math.hypot(float(d[0]), float(d[1])) < 1e-9:
        msg = "direction is vertical: its yaw is undefined"
        raise ValueError(msg)
    return math.atan2(float(d[1]), float(d[0]))


def cells_touching_projection(
    vertices: FloatArray,
    faces: IntArray,
    cell_lo: FloatArray,
    cell_hi: FloatArray,
    *,
    tolerance_m: float = 1e-9,
) -> NDArray[np.bool_]:
    """Which axis-aligned xy cells overlap the mesh's xy projection (by more than ``tolerance_m``).

    Separating-axis test of every cell against every triangle with a non-zero projected area
    (for a closed mesh these cover the whole projection; vertical walls only trace its
    outline); ``cell_lo`` and ``cell_hi`` are (K, 2) corners. A cell touching the outline only
    along a line does not count.
    """
    v, f = _check_mesh(vertices, faces)
    assert f is not None
    lo = np.asarray(cell_lo, dtype=np.float64).reshape(-1, 2)
    hi = np.asarray(cell_hi, dtype=np.float64).reshape(-1, 2)
    if lo.shape != hi.shape or np.any(hi <= lo):
        msg = "cell corners must be matching (K, 2) arrays with hi > lo"
        raise ValueError(msg)
    tri = v[f][:, :, :2]  # (M, 3, 2)
    edges = np.roll(tri, -1, axis=1) - tri  # (M, 3, 2)
    area2 = np.abs(edges[:, 0, 0] * edges[:, 1, 1] - edges[:, 0, 1] * edges[:, 1, 0])
    keep = area2 > 1e-14
    tri, edges = tri[keep], edges[keep]
    normals = np.stack([-edges[..., 1], edges[..., 0]], axis=-1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    t_proj = np.einsum("mvi,mei->mev", tri, normals)  # (M, 3 axes, 3 vertices)
    t_lo, t_hi = t_proj.min(-1), t_proj.max(-1)
    tmin, tmax = tri.min(axis=1), tri.max(axis=1)  # (M, 2)
    result = np.zeros(len(lo), dtype=bool)
    for k in range(len(lo)):
        overlap_xy = np.all((np.minimum(hi[k], tmax) - np.maximum(lo[k], tmin)) > tolerance_m, 1)
        if not np.any(overlap_xy):
            continue
        corners = np.array(
            [[lo[k, 0], lo[k, 1]], [hi[k, 0], lo[k, 1]], [hi[k, 0], hi[k, 1]], [lo[k, 0], hi[k, 1]]]
        )
        c_proj = np.einsum("ci,mei->mec", corners, normals)  # (M, 3 axes, 4 corners)
        gap = np.minimum(c_proj.max(-1), t_hi) - np.maximum(c_proj.min(-1), t_lo)
        hit = overlap_xy & np.all(gap > tolerance_m, axis=1)
        result[k] = bool(np.any(hit))
    return result


__all__ = [
    "OrientedBox",
    "PrincipalAxes",
    "axis_extent",
    "cells_touching_projection",
    "footprint_bounds",
    "pca_obb",
    "principal_axes",
    "yaw_of",
]
