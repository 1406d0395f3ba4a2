"""Import a ROS 1 ``.bag``, ROS 2 sqlite3 or ROS 2 MCAP bag into a comgrasp session.

rosbags' readers read the three formats (opened by :mod:`comgrasp.importers.bag_source`,
which also builds service and action types and reads past a foreign ``metadata.yaml``). A
:class:`~comgrasp.importers.topic_map.TopicMap` says which of the lab's topics are the
in-hand and scene clouds, TF, trial events, actions and outcomes; trial windows come from
the events, from a CSV of boundaries, or (neither given) span the whole bag.

Conversions, decided here:

- Mapped PointCloud2 topics become our cloud layout (x, y, z float32 [+ rgb], see
  docs/session-format.md) whatever their field layout (FLOAT64 coordinates, packed ``rgb`` /
  ``rgba`` or separate uint8 ``r, g, b`` fields, big endian, padded points).
- ``/tf`` and ``/tf_static`` become recorder TF (static TF repeats in every trial file).
- Every other topic is copied through under its own name and type. ROS 2 payloads are
  deserialized and serialized again as CDR (the bytes come back equal for little-endian
  input); ROS 1 payloads are converted to CDR with rosbags' ``ros1_to_cdr`` (the ROS 1
  ``Header.seq`` is dropped). A type our typestore lacks is registered into it from the
  bag's own definition, so the session embeds that definition as its ``ros2msg`` schema. A
  type whose name we know but whose fields differ is migrated the way ``rosbags-convert``
  does (missing fields get defaults, extra ones are dropped); the result lists those types.

Messages after the last trial window have no trial file to go into: they are counted in
:attr:`BagImportResult.dropped_messages`, never silently lost. The session is written into
``<out>.importing`` and renamed to ``<out>`` only when complete.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math
import shutil
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from rosbags.convert.converter import is_same_wireformat, migrate_bytes
from rosbags.interfaces import MessageDefinitionFormat

from comgrasp import wellknown as wk
from comgrasp.errors import ComgraspError, ImportDataError, RecorderError
from comgrasp.importers.bag_source import BagSource, open_bag
from comgrasp.importers.bag_types import definition_types
from comgrasp.importers.topic_map import TopicMap
from comgrasp.msgs import typestore
from comgrasp.msgs.pointcloud2 import cloud_views
from comgrasp.recorder import SessionRecorder
from comgrasp.records import ActionRecord, OutcomeRecord, Transform
from comgrasp.storage.ownership import refuse_unless_ours

Progress = Callable[[int, int], None]

SOURCE: Final = "bag"
_BEGIN: Final = frozenset({"trial_begin", "begin", "start", "trial_start"})
_END: Final = frozenset({"trial_end", "trial_aborted", "end", "stop", "trial_stop"})


@dataclass(frozen=True)
class TrialWindow:
    """One trial's span on the bag clock, with what the boundaries say about it."""

    start_ns: int
    end_ns: int
    episode: int = 0
    phase: str = wk.PHASE_TRAIN
    action: int | None = None
    state_key: str = ""
    aborted: bool = False

    def __post_init__(self) -> None:
        if self.start_ns < 0 or self.end_ns < self.start_ns:
            msg = f"trial window [{self.start_ns}, {self.end_ns}] ns is empty or negative"
            raise ValueError(msg)
        if self.episode < 0:
            msg = f"episode must be >= 0, got {self.episode}"
            raise ValueError(msg)
        if self.phase not in (wk.PHASE_TRAIN, wk.PHASE_VALIDATE):
            msg = f"phase must be train or validate, got {self.phase!r}"
            raise ValueError(msg)


@dataclass(frozen=True)
class BagImportResult:
    """What a bag import wrote and what it could not place."""

    path: Path
    trials: int
    messages: int
    clouds: int
    copied_topics: tuple[str, ...]
    migrated_types: tuple[str, ...]
    registered_types: tuple[str, ...]
    dropped_messages: int
    problems: tuple[str, ...] = field(default=())
    #: messages of topics skipped (type not decodable), named in ``problems``
    skipped_messages: int = 0

    def __post_init__(self) -> None:
        counts = (self.trials, self.messages, self.dropped_messages, self.skipped_messages)
        if min(counts) < 0:
            msg = "counts must be non-negative"
            raise ValueError(msg)


