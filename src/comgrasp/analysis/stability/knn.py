"""Exact k-nearest-neighbour distances of a point cloud on a column grid, compiled with numba.

Why not a k-d tree: statistical outlier removal needs the k-NN of every point of every in-hand
cloud, and that query was two thirds of the stability replay. A depth camera's cloud is a
surface seen from one side, so binning the points into square columns over the two axes of
largest spread puts a handful of points in each column, and a query needs only the 3 x 3
columns around it (more rings only when its k-th neighbour could lie beyond them). The result
is exact: a ring is added until no point outside the searched square can be closer than the
k-th distance found. The kernel is single-threaded and releases the GIL (callers overlap
clouds on threads); it holds no thread pool, so it is safe after ``fork``.

Distances are ``sqrt((dx*dx + dy*dy) + dz*dz)`` in float64, the expression scipy's cKDTree and
pykdtree evaluate, so the values are the same to the bit (tests compare against cKDTree).
Clouds that do not bin well (many points in one column: duplicates, a wall seen edge-on) and
large k (over ``MAX_GRID_K``) go to cKDTree, with the same result.
"""

from __future__ import annotations

import math
from typing import Any, Final

import numba
import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

FloatArray = npt.NDArray[np.float64]

#: Mean points per occupied column the grid is sized for.
POINTS_PER_COLUMN: Final = 4.0
#: Above this many points in one column the cloud goes to cKDTree.
MAX_COLUMN_POINTS: Final = 256
#: The grid never has more columns than this many per point (bounds its memory).
MAX_COLUMNS_PER_POINT: Final = 4
#: Above this k the sorted insertion costs more than a tree: cKDTree serves it.
MAX_GRID_K: Final = 64


def _bin_py(
    points: FloatArray, ax0: int, ax1: int, lo0: float, lo1: float, h: float, n0: int, n1: int
) -> tuple[Any, Any, Any]:
    """Column of every point, column start offsets and the points sorted by column (SoA)."""
    n = points.shape[0]
    column = np.empty(n, dtype=np.int64)
    counts = np.zeros(n0 * n1 + 1, dtype=np.int64)
    for i in range(n):
        c0 = min(max(int((points[i, ax0] - lo0) / h), 0), n0 - 1)
        c1 = min(max(int((points[i, ax1] - lo1) / h), 0), n1 - 1)
        column[i] = c0 * n1 + c1
        counts[column[i] + 1] += 1
    for c in range(n0 * n1):
        counts[c + 1] += counts[c]
    fill = counts[:-1].copy()
    sorted_xyz = np.empty((3, n), dtype=np.float64)
    for i in range(n):
        j = fill[column[i]]
        fill[column[i]] += 1
        sorted_xyz[0, j] = points[i, 0]
        sorted_xyz[1, j] = points[i, 1]
        sorted_xyz[2, j] = points[i, 2]
    return column, counts, sorted_xyz


def _visit_py(
    cell: int,
    starts: Any,
    xs: Any,
    ys: Any,
    zs: Any,
    px: float,
    py: float,
    pz: float,
    best: Any,
) -> int:
    """Insert the squared distances of one column's points into the sorted ``best``."""
    k = best.shape[0]
    for j in range(starts[cell], starts[cell + 1]):
        dx = xs[j] - px
        dy = ys[j] - py
        dz = zs[j] - pz
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < best[k - 1]:
            m = k - 1
            while m > 0 and best[m - 1] > d2:
                best[m] = best[m - 1]
                m -= 1
            best[m] = d2
    return int(starts[cell + 1] - starts[cell])


_visit = numba.njit(cache=True, nogil=True, inline="always")(_visit_py)


