"""TF buffer: single hops are the recorded bits, chains compose, dynamic TF interpolates."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from comgrasp.dataset.tf_buffer import TfBuffer, TransformLookupError, slerp
from comgrasp.errors import SessionError
from comgrasp.records import Transform
from comgrasp.transforms import invert, matrix_from_tq

Q45Z = (0.0, 0.0, 0.3826834323650898, 0.9238795325112867)


def tf(
    parent: str,
    child: str,
    t: tuple[float, float, float],
    q: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0),
    stamp: int = 0,
) -> Transform:
    """A ``parent_from_child`` transform at a stamp."""
    return Transform(parent, child, t, (q[0], q[1], q[2], q[3]), stamp)


def test_single_hop_static_is_exactly_matrix_from_tq() -> None:
    buffer = TfBuffer(static_transforms=[tf("link_tcp", "cam", (0.01, 0.05, 0.02), Q45Z)])
    got = buffer.lookup("link_tcp", "cam", 123)
    assert np.array_equal(got, matrix_from_tq((0.01, 0.05, 0.02), Q45Z))
    back = buffer.lookup("cam", "link_tcp", 123)
    assert np.array_equal(back, invert(got))


def test_leading_slash_frames_are_the_same_frame() -> None:
    buffer = TfBuffer(static_transforms=[tf("/world", "/link_base", (1.0, 0.0, 0.0))])
    assert buffer.lookup("world", "link_base", 0)[0, 3] == 1.0


def test_chain_through_common_ancestor() -> None:
    buffer = TfBuffer(
        static_transforms=[
            tf("world", "base", (1.0, 0.0, 0.0), Q45Z),
            tf("base", "tcp", (0.0, 0.0, 0.5)),
            tf("tcp", "cam", (0.0, 0.1, 0.0)),
            tf("world", "scene_cam", (0.0, 2.0, 1.0)),
        ]
    )
    world_from_cam = buffer.lookup("world", "cam", 0)
    expected = (
        matrix_from_tq((1.0, 0.0, 0.0), Q45Z)
        @ matrix_from_tq((0.0, 0.0, 0.5), (0, 0, 0, 1))
        @ matrix_from_tq((0.0, 0.1, 0.0), (0, 0, 0, 1))
    )
    np.testing.assert_allclose(world_from_cam, expected, atol=1e-15)
    scene_from_cam = buffer.lookup("scene_cam", "cam", 0)
    np.testing.assert_allclose(
        scene_from_cam, invert(buffer.lookup("world", "scene_cam", 0)) @ world_from_cam, atol=1e-12
    )


def test_dynamic_interpolation_linear_and_slerp() -> None:
    q0 = (0.0, 0.0, 0.0, 1.0)
    q1 = tuple(Rotation.from_euler("z", 90, degrees=True).as_quat())
    buffer = TfBuffer(
        [tf("base", "tcp", (0.0, 0.0, 0.0), q0, 100), tf("base", "tcp", (1.0, 2.0, 0.0), q1, 200)]
    )
    m = buffer.lookup("base", "tcp", 125)
    np.testing.assert_allclose(m[:3, 3], [0.25, 0.5, 0.0])
    want = Slerp([0, 1], Rotation.from_quat([q0, q1]))([0.25]).as_matrix()[0]
    np.testing.assert_allclose(m[:3, :3], want, atol=1e-12)
    assert np.array_equal(buffer.lookup("base", "tcp", 200), matrix_from_tq((1.0, 2.0, 0.0), q1))
    assert np.array_equal(buffer.lookup("base", "tcp", 0), buffer.lookup("base", "tcp", 200))


def test_errors_are_typed_and_say_why() -> None:
    buffer = TfBuffer(
        [
            tf("base", "tcp", (0.0, 0.0, 0.0), stamp=100),
            tf("base", "tcp", (0.0, 0.0, 1.0), stamp=200),
        ],
        [tf("world", "table", (0.0, 0.0, 0.0))],
    )
    with pytest.raises(TransformLookupError, match="extrapolation"):
        buffer.lookup("base", "tcp", 300)
    with pytest.raises(TransformLookupError, match="unknown frame 'cam'"):
        buffer.lookup("base", "cam", 150)
    with pytest.raises(SessionError, match="not connected"):
        buffer.lookup("world", "tcp", 150)
    with pytest.raises(ValueError, match="two parents"):
        buffer.add(tf("world", "tcp", (0.0, 0.0, 0.0)))
    tolerant = TfBuffer([tf("base", "tcp", (0.0, 0.0, 1.0), stamp=100)], tolerance_ns=5)
    assert tolerant.lookup("base", "tcp", 104)[2, 3] == 1.0


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
        lambda v: sum(x * x for x in v) > 0.1
    ),
    st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
        lambda v: sum(x * x for x in v) > 0.1
    ),
    st.floats(0.0, 1.0),
)
def test_slerp_is_unit_and_hits_both_ends(a: list[float], b: list[float], ratio: float) -> None:
    q0, q1 = np.array(a), np.array(b)
    out = slerp(q0, q1, ratio)
    assert np.linalg.norm(out) == pytest.approx(1.0)
    r_start = Rotation.from_quat(slerp(q0, q1, 0.0)).as_matrix()
    r_end = Rotation.from_quat(slerp(q0, q1, 1.0)).as_matrix()
    np.testing.assert_allclose(r_start, Rotation.from_quat(q0).as_matrix(), atol=1e-9)
    np.testing.assert_allclose(r_end, Rotation.from_quat(q1).as_matrix(), atol=1e-9)