# ---------------------------------------------------------------------------------------------
# Trial boundaries


def read_boundaries(path: str | Path) -> list[TrialWindow]:
    """Trial windows of a CSV with ``start_ns, end_ns, episode, trial[, phase, action,
    state_key]`` (header required), sorted by start; overlaps are an error."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise ImportDataError(f"cannot read trial boundaries: {err}", path=p) from None
    reader = csv.DictReader(text.splitlines())
    header = [h.strip().lower() for h in reader.fieldnames or []]
    for col in ("start_ns", "end_ns", "episode", "trial"):
        if col not in header:
            raise ImportDataError("missing required column", path=p, line=1, column=col)
    windows: list[tuple[int, int, TrialWindow]] = []
    for line, raw in enumerate(reader, start=2):
        row = {str(k).strip().lower(): (v or "").strip() for k, v in raw.items() if k is not None}
        if not any(row.values()):
            continue
        values: dict[str, int] = {}
        for col in ("start_ns", "end_ns", "episode", "trial"):
            try:
                values[col] = int(row[col])
            except ValueError:
                raise ImportDataError(
                    f"not an integer: {row[col]!r}", path=p, line=line, column=col
                ) from None
        action: int | None = None
        if row.get("action"):
            try:
                action = int(row["action"])
            except ValueError:
                raise ImportDataError(
                    f"not an integer: {row['action']!r}", path=p, line=line, column="action"
                ) from None
        try:
            window = TrialWindow(
                start_ns=values["start_ns"],
                end_ns=values["end_ns"],
                episode=values["episode"],
                phase=row.get("phase") or wk.PHASE_TRAIN,
                action=action,
                state_key=row.get("state_key", ""),
            )
        except ValueError as err:
            raise ImportDataError(str(err), path=p, line=line) from None
        windows.append((window.start_ns, line, window))
    windows.sort(key=lambda w: (w[0], w[1]))
    for (_, _, a), (_, line, b) in itertools.pairwise(windows):
        if b.start_ns < a.end_ns:
            msg = f"trial window starts at {b.start_ns} ns, before the previous ends ({a.end_ns})"
            raise ImportDataError(msg, path=p, line=line, column="start_ns")
    if not windows:
        raise ImportDataError("no trial boundaries", path=p)
    return [w for _, _, w in windows]


def _event_name(msg: Any) -> str:
    for attr in ("event", "data"):
        value = getattr(msg, attr, None)
        if isinstance(value, str):
            return value.strip().lower()
    return ""


def windows_from_events(events: Sequence[tuple[int, Any]], *, where: str) -> list[TrialWindow]:
    """Trial windows from (bag time ns, message) of a trial-event topic (begin ... end pairs)."""
    out: list[TrialWindow] = []
    begin: tuple[int, Any] | None = None
    for stamp, msg in events:
        name = _event_name(msg)
        if name in _BEGIN:
            if begin is not None:
                msg_text = f"{where}: trial begin at {stamp} ns while a trial is open"
                raise ImportDataError(msg_text)
            begin = (stamp, msg)
        elif name in _END:
            if begin is None:
                raise ImportDataError(f"{where}: trial end at {stamp} ns without a begin")
            phase = str(getattr(begin[1], "phase", "") or wk.PHASE_TRAIN)
            out.append(
                TrialWindow(
                    start_ns=begin[0],
                    end_ns=stamp,
                    episode=int(getattr(begin[1], "episode", 0) or 0),
                    phase=phase if phase in (wk.PHASE_TRAIN, wk.PHASE_VALIDATE) else "train",
                    aborted=name == "trial_aborted",
                )
            )
            begin = None
    if begin is not None:
        raise ImportDataError(f"{where}: the last trial (begun at {begin[0]} ns) never ends")
    if not out:
        raise ImportDataError(f"{where}: no trial begin/end events")
    return out


# ---------------------------------------------------------------------------------------------
# Message conversion


class _Converter:
    """Bag payload -> message object of our typestore (registering foreign types)."""

    def __init__(self, reader: BagSource) -> None:
        self.src = reader.typestore
        self.dst = typestore()
        self.is2 = reader.is2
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


#: Header stamps further than this from receive time are on another clock.
_OTHER_CLOCK_NS = 3600 * 1_000_000_000


def _stamp_ns(msg: Any, fallback: int) -> int:
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return fallback
    ns = int(stamp.sec) * 1_000_000_000 + int(getattr(stamp, "nanosec", getattr(stamp, "nsec", 0)))
    return ns if ns > 0 else fallback


def _frame(name: str) -> str:
    return name.lstrip("/")


def _transforms(msg: Any, fallback_ns: int) -> list[Transform]:
    out = []
    for t in msg.transforms:
        tr, rot = t.transform.translation, t.transform.rotation
        out.append(
            Transform(
                parent=_frame(t.header.frame_id),
                child=_frame(t.child_frame_id),
                translation=(float(tr.x), float(tr.y), float(tr.z)),
                rotation_xyzw=(float(rot.x), float(rot.y), float(rot.z), float(rot.w)),
                stamp_ns=_stamp_ns(t, fallback_ns),
            )
        )
    return out


def _action_record(msg: Any, *, episode: int, trial: int, phase: str) -> ActionRecord:
    return ActionRecord(
        episode=episode,
        trial=trial,
        phase=phase,
        state_key=str(getattr(msg, "state_key", "")),
        action=int(msg.action),
        epsilon=float(getattr(msg, "epsilon", math.nan)),
        explored=bool(getattr(msg, "explored", False)),
        q_values=tuple(float(v) for v in getattr(msg, "q_values", ())),
    )


def _outcome_record(msg: Any, *, episode: int, trial: int) -> OutcomeRecord:
    nan = math.nan
    g = getattr
    return OutcomeRecord(
        episode=episode,
        trial=trial,
        action=int(msg.action),
        delta_theta_deg=float(g(msg, "delta_theta_deg", nan)),
        delta_z_m=float(g(msg, "delta_z_m", nan)),
        theta_deg=float(g(msg, "theta_deg", nan)),
        z_m=float(g(msg, "z_m", nan)),
        n_lift=int(g(msg, "n_lift", 0)),
        valid=bool(g(msg, "valid", True)),
        drop=bool(g(msg, "drop", False)),
        stable=bool(g(msg, "stable", False)),
        regime=str(g(msg, "regime", "")),
        reward=float(g(msg, "reward", nan)),
        q_before=float(g(msg, "q_before", nan)),
        q_after=float(g(msg, "q_after", nan)),
        flag=str(g(msg, "flag", "")),
    )


# ---------------------------------------------------------------------------------------------
# Import


def _storage(path: Path) -> str:
    if path.suffix == ".bag":
        return "ros1"
    if path.is_dir() and any(path.glob("*.db3")):
        return "sqlite3"
    return "mcap"


class _Writer:
    """Walks the bag's messages in time order and drives the recorder trial by trial."""

    def __init__(
        self,
        rec: SessionRecorder,
        conv: _Converter,
        tmap: TopicMap,
        windows: Sequence[TrialWindow],
    ) -> None:
        self.rec = rec
        self.conv = conv
        self.tmap = tmap
        self.windows = list(windows)
        self.next = 0
        self.open: TrialWindow | None = None
        self.episode: int | None = None
        self.trial = -1
        self.in_hand: list[tuple[int, Any, str]] = []
        self.clouds = 0
        self.dropped = 0
        self.skipped = 0
        self.problems: list[str] = []
        self.copied: set[str] = set()
        self.skipped_topics: set[str] = set()
        #: header stamp -> session time: bag receive time is the session's one clock
        self.clock_offset_ns: int | None = None

    def _session_ns(self, header_ns: int, bag_ns: int) -> int:
        """A header stamp on the session's clock (the bag's receive time).

        Header stamps of another clock (simulated time next to wall-clock receive time) are
        shifted by one constant offset, measured on the first stamped message, so that TF and
        cloud stamps keep their relative timing and share the time base of every other topic.
        """
        if self.clock_offset_ns is None:
            gap = bag_ns - header_ns
            self.clock_offset_ns = gap if abs(gap) > _OTHER_CLOCK_NS else 0
            if self.clock_offset_ns:
                self.problems.append(
                    f"header stamps use another clock than the bag's receive time (simulated "
                    f"time?), {gap / 1e9:.3f} s apart: shifted onto the receive time, the "
                    "session's one time base"
                )
        return header_ns + self.clock_offset_ns

    def _advance(self, stamp: int) -> None:
        """Close the open trial when ``stamp`` is past its end; open the one it falls into."""
        if self.open is not None and stamp > self.open.end_ns:
            self._close()
        while self.open is None and self.next < len(self.windows):
            w = self.windows[self.next]
            if stamp < w.start_ns:
                break
            self._begin(w)
            if stamp > w.end_ns:  # a window without messages of its own
                self._close()

    def _begin(self, w: TrialWindow) -> None:
        if self.episode != w.episode:
            if self.episode is not None:
                self.rec.end_episode(stamp_ns=w.start_ns)
            self.rec.begin_episode(w.episode, stamp_ns=w.start_ns)
            self.episode = w.episode
        self.trial = self.rec.begin_trial(episode=w.episode, phase=w.phase, stamp_ns=w.start_ns)
        self.open = w
        self.next += 1
        if w.action is not None:
            self.rec.log_action(
                ActionRecord(
                    episode=w.episode,
                    trial=self.trial,
                    phase=w.phase,
                    state_key=w.state_key,
                    action=w.action,
                    epsilon=math.nan,
                    explored=False,
                ),
                stamp_ns=w.start_ns,
            )

    def _close(self) -> None:
        w = self.open
        assert w is not None
        self._flush_in_hand()
        detail = "trial_aborted event in the bag" if w.aborted else ""
        self.rec.end_trial(stamp_ns=w.end_ns, aborted=w.aborted, detail=detail)
        self.open = None

    def _flush_in_hand(self) -> None:
        clouds, self.in_hand = self.in_hand, []
        if not clouds:
            return
        picks = [(clouds[0], wk.TOPIC_CLOUD_GRASP)]
        if len(clouds) > 1:
            picks.append((clouds[-1], wk.TOPIC_CLOUD_LIFT))
        for (stamp, msg, _), topic in picks:
            self._cloud(topic, msg, stamp, wk.FRAME_IN_HAND_OPTICAL)
        for stamp, msg, source in clouds[1:-1]:
            self.rec.log_message(source, wk.TYPE_POINTCLOUD2, msg, stamp_ns=stamp)

    def _cloud(self, topic: str, msg: Any, bag_ns: int, default_frame: str) -> None:
        try:
            cloud = cloud_views(msg)  # log_cloud copies it once
        except ValueError as err:
            raise ImportDataError(f"cloud at {bag_ns} ns: {err}", column=topic) from None
        frame = _frame(str(msg.header.frame_id)) or default_frame
        stamp = self._session_ns(_stamp_ns(msg, bag_ns), bag_ns)
        self.rec.log_cloud(topic, cloud.points, rgb=cloud.rgb, frame_id=frame, stamp_ns=stamp)
        self.clouds += 1

    def finish(self) -> None:
        if self.open is not None:
            self._close()
        while self.next < len(self.windows):
            self._begin(self.windows[self.next])
            self._close()
        if self.episode is not None and self.trial >= 0:
            self.rec.end_episode(stamp_ns=self.windows[-1].end_ns)

    def handle(self, topic: str, msgtype: str, stamp: int, raw: bytes | memoryview) -> None:
        self._advance(stamp)
        if self.open is None and self.next >= len(self.windows):
            self.dropped += 1
            return
        role = self.tmap.role_of().get(topic)
        if role == "trial_events":
            return  # events are consumed as boundaries; our own events replace them
        if topic in self.skipped_topics:
            self.skipped += 1
            return
        try:
            msg = self.conv.message(raw, msgtype)
        except ImportDataError:
            raise
        except Exception as err:  # rosbags raises several types for unknown or bad types
            reason = f"{type(err).__name__}: {err}".splitlines()[0]
            if role is not None:
                raise ImportDataError(f"{msgtype} undecodable ({reason})", column=topic) from None
            self.skipped_topics.add(topic)
            self.skipped += 1
            self.problems.append(f"{topic}: type {msgtype} cannot be decoded ({reason}); skipped")
            return
        stamp_msg = stamp
        if role in ("grasp_cloud", "lift_cloud", "scene_cloud") and msgtype == wk.TYPE_POINTCLOUD2:
            target = {
                "grasp_cloud": (wk.TOPIC_CLOUD_GRASP, wk.FRAME_IN_HAND_OPTICAL),
                "lift_cloud": (wk.TOPIC_CLOUD_LIFT, wk.FRAME_IN_HAND_OPTICAL),
                "scene_cloud": (wk.TOPIC_CLOUD_SCENE, wk.FRAME_SCENE_OPTICAL),
            }[role]
            self._cloud(target[0], msg, stamp, target[1])
        elif role == "in_hand_cloud" and msgtype == wk.TYPE_POINTCLOUD2:
            if self.open is None:
                self.rec.log_message(topic, msgtype, msg, stamp_ns=stamp)
            else:
                self.in_hand.append((stamp, msg, topic))
        elif role in ("tf", "tf_static") and hasattr(msg, "transforms"):  # tf2 or ROS 1 tf
            transforms = [
                dataclasses.replace(t, stamp_ns=self._session_ns(t.stamp_ns, stamp))
                if t.stamp_ns != stamp
                else t
                for t in _transforms(msg, stamp)
            ]
            if transforms:
                self.rec.log_tf(transforms, static=role == "tf_static")
        elif role in ("action", "outcome"):
            self._learning(role, msg, stamp_msg, topic)
        else:
            self.rec.log_message(topic, msgtype, msg, stamp_ns=stamp)
            self.copied.add(topic)

    def _learning(self, role: str, msg: Any, stamp: int, topic: str) -> None:
        w = self.open
        if w is None:
            self.problems.append(f"{topic}: {role} at {stamp} ns outside any trial; skipped")
            return
        try:
            if role == "action":
                rec_a = _action_record(msg, episode=w.episode, trial=self.trial, phase=w.phase)
                self.rec.log_action(rec_a, stamp_ns=stamp)
            else:
                rec_o = _outcome_record(msg, episode=w.episode, trial=self.trial)
                self.rec.log_outcome(rec_o, stamp_ns=stamp)
        except (AttributeError, TypeError, ValueError) as err:
            raise ImportDataError(f"{role} message at {stamp} ns: {err}", column=topic) from None


