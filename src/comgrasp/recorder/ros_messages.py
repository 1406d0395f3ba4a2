"""Records and numpy arrays -> ROS 2 messages of the typestore, and their CDR bytes.

Point clouds get their CDR bytes built here with numpy (one buffer, no per-point Python):
the prefix (header, fields, steps) is serialized by rosbags for an empty cloud and the
point data is laid out behind it, which the tests prove equal to rosbags' own
``serialize_cdr``. Every other message goes through ``typestore().serialize_cdr``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Final, get_type_hints

import numpy as np
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.array_checks import points3
from comgrasp.msgs import typestore
from comgrasp.recorder.point_packing import COMPILED_PACKING, pack_records
from comgrasp.records import ActionRecord, GraspCandidate, OutcomeRecord, Pose, Transform, Vec3

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

    from comgrasp.recorder.buffer_pool import BufferPool

#: PointField datatype FLOAT32 (sensor_msgs/msg/PointField).
POINTFIELD_FLOAT32 = 7
_NS_PER_S = 1_000_000_000
#: One point of a cloud with colour: x, y, z float32 then the packed rgb bytes (B, G, R, 0).
_RECORD16 = np.dtype(
    {
        "names": ["xyz", "b", "g", "r", "pad"],
        "formats": ["V12", "u1", "u1", "u1", "u1"],
        "offsets": [0, 12, 13, 14, 15],
        "itemsize": 16,
    }
)


def _store() -> Typestore:
    return typestore()


def _new(typename: str, **fields: Any) -> Any:
    return _store().types[typename](**fields)


def header(stamp_ns: int, frame_id: str) -> Any:
    """``std_msgs/msg/Header`` of a stamp in ns (non-negative) and a frame id."""
    if stamp_ns < 0:
        msg = f"stamp_ns must be >= 0, got {stamp_ns}"
        raise ValueError(msg)
    sec, nanosec = divmod(int(stamp_ns), _NS_PER_S)
    stamp = _new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
    return _new("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


def _point(xyz: Sequence[float]) -> Any:
    return _new("geometry_msgs/msg/Point", x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _quat(xyzw: Sequence[float]) -> Any:
    return _new(
        "geometry_msgs/msg/Quaternion",
        x=float(xyzw[0]),
        y=float(xyzw[1]),
        z=float(xyzw[2]),
        w=float(xyzw[3]),
    )


def pose_msg(pose: Pose) -> Any:
    """``geometry_msgs/msg/Pose`` of a :class:`Pose`."""
    return _new(
        "geometry_msgs/msg/Pose",
        position=_point(pose.position),
        orientation=_quat(pose.orientation_xyzw),
    )


def pose_stamped(pose: Pose, *, frame_id: str, stamp_ns: int) -> Any:
    """``geometry_msgs/msg/PoseStamped`` of a pose in ``frame_id``."""
    return _new(wk.TYPE_POSE_STAMPED, header=header(stamp_ns, frame_id), pose=pose_msg(pose))


def tf_message(transforms: Sequence[Transform]) -> Any:
    """``tf2_msgs/msg/TFMessage`` holding ``parent_from_child`` transforms with their stamps."""
    items = []
    for tf in transforms:
        t = tf.translation
        transform = _new(
            "geometry_msgs/msg/Transform",
            translation=_new(
                "geometry_msgs/msg/Vector3", x=float(t[0]), y=float(t[1]), z=float(t[2])
            ),
            rotation=_quat(tf.rotation_xyzw),
        )
        items.append(
            _new(
                "geometry_msgs/msg/TransformStamped",
                header=header(tf.stamp_ns, tf.parent),
                child_frame_id=tf.child,
                transform=transform,
            )
        )
    return _new(wk.TYPE_TFMESSAGE, transforms=items)


def _as_is(value: Any) -> Any:
    return value


def _float64_array(values: Sequence[float]) -> NDArray[np.float64]:
    return np.asarray(values, dtype=np.float64).reshape(-1)


#: How a record field of each declared type becomes a message field: a ``comgrasp_msgs``
#: message holds the fields of its record (``comgrasp.records``) under the same names.
_FIELD_OF_TYPE: Final[dict[Any, Callable[[Any], Any]]] = {
    int: int,
    float: float,
    bool: bool,
    str: _as_is,
    Pose: pose_msg,
    Vec3: _point,
    tuple[float, ...]: _float64_array,
}


def _field_makers(record_type: type) -> tuple[tuple[str, Callable[[Any], Any]], ...]:
    hints = get_type_hints(record_type)
    return tuple((f.name, _FIELD_OF_TYPE[hints[f.name]]) for f in fields(record_type))


_FIELD_MAKERS: Final = {t: _field_makers(t) for t in (GraspCandidate, ActionRecord, OutcomeRecord)}


def _record_fields(record: GraspCandidate | ActionRecord | OutcomeRecord) -> dict[str, Any]:
    """The message fields of a record: each of its fields, converted by its declared type."""
    return {name: make(getattr(record, name)) for name, make in _FIELD_MAKERS[type(record)]}


def candidate_msg(candidate: GraspCandidate) -> Any:
    """``comgrasp_msgs/msg/GraspCandidate`` of a :class:`GraspCandidate`."""
    return _new(wk.TYPE_CANDIDATE, **_record_fields(candidate))


def candidate_array(
    candidates: Sequence[GraspCandidate],
    *,
    object_id: str,
    strategy: str,
    stamp_ns: int,
    frame_id: str = wk.FRAME_BASE,
) -> Any:
    """``comgrasp_msgs/msg/GraspCandidateArray``: the candidate set, poses in ``frame_id``."""
    return _new(
        wk.TYPE_CANDIDATE_ARRAY,
        header=header(stamp_ns, frame_id),
        object_id=object_id,
        strategy=strategy,
        candidates=[candidate_msg(c) for c in candidates],
    )


def action_msg(action: ActionRecord, *, stamp_ns: int) -> Any:
    """``comgrasp_msgs/msg/GraspAction`` of an :class:`ActionRecord`."""
    return _new(wk.TYPE_ACTION, header=header(stamp_ns, ""), **_record_fields(action))


def outcome_msg(outcome: OutcomeRecord, *, stamp_ns: int) -> Any:
    """``comgrasp_msgs/msg/GraspOutcome`` of an :class:`OutcomeRecord`."""
    return _new(wk.TYPE_OUTCOME, header=header(stamp_ns, ""), **_record_fields(outcome))


def event_msg(
    event: str, *, episode: int, trial: int, phase: str, detail: str, stamp_ns: int
) -> Any:
    """``comgrasp_msgs/msg/TrialEvent``: a boundary or milestone of a trial."""
    return _new(
        wk.TYPE_TRIAL_EVENT,
        header=header(stamp_ns, ""),
        episode=int(episode),
        trial=int(trial),
        phase=phase,
        event=event,
        detail=detail,
    )


def serialize(msg: Any, typename: str) -> bytes | memoryview:
    """CDR bytes of a typestore message (little endian, with encapsulation header)."""
    data: bytes | memoryview = _store().serialize_cdr(msg, typename)
    return data


# Point clouds --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CloudArrays:
    """A private copy of one cloud as the caller logged it: points (H, W, 3) or (N, 3)."""

    points: NDArray[np.float32]
    rgb: NDArray[np.uint8] | None
    #: pooled buffers under ``points`` and ``rgb`` (empty when numpy owns the memory)
    buffers: tuple[NDArray[np.uint8], ...] = ()

    def __post_init__(self) -> None:
        points3(self.points)
        if self.rgb is not None and self.rgb.shape != self.points.shape:
            msg = f"rgb must have the shape of points {self.points.shape}, got {self.rgb.shape}"
            raise ValueError(msg)

    @property
    def height_width(self) -> tuple[int, int]:
        """(height, width): organized clouds keep H x W, unorganized ones are 1 x N."""
        if self.points.ndim == 3:
            return int(self.points.shape[0]), int(self.points.shape[1])
        return 1, int(self.points.shape[0])


def _pooled_array(
    pool: BufferPool | None, shape: tuple[int, ...], dtype: Any
) -> tuple[Any, NDArray[np.uint8] | None]:
    """An empty C-contiguous array, over a pooled buffer when there is a pool."""
    if pool is None:
        return np.empty(shape, dtype=dtype), None
    buffer = pool.take(int(np.prod(shape)) * np.dtype(dtype).itemsize)
    return buffer.view(dtype).reshape(shape), buffer


def copy_cloud(points: object, rgb: object | None, pool: BufferPool | None = None) -> CloudArrays:
    """Check a logged cloud and copy it once into contiguous arrays the caller may not touch.

    With ``pool`` the copies live in recycled buffers (``CloudArrays.buffers``); whoever is
    done with the copy gives them back.
    """
    pts = points3(points, floating=True)
    col = None
    if rgb is not None:
        col = np.asarray(rgb)
        if col.shape != pts.shape:
            msg = f"rgb must have the shape of points {pts.shape}, got {col.shape}"
            raise ValueError(msg)
        if col.dtype != np.uint8:
            msg = f"rgb must be uint8, got dtype {col.dtype}"
            raise ValueError(msg)
    pts_copy, pts_buffer = _pooled_array(pool, pts.shape, np.float32)
    np.copyto(pts_copy, pts, casting="same_kind")
    buffers = [] if pts_buffer is None else [pts_buffer]
    rgb_copy: NDArray[np.uint8] | None = None
    if col is not None:
        rgb_copy, rgb_buffer = _pooled_array(pool, col.shape, np.uint8)
        np.copyto(rgb_copy, col)
        if rgb_buffer is not None:
            buffers.append(rgb_buffer)
    return CloudArrays(points=pts_copy, rgb=rgb_copy, buffers=tuple(buffers))


def cloud_fields(with_rgb: bool) -> list[Any]:
    """PointFields x, y, z FLOAT32 at 0, 4, 8 and, with colour, rgb FLOAT32 at 12."""
    names = [("x", 0), ("y", 4), ("z", 8)] + ([("rgb", 12)] if with_rgb else [])
    return [
        _new(
            "sensor_msgs/msg/PointField",
            name=name,
            offset=offset,
            datatype=POINTFIELD_FLOAT32,
            count=1,
        )
        for name, offset in names
    ]


def pointcloud2(
    cloud: CloudArrays, *, frame_id: str, stamp_ns: int, is_dense: bool | None = None
) -> Any:
    """A ``sensor_msgs/msg/PointCloud2`` message object (for rosbags users and the tests)."""
    dense = bool(not np.isnan(cloud.points).any()) if is_dense is None else is_dense
    return _cloud_message(
        cloud, frame_id=frame_id, stamp_ns=stamp_ns, data=pack_points(cloud), is_dense=dense
    )


def _cloud_message(
    cloud: CloudArrays, *, frame_id: str, stamp_ns: int, data: NDArray[np.uint8], is_dense: bool
) -> Any:
    """The PointCloud2 of a cloud's layout (x, y, z float32 [+ rgb]) holding ``data``."""
    height, width = cloud.height_width
    step = 16 if cloud.rgb is not None else 12
    return _new(
        wk.TYPE_POINTCLOUD2,
        header=header(stamp_ns, frame_id),
        height=height,
        width=width,
        fields=cloud_fields(cloud.rgb is not None),
        is_bigendian=False,
        point_step=step,
        row_step=step * width,
        data=data,
        is_dense=is_dense,
    )


