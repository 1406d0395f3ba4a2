"""The one PointCloud2 decoder: every layout the sources send, and one-line errors for bad ones."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from comgrasp.msgs import typestore
from comgrasp.msgs.pointcloud2 import cloud_of, cloud_views
from comgrasp.recorder import ros_messages as rm


def _cloud(
    fields: list[tuple[str, int, int]],
    data: np.ndarray,
    *,
    height: int,
    width: int,
    step: int,
    row_step: int | None = None,
    big: bool = False,
) -> Any:
    store = typestore()
    field = store.types["sensor_msgs/msg/PointField"]
    return store.types["sensor_msgs/msg/PointCloud2"](
        header=rm.header(7, "cam"),
        height=height,
        width=width,
        fields=[field(name=n, offset=o, datatype=t, count=1) for n, o, t in fields],
        is_bigendian=big,
        point_step=step,
        row_step=step * width if row_step is None else row_step,
        data=np.ascontiguousarray(data).view(np.uint8).reshape(-1),
        is_dense=False,
    )


_XYZ = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)]


def test_the_session_layout_round_trips_with_colours() -> None:
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(4, 5, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, size=(4, 5, 3), dtype=np.uint8)
    msg = rm.pointcloud2(rm.copy_cloud(pts, rgb), frame_id="cam", stamp_ns=11)
    cloud = cloud_of(msg)
    np.testing.assert_array_equal(cloud.points, pts)
    np.testing.assert_array_equal(cloud.rgb, rgb)
    assert (cloud.frame_id, cloud.stamp_ns) == ("cam", 11)
    assert cloud.points.flags.c_contiguous and cloud.points.flags.writeable
    assert cloud.points.dtype == np.float32 and cloud.rgb is not None


def test_float64_big_endian_and_separate_colour_fields() -> None:
    xyz = np.arange(12, dtype=">f8").reshape(4, 3)
    rows = np.zeros((4, 32), np.uint8)
    rows[:, :24] = xyz.view(np.uint8).reshape(4, 24)
    rows[:, 24:27] = [[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12]]
    fields = [("x", 0, 8), ("y", 8, 8), ("z", 16, 8), ("r", 24, 2), ("g", 25, 2), ("b", 26, 2)]
    cloud = cloud_of(_cloud(fields, rows, height=1, width=4, step=32, big=True))
    np.testing.assert_array_equal(cloud.points, xyz.astype(np.float32))
    assert cloud.rgb is not None
    np.testing.assert_array_equal(cloud.rgb[1], [4, 5, 6])


def test_packed_colour_in_either_byte_order() -> None:
    pts = np.zeros((2, 3), np.float32)
    packed = np.array([0x00102030, 0x00A0B0C0], dtype=np.uint32)
    for big in (False, True):
        order = ">" if big else "<"
        rows = np.zeros((2, 16), np.uint8)
        rows[:, :12] = pts.astype(order + "f4").view(np.uint8).reshape(2, 12)
        rows[:, 12:16] = packed.astype(order + "u4").view(np.uint8).reshape(2, 4)
        msg = _cloud([*_XYZ, ("rgb", 12, 6)], rows, height=1, width=2, step=16, big=big)
        assert cloud_of(msg).rgb.tolist() == [[0x10, 0x20, 0x30], [0xA0, 0xB0, 0xC0]]


def test_views_share_the_buffer() -> None:
    pts = np.arange(24, dtype=np.float32).reshape(2, 4, 3)
    msg = _cloud(_XYZ, pts, height=2, width=4, step=12)
    views = cloud_views(msg)
    assert not views.points.flags.owndata
    np.testing.assert_array_equal(views.points, pts)


@pytest.mark.parametrize(
    ("fields", "size", "step", "row_step", "match"),
    [
        ([("x", 0, 7), ("y", 4, 7)], 24, 12, None, "'z' missing"),
        ([("x", 0, 7), ("y", 4, 7), ("z", 8, 2)], 24, 12, None, "'z' missing or not FLOAT32"),
        ([("x", 0, 7), ("y", 4, 7), ("z", 10, 7)], 24, 12, None, "lies outside the 12-byte"),
        ([*_XYZ, ("rgb", 12, 2)], 32, 16, None, "packed 4-byte"),
        ([*_XYZ, ("rgb", 14, 7)], 32, 16, None, "lies outside the 16-byte"),
        (_XYZ, 20, 12, None, "holds 20 bytes"),
        (_XYZ, 28, 12, None, "holds 28 bytes"),
        (_XYZ, 24, 12, 8, "holds 24 bytes"),
        ([("x", 0, 7), ("y", 4, 7), ("z", 8, 9)], 24, 12, None, "not FLOAT32/FLOAT64"),
    ],
)
def test_bad_clouds_get_one_line_errors(
    fields: list[tuple[str, int, int]], size: int, step: int, row_step: int | None, match: str
) -> None:
    msg = _cloud(fields, np.zeros(size, np.uint8), height=1, width=2, step=step, row_step=row_step)
    with pytest.raises(ValueError, match=match) as info:
        cloud_views(msg)
    assert "\n" not in str(info.value)


def test_a_huge_header_is_refused_before_any_allocation() -> None:
    msg = _cloud(_XYZ, np.zeros(24, np.uint8), height=1, width=2, step=12)
    msg.height, msg.width, msg.row_step = 1 << 20, 1 << 20, 12 << 20
    with pytest.raises(ValueError, match="holds 24 bytes"):
        cloud_of(msg)