def _windows(reader: BagSource, conv: _Converter, tmap: TopicMap, path: Path) -> list[TrialWindow]:
    if tmap.boundaries is not None:
        return read_boundaries(tmap.boundaries)
    if tmap.trial_events is not None:
        conns = [c for c in reader.connections if c.topic == tmap.trial_events]
        events = [
            (stamp, conv.message(raw, conn.msgtype))
            for conn, stamp, raw in reader.messages(connections=conns)
        ]
        return windows_from_events(events, where=f"{path}: {tmap.trial_events}")
    return [TrialWindow(start_ns=int(reader.start_time), end_ns=int(reader.end_time))]


def _connections(reader: BagSource, tmap: TopicMap) -> list[Any]:
    roles = tmap.role_of()
    return [
        c
        for c in reader.connections
        if c.topic not in tmap.exclude and (tmap.copy_unmapped or c.topic in roles)
    ]


def _expected_messages(reader: BagSource, tmap: TopicMap) -> int:
    """Messages the imported connections hold: the storage files' own count where known,
    else what the bag's metadata lists."""
    conns = _connections(reader, tmap)
    if reader.storage_counts is not None:
        return sum(reader.storage_counts.get(t, 0) for t in {c.topic for c in conns})
    return sum(int(c.msgcount) for c in conns)