def pack_points(cloud: CloudArrays, out: NDArray[np.uint8] | None = None) -> NDArray[np.uint8]:
    """Point data bytes (little endian, point_step 12 or 16) of a cloud, into ``out`` if given."""
    n = cloud.points.size // 3
    step = 16 if cloud.rgb is not None else 12
    if out is None:
        out = np.empty(n * step, dtype=np.uint8)
    if out.shape != (n * step,):
        msg = f"out must hold {n * step} bytes, got shape {out.shape}"
        raise ValueError(msg)
    _pack_into(cloud, out)
    return out


def _pack_into(cloud: CloudArrays, out: NDArray[np.uint8]) -> bool:
    """Pack the cloud's point records into ``out`` (sized by the caller); True if any NaN."""
    if COMPILED_PACKING and out.ctypes.data % 4 == 0:
        return pack_records(cloud.points, cloud.rgb, out)
    has_nan = bool(np.isnan(cloud.points).any())
    if cloud.rgb is None:
        out.view("<f4")[:] = cloud.points.reshape(-1)
        return has_nan
    # Copy each point's 12 bytes as one opaque item and the colour byte-wise into a 16-byte
    # record (little endian 0x00RRGGBB = bytes B, G, R, 0): long inner loops, no per-point
    # Python, twice as fast as a strided float copy.
    n = cloud.points.size // 3
    records = out.view(_RECORD16)
    records["xyz"] = cloud.points.reshape(n, 3).view(np.void(12)).reshape(n)
    colour = cloud.rgb.reshape(n, 3)
    records["b"] = colour[:, 2]
    records["g"] = colour[:, 1]
    records["r"] = colour[:, 0]
    records["pad"] = 0
    return has_nan


