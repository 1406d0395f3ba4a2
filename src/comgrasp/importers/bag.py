"""Import a ROS 1 ``.bag``, ROS 2 sqlite3 or ROS 2 MCAP bag into a comgrasp session.

The edge of the bag import: it checks the output, opens the bag, reads the boundaries file,
stages the session and renames it into place, and says what it did. The work between is
done by pure modules beside it:

- :mod:`comgrasp.importers.bag_source` opens rosbags' readers for the three formats (service
  and action types built, a foreign ``metadata.yaml`` read past);
- :mod:`comgrasp.importers.trial_windows` gives the trial windows: from the trial events of
  the :class:`~comgrasp.importers.topic_map.TopicMap`, from a CSV of boundaries, or (neither
  given) one window over the whole bag;
- :mod:`comgrasp.importers.bag_records` turns payloads into messages of our typestore
  (foreign types registered, differing ones migrated) and into TF, cloud and learning
  records on the session's one clock;
- :mod:`comgrasp.importers.bag_routing` routes each message into its trial through the
  recorder.

Conversions, decided there:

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

import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from comgrasp import wellknown as wk
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.errors import ComgraspError, ImportDataError, RecorderError
from comgrasp.importers.bag_records import MessageConverter
from comgrasp.importers.bag_routing import TrialRouter
from comgrasp.importers.bag_source import BagSource, open_bag
from comgrasp.importers.topic_map import TopicMap
from comgrasp.importers.trial_windows import TrialWindow, parse_boundaries, windows_from_events
from comgrasp.msgs import DISTRIBUTION, typestore
from comgrasp.progress_types import DoneTotalProgress
from comgrasp.recorder import SessionRecorder
from comgrasp.storage.ownership import refuse_unless_ours
from comgrasp.wording import counted

SOURCE: Final = "bag"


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


def read_boundaries(path: str | Path) -> list[TrialWindow]:
    """Trial windows of a boundaries CSV file (see :func:`parse_boundaries`)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise ImportDataError(f"cannot read trial boundaries: {err}", path=p) from None
    return parse_boundaries(text, path=p)


def _storage(path: Path) -> str:
    if path.suffix == ".bag":
        return "ros1"
    if path.is_dir() and any(path.glob("*.db3")):
        return "sqlite3"
    return "mcap"


def _windows(
    reader: BagSource, conv: MessageConverter, tmap: TopicMap, path: Path
) -> list[TrialWindow]:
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
    progress: DoneTotalProgress | None = None,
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
    reader = open_bag(src, typestore(), distribution=DISTRIBUTION)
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
        conv = MessageConverter(reader.typestore, is2=reader.is2)
        try:
            windows = _windows(reader, conv, tmap, src)
        except ValueError as err:
            raise ImportDataError(str(err).splitlines()[0], path=src) from None
        config = SessionConfig(seed=0).record(
            SOURCE,
            about={"object_id": tmap.object_id, "strategy": tmap.strategy},
            sources={
                "input": {"file": src.name, "storage": _storage(src)},
                "topic_map": tmap.to_dict(),
                "assumed": "the seed's constants (eq. 4.1, 4.2, 4.3): the bag records none",
            },
        )
        total = int(reader.message_count)
        done = 0
        with SessionRecorder(
            staging,
            config=config,
            object_info={"object_id": tmap.object_id},
            session_info={"name": target.name, "created_ns": 0, "source": SOURCE},
        ) as rec:
            writer = TrialRouter(rec, conv, tmap, windows, problems=reader.notes)
            try:
                expected = _expected_messages(reader, tmap)
                for topic, msgtype, stamp, raw in _iter_messages(reader, tmap):
                    writer.handle(topic, msgtype, stamp, raw)
                    done += 1
                    if progress is not None and done % 64 == 0:
                        progress(done, total)
                if done > expected:  # metadata that undercounts: the messages are all here
                    writer.problems.append(
                        f"read {counted(done, 'message')}, the bag lists {expected}: "
                        "its counts are low"
                    )
                elif done < expected:  # never succeed on a bag read short
                    msg = (
                        f"read {done} of the {counted(expected, 'message')} the bag holds "
                        "(a damaged storage file, or metadata the reader misread); nothing imported"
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
    roles = tmap.role_of()
    unread = sum(  # topics left out when the bag was opened (no definition fits them)
        n
        for topic, n in reader.skipped_counts.items()
        if topic not in tmap.exclude and (tmap.copy_unmapped or topic in roles)
    )
    return BagImportResult(
        path=target,
        trials=writer.trials,
        messages=done - writer.dropped - writer.skipped,
        clouds=writer.clouds,
        copied_topics=tuple(sorted(writer.copied)),
        migrated_types=tuple(conv.migrated),
        registered_types=tuple(conv.registered),
        dropped_messages=writer.dropped,
        problems=tuple(writer.problems),
        skipped_messages=writer.skipped + unread,
    )


__all__ = [
    "SOURCE",
    "BagImportResult",
    "TrialWindow",
    "import_bag",
    "read_boundaries",
    "windows_from_events",
]