def _iter_messages(reader: BagSource, tmap: TopicMap) -> Iterator[tuple[str, str, int, bytes]]:
    conns = _connections(reader, tmap)
    for conn, stamp, raw in reader.messages(connections=conns):
        yield conn.topic, conn.msgtype, int(stamp), raw


def import_bag(
    path: str | Path,
    out: str | Path,
    *,
    topic_map: TopicMap | None = None,
    overwrite: bool = False,
    progress: Progress | None = None,
) -> BagImportResult:
    """Import one bag (ROS 1 file, ROS 2 sqlite3 or MCAP directory) as a session at ``out``."""
    src = Path(path)
    target = Path(out)
    tmap = topic_map if topic_map is not None else TopicMap()
    resolved_src, resolved_target = src.resolve(), target.resolve()
    if (
        resolved_src == resolved_target
        or resolved_target in resolved_src.parents
        or resolved_src in resolved_target.parents
    ):
        msg = f"the output is, holds or lies inside the bag {src}; refusing to write it"
        raise ImportDataError(msg, path=target)
    if (target.exists() or target.is_symlink()) and not target.is_dir():
        raise ImportDataError("exists and is not a session directory", path=target)
    if target.exists() and any(target.iterdir()) and not overwrite:
        msg = "a session (or other files) already exists there; pass overwrite to replace it"
        raise ImportDataError(msg, path=target)
    staging = target.with_name(target.name + ".importing")
    try:  # only our own sessions are ever deleted
        if target.exists():
            refuse_unless_ours(target, what="replace")
        if staging.exists() or staging.is_symlink():
            refuse_unless_ours(staging, what="delete")
    except RecorderError as err:
        raise ImportDataError(str(err)) from None
    if staging.exists():
        shutil.rmtree(staging)
    reader = open_bag(src, typestore())
    held = (
        sum(reader.storage_counts.values())
        if reader.storage_counts is not None
        else reader.message_count
    )
    if not reader.connections or held == 0:
        reader.close()
        why = "; ".join(reader.notes)
        msg = "the bag holds no messages" + (f" it can decode ({why})" if why else "")
        raise ImportDataError(msg + "; nothing to import", path=src)
    try:
        topics = {c.topic for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        for topic, role in tmap.role_of().items():
            if topic in reader.skipped:
                why = reader.skipped[topic]
                msg = f"topic {topic!r} of the map ({role}) cannot be decoded: {why}"
                raise ImportDataError(msg, path=src)
            if role not in ("tf", "tf_static") and topic not in topics:
                msg = f"topic {topic!r} of the map ({role}) is not in the bag"
                raise ImportDataError(msg, path=src)
            if role.endswith("_cloud") and types[topic] != wk.TYPE_POINTCLOUD2:
                msg = (
                    f"topic {topic!r} of the map ({role}) has type {types[topic]}, not PointCloud2"
                )
                raise ImportDataError(msg, path=src)
        conv = _Converter(reader)
        try:
            windows = _windows(reader, conv, tmap, src)
        except ValueError as err:
            raise ImportDataError(str(err).splitlines()[0], path=src) from None
        config = {
            "source": SOURCE,
            "input": {"file": src.name, "storage": _storage(src)},
            "topic_map": tmap.to_dict(),
            "object_id": tmap.object_id,
            "strategy": tmap.strategy,
            "seed": 0,
        }
        total = int(reader.message_count)
        done = 0
        with SessionRecorder(
            staging,
            config=config,
            object_info={"object_id": tmap.object_id},
            session_info={"name": target.name, "created_ns": 0, "source": SOURCE},
        ) as rec:
            writer = _Writer(rec, conv, tmap, windows)
            writer.problems.extend(reader.notes)
            try:
                expected = _expected_messages(reader, tmap)
                for topic, msgtype, stamp, raw in _iter_messages(reader, tmap):
                    writer.handle(topic, msgtype, stamp, raw)
                    done += 1
                    if progress is not None and done % 64 == 0:
                        progress(done, total)
                if done > expected:  # metadata that undercounts: the messages are all here
                    writer.problems.append(
                        f"read {done} messages, the bag lists {expected}: its counts are low"
                    )
                elif done < expected:  # never succeed on a bag read short
                    msg = (
                        f"read {done} of the {expected} messages the bag holds (a damaged "
                        "storage file, or metadata the reader misread); nothing imported"
                    )
                    raise ImportDataError(msg)
                writer.finish()
            except ImportDataError as err:
                raise ImportDataError(err.reason, path=src, column=err.column) from None
            except (ComgraspError, ValueError, KeyError, TypeError) as err:
                raise ImportDataError(f"{type(err).__name__}: {err}", path=src) from None
        if progress is not None:
            progress(total, total)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    finally:
        reader.close()
    if target.exists():
        refuse_unless_ours(target, what="replace")  # still ours after the import?
        shutil.rmtree(target)
    staging.rename(target)
    return BagImportResult(
        path=target,
        trials=writer.next,
        messages=done - writer.dropped - writer.skipped,
        clouds=writer.clouds,
        copied_topics=tuple(sorted(writer.copied)),
        migrated_types=tuple(conv.migrated),
        registered_types=tuple(conv.registered),
        dropped_messages=writer.dropped,
        problems=tuple(writer.problems),
        skipped_messages=writer.skipped,
    )


__all__ = [
    "SOURCE",
    "BagImportResult",
    "TrialWindow",
    "import_bag",
    "read_boundaries",
    "windows_from_events",
]
