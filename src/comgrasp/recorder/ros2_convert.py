"""CDR bytes as received from ROS 2 -> what :class:`SessionRecorder` takes (records, arrays).

The bridge subscribes with ``raw=True``, so every message arrives as its CDR bytes and is
decoded here with the rosbags typestore over a memoryview (no rclpy message classes, no
per-point Python): a cloud's ``data`` stays a view of the received buffer. A cloud already in
the session's layout is kept as received (:func:`session_layout_size`); any other layout gives
strided numpy views of x, y, z (and rgb) at the fields' offsets, which ``log_cloud`` copies once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from comgrasp.msgs import typestore
from comgrasp.msgs.convert import (
    action_of,
    candidates_of,
    outcome_of,
    pose_of,
    stamp_ns,
    transforms_of,
)

#: sensor_msgs/msg/PointField datatypes we read for coordinates.
_FLOAT_TYPES: Final[dict[int, np.dtype[Any]]] = {7: np.dtype("<f4"), 8: np.dtype("<f8")}
_RGB_TYPES: Final = frozenset({6, 7})  # UINT32 or FLOAT32 holding 0x00RRGGBB


def decode(data: bytes | memoryview, typename: str) -> Any:
    """Typestore message of CDR bytes; ValueError (not a deep traceback) when they do not parse."""
    try:  # a memoryview keeps arrays (cloud data) as views of ``data``; bytes would be copied
        return typestore().deserialize_cdr(memoryview(data), typename)
    except Exception as err:  # rosbags raises several types for bad bytes
        msg = f"cannot decode {len(data)} bytes as {typename}: {type(err).__name__}: {err}"
        raise ValueError(msg) from None


@dataclass(frozen=True, slots=True)
class CloudViews:
    """A received cloud as views of its buffer: points (H, W, 3) or (N, 3), rgb alike or None."""

    points: NDArray[np.floating[Any]]
    rgb: NDArray[np.uint8] | None
    frame_id: str
    stamp_ns: int


def cloud_views(msg: Any) -> CloudViews:
    """Strided views of x, y, z (and rgb as R, G, B) of a decoded PointCloud2, no copy.

    Handles any point_step, row padding and extra fields (a RealSense cloud has x, y, z, rgb
    at 0, 4, 8, 16 with point_step 20 or more); ValueError when x, y, z are missing.
    """
    if msg.is_bigendian:
        msg_text = "big-endian clouds are not supported"
        raise ValueError(msg_text)
    fields = {str(f.name): (int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields}
    height, width = int(msg.height), int(msg.width)
    step, row_step = int(msg.point_step), int(msg.row_step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if row_step < step * width or data.size < row_step * height:
        msg_text = (
            f"cloud data holds {data.size} bytes, expected {height} rows x {row_step} "
            f"(width {width} x point_step {step})"
        )
        raise ValueError(msg_text)
    coords = []
    for name in ("x", "y", "z"):
        if name not in fields or fields[name][1] not in _FLOAT_TYPES:
            msg_text = f"cloud field {name!r} missing or not FLOAT32/FLOAT64 (fields: {fields})"
            raise ValueError(msg_text)
        coords.append(fields[name])
    dtype = _FLOAT_TYPES[coords[0][1]]
    offset0 = coords[0][0]
    consecutive = all(c[1] == coords[0][1] for c in coords) and [c[0] for c in coords] == [
        offset0 + k * dtype.itemsize for k in range(3)
    ]
    end = max(c[0] + _FLOAT_TYPES[c[1]].itemsize for c in coords)
    if end > step:
        msg_text = f"cloud fields end at byte {end}, beyond point_step {step}"
        raise ValueError(msg_text)
    buf = data.data
    points: NDArray[np.floating[Any]]
    if consecutive:
        points = np.ndarray(
            (height, width, 3),
            dtype=dtype,
            buffer=buf,
            offset=offset0,
            strides=(row_step, step, dtype.itemsize),
        )
    else:  # unusual layouts: one gather copy
        points = np.stack(
            [
                np.ndarray(
                    (height, width),
                    dtype=_FLOAT_TYPES[c[1]],
                    buffer=buf,
                    offset=c[0],
                    strides=(row_step, step),
                )
                for c in coords
            ],
            axis=-1,
        )
    rgb: NDArray[np.uint8] | None = None
    colour = fields.get("rgb") or fields.get("rgba")
    if colour is not None and colour[1] in _RGB_TYPES and colour[0] + 3 <= step:
        # little-endian 0x00RRGGBB: bytes B, G, R at offset, offset + 1, offset + 2
        bgr = np.ndarray(
            (height, width, 3),
            dtype=np.uint8,
            buffer=buf,
            offset=colour[0],
            strides=(row_step, step, 1),
        )
        rgb = bgr[..., ::-1]
    if height == 1:
        points = points[0]
        rgb = None if rgb is None else rgb[0]
    return CloudViews(points, rgb, str(msg.header.frame_id), stamp_ns(msg.header))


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
    "CloudViews",
    "action_of",
    "candidates_of",
    "cloud_views",
    "decode",
    "outcome_of",
    "pose_of",
    "session_layout_size",
    "stamp_ns",
    "transforms_of",
]
