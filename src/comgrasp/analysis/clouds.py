"""Small pure point-cloud filters of the stability pipeline (seed file 000_9de0d789c8269500.txt,
section 4.3): NaN removal, statistical outlier removal, pass-through ROI, RANSAC plane, PCA.

numpy and the exact k-NN of :mod:`comgrasp.analysis.stability.knn` only; randomness only through an
explicit ``numpy.random.Generator``. Every reduction that decides which points survive is
written without BLAS (elementwise products and numpy's pairwise sums), so the same input
gives the same bits whatever the thread count of the process (a Dask worker runs with one
BLAS thread, a notebook with many).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from comgrasp.analysis.stability.knn import knn_distances
from comgrasp.numerics import dot, eigh_symmetric3

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def as_point_rows(points: npt.ArrayLike) -> FloatArray:
    """(H, W, 3) organized or (N, 3) points as float64 rows (N, 3), NaN holes kept."""
    arr = np.asarray(points)
    if arr.ndim not in (2, 3) or arr.shape[-1] != 3:
        msg = f"points must have shape (N, 3) or (H, W, 3), got {arr.shape}"
        raise ValueError(msg)
    if not np.issubdtype(arr.dtype, np.floating):
        msg = f"points must be floating point, got dtype {arr.dtype}"
        raise ValueError(msg)
    return np.ascontiguousarray(arr.reshape(-1, 3), dtype=np.float64)


def finite_points(points: npt.ArrayLike) -> FloatArray:
    """NaN removal: the rows (N, 3) whose three coordinates are finite (holes and inf dropped)."""
    rows = as_point_rows(points)
    return rows[np.isfinite(rows).all(axis=1)]


def canonical_permutation(points: FloatArray) -> npt.NDArray[np.intp]:
    """The permutation that sorts points lexicographically by (x, y, z)."""
    if len(points) == 0:
        return np.zeros(0, dtype=np.intp)
    return np.asarray(np.lexsort((points[:, 2], points[:, 1], points[:, 0])), dtype=np.intp)


def canonical_order(points: FloatArray) -> FloatArray:
    """Points sorted lexicographically by (x, y, z): makes every later step blind to input order."""
    if len(points) == 0:
        return points
    return points[canonical_permutation(points)]


def mean_knn_distances(points: FloatArray, k: int) -> FloatArray:
    """Mean distance of each point to its ``k`` nearest neighbours, itself excluded (PCL's rule)."""
    if k < 1:
        msg = f"k must be >= 1, got {k}"
        raise ValueError(msg)
    n = len(points)
    if n < 2:
        return np.zeros(n, dtype=np.float64)
    k_eff = min(k, n - 1)
    # Column 0 is the point itself (distance 0; with duplicates another zero, same sum).
    d = knn_distances(points, k_eff + 1)[:, 1:]
    return np.asarray(d.sum(axis=1) / float(k_eff), dtype=np.float64)


def statistical_outlier_mask(
    points: FloatArray,
    *,
    k: int,
    std_ratio: float,
    order: npt.NDArray[np.intp] | None = None,
) -> BoolArray:
    """Inlier mask (in the input order) of statistical outlier removal with PCL's definition.

    A point is kept when its mean distance to its ``k`` nearest neighbours is at most
    ``mean + std_ratio * std`` of those mean distances over the whole cloud (sample std,
    ddof 1, as PCL). Clouds of fewer than 3 points are kept whole (no statistics to judge).
    The k-NN queries run in the input order: a depth image's points in pixel order are
    spatially coherent, so consecutive queries touch the same memory. The statistics are
    summed in canonical order (``order``: :func:`canonical_permutation` of ``points``,
    computed when not given), so the mask does not depend on the input order.
    """
    if std_ratio < 0.0 or not math.isfinite(std_ratio):
        msg = f"std_ratio must be finite and >= 0, got {std_ratio}"
        raise ValueError(msg)
    n = len(points)
    if n < 3:
        return np.ones(n, dtype=bool)
    mean_d = mean_knn_distances(points, k)
    ordered = mean_d[canonical_permutation(points) if order is None else order]
    mu = float(np.sum(ordered)) / n
    var = float(np.sum((ordered - mu) ** 2)) / (n - 1)
    threshold = mu + std_ratio * math.sqrt(var)
    return np.asarray(mean_d <= threshold, dtype=bool)


def roi_mask(
    points: FloatArray, *, xy_m: float, z_min_m: float, z_max_m: float, floor_z_m: float
) -> BoolArray:
    """Pass-through ROI in the optical frame: |x|, |y| <= xy, z_min <= z <= z_max, z >= floor.

    Rows holding NaN or inf fail every comparison, so they are never inside.
    """
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    z_lo = max(z_min_m, floor_z_m)
    return np.asarray(
        (np.abs(x) <= xy_m) & (np.abs(y) <= xy_m) & (z >= z_lo) & (z <= z_max_m), dtype=bool
    )


def floor_mask(points: FloatArray, base_from_camera: FloatArray, floor_z_m: float) -> BoolArray:
    """Points whose height in ``link_base`` is at least ``floor_z_m`` (the table is z = 0).

    Elementwise arithmetic, no BLAS, so the same bits come out in every process.
    """
    r, t = base_from_camera[2, :3], base_from_camera[2, 3]
    z_base = points[:, 0] * r[0] + points[:, 1] * r[1] + points[:, 2] * r[2] + t
    return np.asarray(z_base >= floor_z_m, dtype=bool)


@dataclass(frozen=True)
class PlaneFit:
    """A RANSAC plane ``a x + b y + c z + d = 0`` with unit (a, b, c) and its inlier mask."""

    coefficients: tuple[float, float, float, float]
    inliers: BoolArray
    iterations_run: int

    @property
    def n_inliers(self) -> int:
        """Number of inliers."""
        return int(np.count_nonzero(self.inliers))


def plane_distances(points: FloatArray, normal: FloatArray, d: float) -> FloatArray:
    """|n . p + d| per point, elementwise (no BLAS): identical bits for any thread count."""
    return np.asarray(
        np.abs(points[:, 0] * normal[0] + points[:, 1] * normal[1] + points[:, 2] * normal[2] + d),
        dtype=np.float64,
    )


def _required_iterations(best: int, n: int, probability: float) -> float:
    """PCL's adaptive bound k = log(1 - p) / log(1 - w^3) with inlier ratio w = best / n."""
    if probability >= 1.0:
        return math.inf
    w3 = (best / n) ** 3
    if w3 <= 0.0:
        return math.inf
    if w3 >= 1.0:
        return 1.0
    return math.log(1.0 - probability) / math.log(1.0 - w3)


def fit_plane_ransac(
    points: FloatArray,
    *,
    iterations: int,
    threshold_m: float,
    rng: np.random.Generator,
    probability: float = 0.99,
    refine: bool = True,
    batch: int = 16,
) -> PlaneFit | None:
    """RANSAC plane as PCL's SACSegmentation (SACMODEL_PLANE, SAC_RANSAC), vectorized.

    All ``iterations`` minimal samples are drawn up front from ``rng`` (one call, so the
    generator's state afterwards does not depend on the data), scored in batches, and the
    adaptive stop of PCL (``probability``; 1.0 runs every iteration) is applied in sample
    order, so the result equals a sequential loop. The first best-scoring hypothesis wins.
    With ``refine`` the plane is refitted by least squares on its inliers and the inliers are
    selected again, as PCL's ``optimize_coefficients``. None when no sample is non-degenerate.
    """
    if iterations < 1:
        msg = f"iterations must be >= 1, got {iterations}"
        raise ValueError(msg)
    if not (threshold_m > 0.0 and math.isfinite(threshold_m)):
        msg = f"threshold_m must be positive and finite, got {threshold_m}"
        raise ValueError(msg)
    if not 0.0 < probability <= 1.0:
        msg = f"probability must be in (0, 1], got {probability}"
        raise ValueError(msg)
    n = len(points)
    samples = rng.integers(0, max(n, 1), size=(iterations, 3))
    if n < 3:
        return None
    p0 = points[samples[:, 0]]
    e1 = points[samples[:, 1]] - p0
    e2 = points[samples[:, 2]] - p0
    normals = np.cross(e1, e2)
    norms = np.sqrt(np.sum(normals * normals, axis=1))
    scale = np.sqrt(np.sum(e1 * e1, axis=1) * np.sum(e2 * e2, axis=1))
    ok = norms > 1e-9 * np.maximum(scale, 1e-300)
    with np.errstate(invalid="ignore", divide="ignore"):
        normals = normals / norms[:, None]
    ds = -np.sum(normals * p0, axis=1)

    # Score at most ~2 M point-hypothesis distances at a time (16 hypotheses for 125 k points);
    # batches grow 1, 2, 4, ... up to that, since a clean plane stops after one hypothesis.
    batch = max(1, min(batch, 2_000_000 // n))
    best_count = -1
    best_index = -1
    required = math.inf
    run = 0
    stop = False
    start, size = 0, 1
    while start < iterations:
        stop_at = min(start + size, iterations)
        idx = np.arange(start, stop_at)
        good = idx[ok[idx]]
        counts = np.full(len(idx), -1, dtype=np.int64)
        if len(good):
            nb = normals[good]
            dist = np.abs(
                points[:, 0:1] * nb[:, 0]
                + points[:, 1:2] * nb[:, 1]
                + points[:, 2:3] * nb[:, 2]
                + ds[good]
            )
            counts[good - start] = np.count_nonzero(dist <= threshold_m, axis=0)
        for j, c in enumerate(counts.tolist()):
            run = start + j + 1
            if c > best_count:
                best_count = c
                best_index = start + j
                required = _required_iterations(c, n, probability)
            if run >= required:
                stop = True
                break
        if stop:
            break
        start, size = stop_at, min(2 * size, batch)
    if best_count <= 0:
        return None
    normal = normals[best_index]
    d = float(ds[best_index])
    inliers = plane_distances(points, normal, d) <= threshold_m
    if refine and np.count_nonzero(inliers) >= 3:
        centroid, _, vectors = pca(points[inliers])
        refined = vectors[:, 0]
        if dot(refined, normal) < 0.0:
            refined = -refined
        normal = refined
        d = -float(np.sum(normal * centroid))
        inliers = plane_distances(points, normal, d) <= threshold_m
    coeffs = (float(normal[0]), float(normal[1]), float(normal[2]), d)
    return PlaneFit(
        coefficients=coeffs, inliers=np.asarray(inliers, dtype=bool), iterations_run=run
    )


def pca(points: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centroid (3,), eigenvalues (3,) ascending and eigenvectors (3, 3) as columns.

    The normalized covariance is summed elementwise (no BLAS) and decomposed by
    :func:`comgrasp.numerics.eigh_symmetric3` (no LAPACK), so the bits depend on neither the
    thread count nor the CPU kind.
    """
    n = len(points)
    if n == 0:
        msg = "pca of an empty cloud"
        raise ValueError(msg)
    centroid = np.array([np.sum(points[:, i]) / n for i in range(3)], dtype=np.float64)
    q = points - centroid
    cov = np.empty((3, 3), dtype=np.float64)
    for i in range(3):
        for j in range(i, 3):
            cov[i, j] = cov[j, i] = np.sum(q[:, i] * q[:, j]) / n
    values, vectors = eigh_symmetric3(cov)
    return centroid, values, vectors


def plane_normal(points: FloatArray) -> tuple[FloatArray, FloatArray]:
    """PCA centroid and smallest-variance direction, flipped so that n_z >= 0 (seed 4.3)."""
    centroid, _, vectors = pca(points)
    normal = vectors[:, 0].copy()
    if normal[2] < 0.0:
        normal = -normal
    return centroid, normal


__all__ = [
    "PlaneFit",
    "as_point_rows",
    "canonical_order",
    "canonical_permutation",
    "finite_points",
    "fit_plane_ransac",
    "floor_mask",
    "mean_knn_distances",
    "pca",
    "plane_distances",
    "plane_normal",
    "roi_mask",
    "statistical_outlier_mask",
]
