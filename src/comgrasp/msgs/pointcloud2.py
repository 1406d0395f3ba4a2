"""The one ``sensor_msgs/PointCloud2`` decoder: points and colours of any cloud layout.

The session reader, the bag importer and the ROS 2 bridge all read clouds here. Coordinates
may be FLOAT32 or FLOAT64 at any offsets, either byte order, rows padded or not; colour is a
packed 0x00RRGGBB ``rgb``/``rgba`` field (4 bytes: UINT32, INT32 or FLOAT32 bits) or separate
``r``, ``g``, ``b`` fields. Every field and the data length are checked against the header
before anything is read or allocated, and a bad cloud raises ValueError with one line saying
why. Points and colours are strided views of the message's buffer (no copy: the bridge hands
them to ``log_cloud``, which copies once); :func:`cloud_of` returns owned float32 and uint8
arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from comgrasp.msgs.convert import stamp_ns

#: sensor_msgs/msg/PointField datatypes (numpy kind + size, byte order added per cloud).
POINTFIELD_TYPES: Final = {
    1: "i1",
    2: "u1",
    3: "i2",
    4: "u2",
    5: "i4",
    6: "u4",
    7: "f4",
    8: "f8",
}
_NAMES: Final = {1: "INT8", 2: "UINT8", 3: "INT16", 4: "UINT16", 5: "INT32", 6: "UINT32"}
_NAMES_F: Final = {7: "FLOAT32", 8: "FLOAT64"}
_COORD_TYPES: Final = frozenset({7, 8})
_PACKED_COLOUR_TYPES: Final = frozenset({5, 6, 7})  # 4 bytes holding 0x00RRGGBB


@dataclass(frozen=True)
class CloudMessage:
    """A decoded point cloud: points (H, W, 3) or (N, 3) with NaN holes, rgb alike or None."""

    points: NDArray[Any]
    rgb: NDArray[np.uint8] | None
    frame_id: str
    stamp_ns: int


def _type_name(datatype: int) -> str:
    return {**_NAMES, **_NAMES_F}.get(datatype, f"datatype {datatype}")


def cloud_views(msg: Any) -> CloudMessage:
    """Points and colours of a decoded PointCloud2 as views of its data (no copy).

    ValueError (one line) when x, y or z is missing or not FLOAT32/FLOAT64, a field lies
    outside the point, the row step is shorter than a row, or the data holds fewer bytes
    than height x row_step (the last row's padding may be left out) or more.
    """
    fields = {str(f.name): (int(f.offset), int(f.datatype)) for f in msg.fields}
    height, width = int(msg.height), int(msg.width)
    step, row_step = int(msg.point_step), int(msg.row_step)
    order = ">" if msg.is_bigendian else "<"
    for name in ("x", "y", "z"):
        if name not in fields or fields[name][1] not in _COORD_TYPES:
            have = ", ".join(f"{k}:{_type_name(v[1])}" for k, v in fields.items()) or "none"
            msg_text = f"cloud field {name!r} missing or not FLOAT32/FLOAT64 (fields: {have})"
            raise ValueError(msg_text)
    colour = next((c for c in ("rgb", "rgba") if c in fields), None)
    if colour is not None and fields[colour][1] not in _PACKED_COLOUR_TYPES:
        msg_text = (
            f"cloud field {colour!r} is {_type_name(fields[colour][1])}, expected a packed "
            "4-byte 0x00RRGGBB (UINT32, INT32 or FLOAT32)"
        )
        raise ValueError(msg_text)
    separate = colour is None and all(c in fields for c in "rgb")
    used = ["x", "y", "z", *([colour] if colour else []), *("rgb" if separate else "")]
    for name in used:
        offset, datatype = fields[name]
        code = POINTFIELD_TYPES.get(datatype)
        if code is None:
            msg_text = f"cloud field {name!r} has unknown datatype {datatype}"
            raise ValueError(msg_text)
        if offset < 0 or offset + int(code[1]) > step:
            msg_text = f"cloud field {name!r} at byte {offset} lies outside the {step}-byte point"
            raise ValueError(msg_text)
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if height * width == 0:
        return CloudMessage(
            np.zeros((0, 3), np.float32), None, str(msg.header.frame_id), stamp_ns(msg.header)
        )
    needed = (height - 1) * row_step + width * step
    if row_step < width * step or not needed <= data.size <= height * row_step:
        msg_text = (
            f"cloud data holds {data.size} bytes, expected {height} rows x {row_step} "
            f"(width {width} x point_step {step})"
        )
        raise ValueError(msg_text)
    buf = data.data

    def view(name: str, shape: tuple[int, ...] = ()) -> NDArray[Any]:
        offset, datatype = fields[name]
        dtype = np.dtype(order + POINTFIELD_TYPES[datatype])
        return np.ndarray(
            (height, width, *shape),
            dtype=dtype,
            buffer=buf,
            offset=offset,
            strides=(row_step, step, *((dtype.itemsize,) if shape else ())),
        )

    (x0, tx), (y0, ty), (z0, tz) = fields["x"], fields["y"], fields["z"]
    size = int(POINTFIELD_TYPES[tx][1])
    points: NDArray[Any]
    if tx == ty == tz and (y0, z0) == (x0 + size, x0 + 2 * size):
        points = view("x", (3,))
    else:  # unusual layouts: one gather copy
        points = np.stack([view("x"), view("y"), view("z")], axis=-1)
    rgb: NDArray[np.uint8] | None = None
    if colour is not None:  # 0x00RRGGBB: bytes B, G, R (little endian) or _, R, G, B (big)
        at = fields[colour][0] + (1 if msg.is_bigendian else 0)
        packed = np.ndarray(
            (height, width, 3), dtype=np.uint8, buffer=buf, offset=at, strides=(row_step, step, 1)
        )
        rgb = packed if msg.is_bigendian else packed[..., ::-1]
    elif separate:
        rgb = np.stack([view(c) for c in "rgb"], axis=-1).astype(np.uint8, copy=False)
    if height == 1:
        points = points[0]
        rgb = None if rgb is None else rgb[0]
    return CloudMessage(points, rgb, str(msg.header.frame_id), stamp_ns(msg.header))


def cloud_of(msg: Any) -> CloudMessage:
    """Points (float32) and colours (uint8) of a decoded PointCloud2, as owned arrays.

    ValueError (one line) for a bad cloud, as :func:`cloud_views`.
    """
    views = cloud_views(msg)
    points = np.array(views.points, dtype=np.float32, order="C")
    rgb = None if views.rgb is None else np.array(views.rgb, dtype=np.uint8, order="C")
    return CloudMessage(points, rgb, views.frame_id, views.stamp_ns)


__all__ = ["POINTFIELD_TYPES", "CloudMessage", "cloud_of", "cloud_views"]
