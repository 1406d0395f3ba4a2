"""Point-cloud filters: NaN removal, SOR (PCL's definition), ROI, RANSAC plane, PCA."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from comgrasp.analysis.stability.clouds import (
    canonical_order,
    canonical_permutation,
    finite_points,
    fit_plane_ransac,
    mean_knn_distances,
    pca,
    plane_normal,
    roi_mask,
    statistical_outlier_mask,
)


def test_finite_points_drops_holes_of_organized_clouds() -> None:
    cloud = np.zeros((2, 3, 3), np.float32)
    cloud[0, 1] = np.nan
    cloud[1, 2, 2] = np.inf
    rows = finite_points(cloud)
    assert rows.shape == (4, 3) and rows.dtype == np.float64
    with pytest.raises(ValueError, match="shape"):
        finite_points(np.zeros((4, 2)))


def test_mean_knn_distance_excludes_the_point_itself() -> None:
    line = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]])
    assert np.allclose(mean_knn_distances(line, 1), [1.0, 1.0, 2.0])
    assert np.allclose(mean_knn_distances(line, 2), [2.0, 1.5, 2.5])


def test_sor_removes_far_points_and_keeps_the_surface() -> None:
    rng = np.random.default_rng(0)
    grid = np.stack(np.meshgrid(np.arange(40), np.arange(40)), -1).reshape(-1, 2) * 0.002
    surface = np.column_stack([grid, np.full(len(grid), 0.2)])
    strays = rng.uniform(-0.3, 0.3, (10, 3)) + np.array([0.0, 0.0, 0.5])
    cloud = np.vstack([surface, strays])
    keep = statistical_outlier_mask(cloud, k=8, std_ratio=3.0)
    assert keep[: len(surface)].all()
    assert not keep[len(surface) :].any()


def test_sor_mask_follows_the_points_whatever_their_order() -> None:
    """Queries run in input order, statistics in canonical order: a permutation permutes."""
    rng = np.random.default_rng(4)
    cloud = rng.normal(size=(2000, 3)) * [0.05, 0.05, 0.003] + [0, 0, 0.2]
    cloud = np.vstack([cloud, rng.uniform(-0.2, 0.2, (40, 3))])
    keep = statistical_outlier_mask(cloud, k=8, std_ratio=1.0)
    assert 0 < np.count_nonzero(~keep) < 200  # a threshold that cuts into the cloud
    for seed in range(3):
        perm = np.random.default_rng(seed).permutation(len(cloud))
        assert np.array_equal(statistical_outlier_mask(cloud[perm], k=8, std_ratio=1.0), keep[perm])
        order = canonical_permutation(cloud[perm])
        given = statistical_outlier_mask(cloud[perm], k=8, std_ratio=1.0, order=order)
        assert np.array_equal(given, keep[perm])


def test_sor_matches_open3d_up_to_its_self_neighbour_convention() -> None:
    rng = np.random.default_rng(1)
    cloud = rng.normal(size=(3000, 3)) * [0.05, 0.05, 0.002] + [0, 0, 0.2]
    cloud = np.vstack([cloud, rng.uniform(-0.3, 0.3, (30, 3))])
    ours = statistical_outlier_mask(cloud, k=8, std_ratio=2.0)
    # open3d counts the point itself among its nb_neighbors: k + 1 there is k here
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud))
    _, kept = pcd.remove_statistical_outlier(nb_neighbors=9, std_ratio=2.0)
    theirs = np.zeros(len(cloud), bool)
    theirs[np.asarray(kept)] = True
    assert np.mean(ours == theirs) > 0.995


def test_roi_mask_bounds_are_inclusive_and_floor_applies() -> None:
    pts = np.array([[0.15, -0.15, 0.157], [0.151, 0.0, 0.2], [0.0, 0.0, 0.271], [0.0, 0.0, 0.27]])
    m = roi_mask(pts, xy_m=0.15, z_min_m=0.157, z_max_m=0.27, floor_z_m=0.02)
    assert m.tolist() == [True, False, False, True]
    floor = roi_mask(pts, xy_m=0.15, z_min_m=0.0, z_max_m=0.27, floor_z_m=0.2)
    assert floor.tolist() == [False, False, False, True]


def test_ransac_finds_the_dominant_plane_deterministically() -> None:
    rng = np.random.default_rng(2)
    xy = rng.uniform(-0.05, 0.05, (2000, 2))
    plane = np.column_stack([xy, 0.2 + 0.1 * xy[:, 0] + rng.normal(0, 0.0005, 2000)])
    clutter = rng.uniform(-0.05, 0.05, (500, 3)) + np.array([0.0, 0.0, 0.25])
    cloud = np.vstack([plane, clutter])
    a = fit_plane_ransac(cloud, iterations=1000, threshold_m=0.003, rng=np.random.default_rng(3))
    b = fit_plane_ransac(cloud, iterations=1000, threshold_m=0.003, rng=np.random.default_rng(3))
    assert a is not None and b is not None
    assert a.coefficients == b.coefficients and np.array_equal(a.inliers, b.inliers)
    assert a.inliers[:2000].mean() > 0.99 and a.inliers[2000:].mean() < 0.1
    normal = np.array(a.coefficients[:3])
    expected = np.array([-0.1, 0.0, 1.0]) / np.sqrt(1.01)
    assert abs(abs(normal @ expected) - 1.0) < 1e-4
    assert a.iterations_run < 1000  # PCL's adaptive stop at probability 0.99


def test_ransac_probability_one_runs_every_iteration_and_draws_up_front() -> None:
    rng = np.random.default_rng(4)
    cloud = rng.uniform(-0.05, 0.05, (300, 3))
    g1, g2 = np.random.default_rng(5), np.random.default_rng(5)
    fit = fit_plane_ransac(cloud, iterations=50, threshold_m=0.003, rng=g1, probability=1.0)
    assert fit is not None and fit.iterations_run == 50
    g2.integers(0, len(cloud), size=(50, 3))
    assert g1.integers(0, 1 << 30) == g2.integers(0, 1 << 30)


def test_ransac_degenerate_inputs() -> None:
    g = np.random.default_rng(0)
    assert fit_plane_ransac(np.zeros((2, 3)), iterations=10, threshold_m=0.003, rng=g) is None
    same = np.ones((50, 3))
    assert fit_plane_ransac(same, iterations=10, threshold_m=0.003, rng=g) is None
    with pytest.raises(ValueError, match="threshold_m"):
        fit_plane_ransac(same, iterations=10, threshold_m=-1.0, rng=g)


def test_pca_normal_is_smallest_variance_direction_with_nonnegative_z() -> None:
    rng = np.random.default_rng(6)
    pts = rng.normal(size=(500, 3)) * [0.05, 0.02, 0.001]
    centroid, normal = plane_normal(pts)
    assert np.allclose(centroid, pts.mean(axis=0), atol=1e-15)
    assert normal[2] > 0.999
    _, values, _ = pca(pts)
    assert values[0] <= values[1] <= values[2]
    assert np.allclose(plane_normal(-pts)[1], normal)  # flipped back to n_z >= 0


def test_canonical_order_is_independent_of_input_order() -> None:
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(100, 3))
    assert np.array_equal(canonical_order(pts), canonical_order(pts[rng.permutation(100)]))
