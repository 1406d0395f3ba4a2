"""Rigid transform helpers: conversions round-trip and match scipy's conventions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from comgrasp.transforms import (
    apply,
    invert,
    matrix_from_quat,
    matrix_from_tq,
    quat_from_matrix,
    rpy_matrix,
    tq_from_matrix,
)


def test_quaternion_round_trip_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    for quat in Rotation.random(50, random_state=4).as_quat():
        r = matrix_from_quat(quat)
        np.testing.assert_allclose(r, Rotation.from_quat(quat).as_matrix(), atol=1e-12)
        q2 = quat_from_matrix(r)
        assert q2[3] >= 0.0
        np.testing.assert_allclose(matrix_from_quat(q2), r, atol=1e-12)
    t = rng.normal(size=3)
    m = matrix_from_tq(t, (0.0, 0.0, 0.0, 1.0))
    np.testing.assert_array_equal(m[:3, 3], t)


def test_rpy_matches_tf2_set_rpy() -> None:
    # tf2's setRPY is fixed-axis x-y-z, i.e. scipy's extrinsic "xyz"
    r = rpy_matrix(np.pi, 0.0, np.pi + 0.3)
    np.testing.assert_allclose(
        r, Rotation.from_euler("xyz", [np.pi, 0.0, np.pi + 0.3]).as_matrix(), atol=1e-12
    )


def test_invert_and_apply() -> None:
    m = matrix_from_tq((0.1, -0.2, 0.3), Rotation.from_euler("z", 30, degrees=True).as_quat())
    pts = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    np.testing.assert_allclose(apply(invert(m), apply(m, pts)), pts, atol=1e-12)
    t, q = tq_from_matrix(m)
    np.testing.assert_allclose(matrix_from_tq(t, q), m, atol=1e-12)


@pytest.mark.parametrize("bad", [(0.0, 0.0, 0.0, 0.0), (np.nan, 0.0, 0.0, 1.0), (1.0, 0.0)])
def test_bad_quaternion_is_a_clear_error(bad: tuple[float, ...]) -> None:
    with pytest.raises(ValueError, match="quaternion"):
        matrix_from_quat(bad)