def cloud_cdr(
    cloud: CloudArrays, *, frame_id: str, stamp_ns: int, pool: BufferPool | None = None
) -> memoryview:
    """CDR bytes of the cloud's PointCloud2, built in one buffer (equal to ``serialize_cdr``).

    With ``pool`` the buffer is a recycled ``uint8`` array (the memoryview's ``obj``).
    """
    step = 16 if cloud.rgb is not None else 12
    empty = _cloud_message(
        cloud,
        frame_id=frame_id,
        stamp_ns=stamp_ns,
        data=np.empty(0, dtype=np.uint8),
        is_dense=True,  # not part of the prefix: it is the message's last byte
    )
    # serialize_cdr of an empty cloud ends in: uint32 len(data) = 0, uint8 is_dense.
    prefix = bytes(_store().serialize_cdr(empty, wk.TYPE_POINTCLOUD2))[:-5]
    n_bytes = (cloud.points.size // 3) * step
    buf, pooled = _pooled_array(pool, (len(prefix) + 4 + n_bytes + 1,), np.uint8)
    buf[: len(prefix)] = np.frombuffer(prefix, dtype=np.uint8)
    buf[len(prefix) : len(prefix) + 4] = np.frombuffer(
        np.array([n_bytes], dtype="<u4").tobytes(), dtype=np.uint8
    )
    has_nan = _pack_into(cloud, buf[len(prefix) + 4 : len(prefix) + 4 + n_bytes])
    buf[-1] = 0 if has_nan else 1
    if pooled is not None:
        return memoryview(pooled)  # type: ignore[arg-type]  # ndarray exports its buffer
    return memoryview(buf.data).cast("B")