def _query_py(
    points: FloatArray,
    k: int,
    ax0: int,
    ax1: int,
    lo0: float,
    lo1: float,
    h: float,
    n0: int,
    n1: int,
    column: Any,
    starts: Any,
    sorted_xyz: Any,
    tol: float,
) -> FloatArray:
    """Sorted distances (n, k) from every point to its k nearest points, itself included.

    ``tol``: how much the computed distance from a point to a column edge may exceed the true
    one (rounding of the binning and of the edge); a bound is trusted only with that margin.
    """
    n = points.shape[0]
    out = np.empty((n, k), dtype=np.float64)
    best = np.empty(k, dtype=np.float64)
    xs, ys, zs = sorted_xyz[0], sorted_xyz[1], sorted_xyz[2]
    for i in range(n):
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        p0, p1 = points[i, ax0], points[i, ax1]
        c0 = column[i] // n1
        c1 = column[i] % n1
        for j in range(k):
            best[j] = math.inf
        found = 0
        ring = 0
        while True:
            lo_a, hi_a = c0 - ring, c0 + ring
            lo_b, hi_b = c1 - ring, c1 + ring
            # only the ring's cells inside the grid: its two edge rows whole, the rows between
            # at their two ends, and those only where the ends are in the grid (a ring costs
            # its cells in the grid, not its perimeter, on a thin grid)
            b_first, b_last = max(lo_b, 0), min(hi_b, n1 - 1)
            for a in (lo_a, hi_a):
                if 0 <= a < n0:
                    for b in range(b_first, b_last + 1):
                        found += _visit(a * n1 + b, starts, xs, ys, zs, px, py, pz, best)
                if ring == 0:
                    break
            if lo_b >= 0 or hi_b < n1:
                for a in range(max(lo_a + 1, 0), min(hi_a - 1, n0 - 1) + 1):
                    if lo_b >= 0:
                        found += _visit(a * n1 + lo_b, starts, xs, ys, zs, px, py, pz, best)
                    if hi_b < n1:
                        found += _visit(a * n1 + hi_b, starts, xs, ys, zs, px, py, pz, best)
            # no unsearched point is nearer than the searched square's nearest outer side
            bound = math.inf
            if lo_a > 0:
                bound = min(bound, p0 - (lo0 + lo_a * h))
            if hi_a < n0 - 1:
                bound = min(bound, lo0 + (hi_a + 1) * h - p0)
            if lo_b > 0:
                bound = min(bound, p1 - (lo1 + lo_b * h))
            if hi_b < n1 - 1:
                bound = min(bound, lo1 + (hi_b + 1) * h - p1)
            margin = bound - tol
            kth = best[k - 1]
            if found >= k and (
                bound == math.inf or kth == 0.0 or (margin > 0.0 and kth <= margin * margin)
            ):
                break
            ring += 1
        for j in range(k):
            out[i, j] = math.sqrt(best[j])
    return out


_bin = numba.njit(cache=True, nogil=True)(_bin_py)
_query = numba.njit(cache=True, nogil=True)(_query_py)


def _grid_shape(points: FloatArray) -> tuple[int, int, float, float, float, int, int] | None:
    """Axes, origin, column size and counts of the grid, or None when the cloud is not 2-D.

    The columns run along the axis of least spread (the depth axis of a face seen head-on).
    Spreads are standard deviations, not extents, so that a few stray points do not decide the
    axes or the column size; the extents only bound the grid.
    """
    n = len(points)
    lo = points.min(axis=0)
    extent = points.max(axis=0) - lo
    spread = points.std(axis=0)
    ax0, ax1 = (int(a) for a in np.sort(np.argsort(spread, kind="stable")[1:]))
    # a uniform patch of side s has std s / sqrt(12)
    area = 12.0 * float(spread[ax0] * spread[ax1])
    if not (area > 0.0 and math.isfinite(area)):
        return None
    h = math.sqrt(area * POINTS_PER_COLUMN / n)
    cap = MAX_COLUMNS_PER_POINT * n + 64
    while True:
        n0 = int(extent[ax0] / h) + 1
        n1 = int(extent[ax1] / h) + 1
        if n0 * n1 <= cap:
            return ax0, ax1, float(lo[ax0]), float(lo[ax1]), h, n0, n1
        h *= 1.25


def knn_distances(points: FloatArray, k: int) -> FloatArray:
    """Distances (N, k), ascending, from each point to its k nearest points, itself first.

    ``points``: (N, 3) finite float64, N >= k >= 1. Exact; the same bits as cKDTree's query.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        msg = f"points must have shape (N, 3), got {pts.shape}"
        raise ValueError(msg)
    n = len(pts)
    if not 1 <= k <= n:
        msg = f"k must be in [1, {n}] for {n} points, got {k}"
        raise ValueError(msg)
    if not np.isfinite(pts).all():
        msg = "points must be finite (remove NaN and inf first)"
        raise ValueError(msg)
    shape = _grid_shape(pts) if k <= MAX_GRID_K else None
    if shape is not None:
        ax0, ax1, lo0, lo1, h, n0, n1 = shape
        column, starts, sorted_xyz = _bin(pts, ax0, ax1, lo0, lo1, h, n0, n1)
        if int(np.max(np.diff(starts))) <= MAX_COLUMN_POINTS:
            # edges and bins are rounded to the ulp of the coordinates; allow far more than that
            scale = float(np.abs(pts).max())  # the edges lie among the coordinates
            tol = 1e-9 * h + 64.0 * float(np.finfo(np.float64).eps) * scale
            dist = _query(pts, k, ax0, ax1, lo0, lo1, h, n0, n1, column, starts, sorted_xyz, tol)
            return np.asarray(dist, dtype=np.float64)
    tree_dist, _ = cKDTree(pts).query(pts, k=k)
    return np.asarray(tree_dist, dtype=np.float64).reshape(n, k)


__all__ = ["knn_distances"]
