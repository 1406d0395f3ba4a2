"""Exact k-NN on the column grid: the same distances as scipy's cKDTree, to the bit."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial import cKDTree

from comgrasp.analysis.stability import knn
from comgrasp.analysis.stability.knn import knn_distances


def _reference(points: npt.NDArray[np.float64], k: int) -> npt.NDArray[np.float64]:
    dist, _ = cKDTree(points).query(points, k=k)
    return np.asarray(dist, dtype=np.float64).reshape(len(points), k)


def _depth_surface(rng: np.random.Generator, w: int = 120, h: int = 90) -> npt.NDArray[np.float64]:
    """A noisy tilted face seen by a pinhole camera, in pixel order, with holes and strays."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    z = 0.2 + 0.0004 * u + 0.005 * 0.04 * rng.standard_normal(u.shape)
    rays = np.stack([(u - w / 2) / 330.0, (v - h / 2) / 330.0, np.ones_like(u)], axis=-1)
    points = (rays * z[..., None]).reshape(-1, 3)
    points = points[rng.random(len(points)) > 0.03]
    strays = rng.uniform([-0.05, -0.05, 0.16], [0.05, 0.05, 0.27], (30, 3))
    return np.vstack([points, strays])


@pytest.mark.parametrize("k", [1, 2, 9, 20])
def test_depth_surface_distances_equal_ckdtree_bit_for_bit(
    k: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    points = _depth_surface(np.random.default_rng(k))
    expected = _reference(points, k)

    def no_tree(*args: object, **kwargs: object) -> None:
        raise AssertionError("a depth surface must be served by the grid, not the fallback")

    monkeypatch.setattr(knn, "cKDTree", no_tree)
    got = knn_distances(points, k)
    assert got.shape == (len(points), k) and got.dtype == np.float64
    assert np.array_equal(got.view(np.int64), expected.view(np.int64))


@pytest.mark.parametrize(
    "name",
    [
        "uniform",
        "plane_z_const",
        "two_far_clusters",
        "line",
        "all_duplicates",
        "k_equals_n",
        "far_from_origin",
        "thin_strip_with_far_strays",
        "large_k",
    ],
)
def test_awkward_clouds_equal_ckdtree(name: str) -> None:
    """Shapes that bin badly (flat, clustered, degenerate) still give the exact answer."""
    rng = np.random.default_rng(7)
    k = 9
    if name == "uniform":
        points = rng.random((3000, 3))
    elif name == "plane_z_const":
        points = np.column_stack([rng.random((2000, 2)), np.full(2000, 0.3)])
    elif name == "two_far_clusters":
        points = np.vstack([rng.normal(0, 1e-3, (1000, 3)), rng.normal(50, 1e-3, (1000, 3))])
    elif name == "line":
        points = np.column_stack([rng.random(500), np.zeros(500), np.zeros(500)])
    elif name == "all_duplicates":
        points = np.tile([0.1, 0.2, 0.3], (600, 1))
    elif name == "thin_strip_with_far_strays":  # a one-row grid; strays far along it
        strip = np.column_stack([rng.random(3000), rng.random(3000) * 1e-4, np.zeros(3000)])
        points = np.vstack([strip, [[3.0, 0.0, 0.0], [3.0 + 1e-6, 0.0, 0.0]]])
    elif name == "large_k":
        points, k = _depth_surface(rng, 40, 30), 200
    elif name == "far_from_origin":  # column edges rounded to the ulp of 1e6, not of 1e-3
        points = _depth_surface(rng) + np.array([1e6, -1e6, 1e5])
    else:
        points, k = rng.random((9, 3)), 9
    assert np.array_equal(knn_distances(points, k), _reference(points, k))


@settings(max_examples=60, deadline=None)
@given(
    arrays(
        np.float64,
        st.tuples(st.integers(4, 200), st.just(3)),
        elements=st.integers(-8, 8).map(lambda i: i / 8.0),  # ties and points on cell edges
    ),
    st.integers(1, 4),
)
def test_quantized_clouds_with_ties_and_edge_points_equal_ckdtree(
    points: npt.NDArray[np.float64], k: int
) -> None:
    assert np.array_equal(knn_distances(points, k), _reference(points, k))


def test_bad_input_is_refused_with_the_reason() -> None:
    with pytest.raises(ValueError, match="finite"):
        knn_distances(np.array([[0.0, 0.0, np.nan], [1.0, 0.0, 0.0]]), 1)
    with pytest.raises(ValueError, match="shape"):
        knn_distances(np.zeros((4, 2)), 1)
    with pytest.raises(ValueError, match="k must be"):
        knn_distances(np.zeros((4, 3)), 5)
    with pytest.raises(ValueError, match="k must be"):
        knn_distances(np.zeros((4, 3)), 0)
