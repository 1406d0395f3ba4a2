"""The one 4 x 4 check and the one points-shape check: what passes, and the one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from comgrasp.array_checks import matrix4, points3


def test_matrix4_gives_float64_and_names_the_argument() -> None:
    m = matrix4(np.eye(4, dtype=np.float32), "base_from_object")
    assert m.dtype == np.float64
    assert np.array_equal(m, np.eye(4))
    with pytest.raises(ValueError, match=r"^tcp_from_camera must be a finite 4 x 4 matrix, got"):
        matrix4(np.eye(3), "tcp_from_camera", noun="matrix")
    nan = np.eye(4)
    nan[0, 3] = np.nan
    with pytest.raises(ValueError, match=r"^pose must be a finite 4 x 4 transform, got shape"):
        matrix4(nan, "pose")


def test_matrix4_without_finite_takes_nan_but_not_another_shape() -> None:
    nan = np.full((4, 4), np.nan)
    assert np.isnan(matrix4(nan, "world_from_base", finite=False)).all()
    with pytest.raises(ValueError, match=r"^world_from_base must be a 4 x 4 transform, got"):
        matrix4(np.eye(3), "world_from_base", finite=False)


def test_points3_takes_rows_and_organized_clouds_with_holes_without_copying() -> None:
    rows = np.zeros((5, 3), dtype=np.float32)
    organized = np.full((2, 4, 3), np.nan)
    assert points3(rows) is rows
    assert points3(organized, floating=True) is organized
    for bad in (np.zeros((5, 2)), np.zeros(3), np.zeros((1, 2, 2, 3))):
        with pytest.raises(ValueError, match=r"^scene points must be \(H, W, 3\) or \(N, 3\)"):
            points3(bad, "scene points")
    with pytest.raises(ValueError, match="must be floating point, got dtype int64"):
        points3(np.zeros((5, 3), dtype=np.int64), floating=True)
    assert points3(np.zeros((5, 3), dtype=np.int64)).dtype == np.int64
