"""CDR bytes as received from ROS 2 -> what :class:`SessionRecorder` takes (records, arrays).

The bridge subscribes with ``raw=True``, so every message arrives as its CDR bytes and is
decoded here with the rosbags typestore over a memoryview (no rclpy message classes, no
per-point Python): a cloud's ``data`` stays a view of the received buffer. A cloud already in
the session's layout is kept as received (:func:`session_layout_size`); any other layout is
read by :func:`comgrasp.msgs.pointcloud2.cloud_views` (strided views that ``log_cloud`` copies
once).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from comgrasp.msgs import typestore
from comgrasp.msgs.convert import (
    action_of,
    candidates_of,
    outcome_of,
    pose_of,
    stamp_ns,
    transforms_of,
)


def decode(data: bytes | memoryview, typename: str) -> Any:
    """Typestore message of CDR bytes; ValueError (not a deep traceback) when they do not parse."""
    try:  # a memoryview keeps arrays (cloud data) as views of ``data``; bytes would be copied
        return typestore().deserialize_cdr(memoryview(data), typename)
    except Exception as err:  # rosbags raises several types for bad bytes
        msg = f"cannot decode {len(data)} bytes as {typename}: {type(err).__name__}: {err}"
        raise ValueError(msg) from None


def session_layout_size(msg: Any, data: bytes | memoryview) -> int | None:
    """Bytes of ``data`` that are the cloud as ``log_cloud`` would write it, or None.

    None unless the cloud already has the session's layout: little-endian CDR, fields exactly
    x, y, z (and rgb) FLOAT32 at 0, 4, 8 (12), point_step 12 (16), unpadded rows
    (docs/session-format.md). The size leaves out the alignment padding some middlewares add
    after the last field, so the kept bytes equal rosbags' ``serialize_cdr``.
    """
    if len(data) < 2 or data[1] != 1 or msg.is_bigendian:
        return None
    layout = [(str(f.name), int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields]
    xyz = [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1)]
    if layout == xyz:
        step = 12
    elif layout == [*xyz, ("rgb", 12, 7, 1)]:
        step = 16
    else:
        return None
    width, height = int(msg.width), int(msg.height)
    points = np.asarray(msg.data)
    if (
        int(msg.point_step) != step
        or int(msg.row_step) != step * width
        or points.size != step * width * height
    ):
        return None
    # [prefix][uint32 len][points][bool is_dense]: the prefix as rosbags writes it (cloud_cdr)
    store = typestore()
    empty = store.types[msg.__msgtype__](
        header=msg.header,
        height=height,
        width=width,
        fields=msg.fields,
        is_bigendian=False,
        point_step=step,
        row_step=step * width,
        data=np.empty(0, dtype=np.uint8),
        is_dense=bool(msg.is_dense),
    )
    size = len(store.serialize_cdr(empty, msg.__msgtype__)) + points.size
    if size > len(data) or len(data) - size > 3 or any(bytes(data[size:])):
        return None
    return size


__all__ = [
    "action_of",
    "candidates_of",
    "decode",
    "outcome_of",
    "pose_of",
    "session_layout_size",
    "stamp_ns",
    "transforms_of",
]
