"""A bag's message payloads -> messages of our typestore -> the records a session holds.

Pure: bytes in, decoded messages, TF records, cloud placement and session stamps out; the
records themselves are built by :mod:`comgrasp.msgs.convert` (the same functions the reader
and the ROS 2 bridge use, with the bag's options: partial messages, ids from the trial
windows, receive time as fallback stamp, ROS 1 frame ids).

- A ROS 2 payload is deserialized as it is; a ROS 1 payload is converted to CDR with rosbags'
  ``ros1_to_cdr`` (the ROS 1 ``Header.seq`` is dropped).
- A type our typestore lacks is registered into it from the bag's own definition (additive:
  names we know keep our definition), so the session embeds that definition.
- A type whose name we know but whose fields differ is migrated the way ``rosbags-convert``
  does (missing fields get defaults, extra ones are dropped).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Final

from rosbags.convert.converter import is_same_wireformat, migrate_bytes
from rosbags.interfaces import MessageDefinitionFormat
from rosbags.typesys.store import Typestore

from comgrasp import wellknown as wk
from comgrasp.importers.bag_types import definition_types
from comgrasp.msgs import typestore
from comgrasp.msgs.convert import bare_frame, stamp_ns, transforms_of
from comgrasp.records import Transform

#: Header stamps further than this from receive time are on another clock.
OTHER_CLOCK_NS: Final = 3600 * 1_000_000_000

#: map role of a cloud topic -> (session topic, frame when the cloud names none)
CLOUD_TARGETS: Final[dict[str, tuple[str, str]]] = {
    "grasp_cloud": (wk.TOPIC_CLOUD_GRASP, wk.FRAME_IN_HAND_OPTICAL),
    "lift_cloud": (wk.TOPIC_CLOUD_LIFT, wk.FRAME_IN_HAND_OPTICAL),
    "scene_cloud": (wk.TOPIC_CLOUD_SCENE, wk.FRAME_SCENE_OPTICAL),
}


class MessageConverter:
    """Bag payload -> message object of our typestore (registering foreign types).

    ``registered`` and ``migrated`` list, in the order met, the types taken from the bag's
    definitions and the types migrated to ours.
    """

    def __init__(self, source_store: Typestore, *, is2: bool) -> None:
        self.src = source_store
        self.dst = typestore()
        self.is2 = is2
        self.cache: dict[str, object] = {}
        self.same: dict[str, bool] = {}
        self.registered: list[str] = []
        self.migrated: list[str] = []

    def prepare(self, msgtype: str) -> None:
        if msgtype in self.same:
            return
        if msgtype not in self.dst.fielddefs:
            text, _ = self.src.generate_msgdef(msgtype, ros_version=2)
            types = definition_types(msgtype, MessageDefinitionFormat.MSG, text)
            new = {k: v for k, v in types.items() if k not in self.dst.fielddefs}
            # additive only: names our store already has keep their definition
            self.dst.register(new)
            self.registered.extend(sorted(new))
        same = is_same_wireformat(self.src, self.dst, msgtype, msgtype)
        self.same[msgtype] = same
        if not same:
            self.migrated.append(msgtype)

    def message(self, raw: bytes | memoryview, msgtype: str) -> object:
        self.prepare(msgtype)
        if self.same[msgtype]:
            cdr = raw if self.is2 else self.dst.ros1_to_cdr(raw, msgtype)
        else:
            cdr = migrate_bytes(
                self.src,
                self.dst,
                msgtype,
                msgtype,
                self.cache,
                raw,
                src_is2=self.is2,
                dst_is2=True,
            )
        return self.dst.deserialize_cdr(cdr, msgtype)


class SessionClock:
    """Header stamps -> the session's one clock, the bag's receive time.

    Header stamps of another clock (simulated time next to wall-clock receive time) are
    shifted by one constant offset, measured on the first stamped message, so that TF and
    cloud stamps keep their relative timing and share the time base of every other topic.
    A line saying so goes into ``notes`` when the offset is not zero.
    """

    def __init__(self, notes: list[str]) -> None:
        self.offset_ns: int | None = None
        self.notes = notes

    def session_ns(self, header_ns: int, bag_ns: int) -> int:
        if self.offset_ns is None:
            gap = bag_ns - header_ns
            self.offset_ns = gap if abs(gap) > OTHER_CLOCK_NS else 0
            if self.offset_ns:
                self.notes.append(
                    f"header stamps use another clock than the bag's receive time (simulated "
                    f"time?), {gap / 1e9:.3f} s apart: shifted onto the receive time, the "
                    "session's one time base"
                )
        return header_ns + self.offset_ns

    def tf(self, msg: Any, bag_ns: int) -> list[Transform]:
        """TF records of a tf2 (or ROS 1 tf) message received at ``bag_ns``, on this clock.

        An unset stamp takes the receive time, which needs no shift.
        """
        return [
            dataclasses.replace(t, stamp_ns=self.session_ns(t.stamp_ns, bag_ns))
            if t.stamp_ns != bag_ns
            else t
            for t in transforms_of(msg, fallback_ns=bag_ns, strip_slash=True)
        ]

    def cloud(self, msg: Any, bag_ns: int, default_frame: str) -> tuple[str, int]:
        """(frame id, session stamp) of a PointCloud2 received at ``bag_ns``."""
        frame = bare_frame(str(msg.header.frame_id)) or default_frame
        stamp = self.session_ns(stamp_ns(getattr(msg, "header", None), fallback=bag_ns), bag_ns)
        return frame, stamp


__all__ = ["CLOUD_TARGETS", "OTHER_CLOCK_NS", "MessageConverter", "SessionClock"]
