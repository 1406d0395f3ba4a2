"""Open a bag of any origin for import: every connection whose type can be built, and a count
of what its storage really holds.

rosbags' :class:`~rosbags.highlevel.AnyReader` refuses a whole bag when one embedded
definition does not parse (a service event's ``.srv`` text with its ``---`` separator) or
does not match its hash, and its rosbag2 directory reader pairs the topics of
``metadata.yaml`` with the storage file's by topic, type *and* offered QoS: a
``metadata.yaml`` rewritten by another rosbag2 version (QoS as the version 4-8 YAML string
beside a version 9 list, or a storage file whose channels carry other profiles) pairs
nothing, and the reader yields no message at all. Here the file readers are opened
directly, each definition is parsed on its own (a bad one skips its topic, with a note), and
a rosbag2 directory is checked against its storage files: when ``metadata.yaml`` would hide
messages they hold, the storage files are read directly and the import says so.

A type the bag stores no definition of is read with the definitions of the distribution
that fits its recorded bytes: comgrasp's own (ROS 2 Humble) first, then each ROS 2
distribution the installed rosbags knows, oldest first, until one reads every message of a
sample exactly (:func:`~comgrasp.importers.bag_types.misfit`); one note per topic names it.
"""

from __future__ import annotations

import heapq
from collections.abc import Collection, Iterator
from contextlib import suppress
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path, PurePath
from typing import Any, Final

from rosbags.interfaces import Connection, MessageDefinitionFormat, Nodetype
from rosbags.rosbag1 import Reader as Reader1
from rosbags.rosbag2 import Reader as Reader2
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from comgrasp import safe_yaml
from comgrasp.errors import NO_BAG, ImportDataError
from comgrasp.importers.bag_types import (
    definition_types,
    distribution_label,
    distribution_store,
    has_parts,
    ros2_distributions,
    sample_misfit,
)

_METADATA = "metadata.yaml"
#: Messages per type a definition must read exactly to be taken for a bag that stores none.
SAMPLE_MESSAGES: Final = 32


def _reason(err: BaseException, limit: int = 160) -> str:
    """One line for an error of rosbags (which may dump a whole schema)."""
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text[:limit]}{'...' if len(text) > limit else ''}"


@dataclass
class BagSource:
    """The opened readers of one bag and the typestore built from its definitions."""

    readers: list[Reader1 | Reader2]
    is2: bool
    typestore: Typestore
    connections: list[Connection]
    #: one line per thing the import must say: topics skipped, metadata not trusted
    notes: list[str] = field(default_factory=list)
    #: messages per topic the storage files themselves hold (None: not known)
    storage_counts: dict[str, int] | None = None
    #: topics left out, with why
    skipped: dict[str, str] = field(default_factory=dict)
    #: messages of each topic left out (the storage's count where known)
    skipped_counts: dict[str, int] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(int(r.message_count) for r in self.readers)

    @property
    def start_time(self) -> int:
        return min(int(r.start_time) for r in self.readers)

    @property
    def end_time(self) -> int:
        return max(int(r.end_time) for r in self.readers)

    def messages(
        self, connections: Collection[Connection] = ()
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """Messages of ``connections`` (all when empty) in time order over every reader."""
        wanted = {id(c) for c in connections}
        generators = []
        for reader in self.readers:
            mine = [c for c in reader.connections if not wanted or id(c) in wanted]
            if mine:
                generators.append(reader.messages(connections=mine))
        yield from heapq.merge(*generators, key=lambda m: m[1])

    def close(self) -> None:
        for reader in self.readers:
            with suppress(Exception):
                reader.close()


def _metadata(path: Path) -> dict[str, Any] | None:
    """A rosbag2 directory's bag information, read in bounded time (aliases refused)."""
    file = path / _METADATA
    if not (path.is_dir() and file.is_file()):
        return None
    try:
        doc = safe_yaml.load_file(file)
    except (OSError, UnicodeDecodeError, safe_yaml.UnsafeYamlError) as err:
        raise ImportDataError(f"cannot read its metadata.yaml: {_reason(err)}", path=path) from None
    except Exception as err:  # a YAML syntax error
        raise ImportDataError(f"metadata.yaml is no YAML: {_reason(err)}", path=path) from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        msg = "metadata.yaml holds no rosbag2_bagfile_information"
        raise ImportDataError(msg, path=path)
    return info


def _storage_files(path: Path, info: dict[str, Any]) -> list[Path] | None:
    """The storage files of a directory, when they can be read without its metadata.yaml."""
    if str(info.get("compression_mode") or "").lower() not in ("", "none"):
        return None  # compressed files or messages: only the directory reader decompresses
    names = info.get("relative_file_paths")
    if not isinstance(names, list) or not names:
        return None
    files = [path / PurePath(str(x)).name for x in names]
    if not all(f.is_file() and f.suffix in (".mcap", ".db3") for f in files):
        return None
    return files


def _paired(storage: Connection, listed: Collection[Connection]) -> bool:
    """Whether rosbags' directory reader pairs a storage connection with a listed topic."""
    return any(
        c.topic == storage.topic
        and c.msgtype == storage.msgtype
        and c.ext == storage.ext
        and (not storage.digest or not c.digest or c.digest == storage.digest)
        for c in listed
    )


def _open_files(files: list[Path]) -> list[Reader2]:
    readers: list[Reader2] = []
    try:
        for f in files:
            reader = Reader2(f)
            reader.open()
            readers.append(reader)
    except BaseException:
        for r in readers:
            r.close()
        raise
    return readers


def _counts(readers: list[Reader2]) -> dict[str, int] | None:
    """Messages per topic the storage files' own indexes or tables count."""
    counts: dict[str, int] = {}
    for reader in readers:
        per_topic = sum(int(c.msgcount) for c in reader.connections)
        if per_topic != int(reader.message_count):
            return None  # an index without per-channel counts: not known
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + int(c.msgcount)
    return counts


def _check_directory(path: Path, reader: Reader2, info: dict[str, Any], source: BagSource) -> None:
    """Compare a rosbag2 directory with its storage files; read the files when they differ."""
    files = _storage_files(path, info)
    if files is None:
        return
    try:
        direct = _open_files(files)
    except Exception as err:  # the directory reader opened them; keep it and say so
        source.notes.append(f"storage files not readable on their own ({_reason(err)})")
        return
    counts = _counts(direct)
    hidden = sorted(
        {
            c.topic
            for r in direct
            for c in r.connections
            if int(c.msgcount) > 0 and not _paired(c, reader.connections)
        }
    )
    if not hidden:
        for r in direct:
            r.close()
        source.storage_counts = counts
        return
    reader.close()
    source.readers = list(direct)
    source.storage_counts = counts
    shown = ", ".join(hidden[:3]) + (f" and {len(hidden) - 3} more" if len(hidden) > 3 else "")
    source.notes.append(
        f"metadata.yaml (version {info.get('version', '?')}) does not describe {shown} as the "
        "storage file does (offered QoS in another rosbag2 version's format?): read the "
        "storage file directly"
    )


def _named_types(desc: Any) -> Iterator[str]:
    """The message types one field description names (itself, or its array's elements)."""
    kind, detail = desc
    if kind == Nodetype.NAME:
        yield detail
    elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        yield from _named_types(detail[0])


def _closure(names: list[str], own: dict[str, Any], default: Typestore) -> dict[str, Any]:
    """The definitions of ``default`` that ``names`` need (themselves and every type their
    fields name, transitively) and that the bag does not define itself (``own``). Registering
    only these keeps opening a bag cheap: the whole default store is some 150 generated
    classes, a fifth of a second per import."""
    found: dict[str, Any] = {}
    seen: set[str] = set()
    todo = list(names)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        fields = own.get(name)
        if fields is None:
            fields = default.fielddefs.get(name)
            if fields is None:
                continue
            found[name] = fields
        for _field, desc in fields[1]:
            todo.extend(_named_types(desc))
    return found


def _candidates(default: Typestore, distribution: Stores | None) -> Iterator[tuple[str, Typestore]]:
    """The definitions to try for a type the bag does not define, in order, with their name."""
    own = distribution_label(distribution) if distribution is not None else "default"
    yield own, default
    for store in ros2_distributions():
        if store != distribution:
            yield distribution_label(store), distribution_store(store)


def _sample(source: BagSource, topic: str) -> list[bytes]:
    """The first :data:`SAMPLE_MESSAGES` payloads of one topic."""
    conns = [c for c in source.connections if c.topic == topic]
    return [bytes(raw) for _, _, raw in islice(source.messages(conns), SAMPLE_MESSAGES)]


def _fitting_types(
    source: BagSource,
    own: dict[str, Any],
    default: Typestore,
    distribution: Stores | None,
    bad: dict[str, str],
) -> dict[str, Any]:
    """Definitions for the types of a rosbag2 bag that stores none: per type, the first
    candidate (:func:`_candidates`) that reads a sample of every topic's messages exactly,
    else the one that fits the most topics (the others are skipped).

    One note per topic says which definition was taken and why. A type no candidate fits on
    any topic goes into ``bad``; a type without messages, or that no candidate defines, is
    left to the default (as before). One typestore holds one definition per name, so a
    candidate whose dependencies differ from those already taken for another type is passed.
    """
    chosen: dict[str, Any] = {}
    own_label = next(_candidates(default, distribution))[0]
    undefined = sorted(
        {
            c.msgtype
            for c in source.connections
            if c.msgdef.format == MessageDefinitionFormat.NONE
            and c.msgtype not in own
            and c.msgtype not in bad
        }
    )
    for msgtype in undefined:
        topics = sorted({c.topic for c in source.connections if c.msgtype == msgtype})
        samples = {t: sample for t in topics if (sample := _sample(source, t))}
        if not samples:
            continue
        tried: list[tuple[str, dict[str, str]]] = []  # per candidate: topic -> why it misfits
        best: tuple[str, dict[str, Any], dict[str, str]] | None = None
        for label, store in _candidates(default, distribution):
            if msgtype not in store.fielddefs:
                continue
            defs = _closure([msgtype], own, store)
            clash = next((k for k in sorted(defs) if k in chosen and chosen[k] != defs[k]), None)
            if clash is not None:
                differs = f"its {clash} differs from the one another type was read with"
                tried.append((label, dict.fromkeys(samples, differs)))
                continue
            misfits = {
                t: why for t, s in samples.items() if (why := sample_misfit(store, msgtype, s))
            }
            tried.append((label, misfits))
            if len(misfits) < len(samples) and (best is None or len(misfits) < len(best[2])):
                best = (label, defs, misfits)
            if not misfits:
                break
        if best is None:
            if tried:
                bad[msgtype] = (
                    "the bag stores no definition of it and none of the distributions rosbags "
                    f"knows fits its messages ({_misfits(tried, next(iter(samples)))})"
                )
            continue
        label, defs, misfits = best
        chosen.update(defs)
        before = tried[: [t[0] for t in tried].index(label)]
        for topic, sample in samples.items():
            if topic in misfits:
                why = (
                    f"type {msgtype}: the bag stores no definition of it and the {label} one, "
                    f"taken for its other topics, does not fit ({misfits[topic]})"
                )
                source.skipped[topic] = why
                source.notes.append(f"{topic}: {why}; skipped")
                continue
            if label == own_label:
                detail = "comgrasp's default"
            elif before:
                detail = f"it fits all {len(sample)} sampled messages; {_misfits(before, topic)}"
            else:
                detail = "the first that defines it"
            source.notes.append(
                f"{topic}: the bag stores no definition of {msgtype}; read with the {label} "
                f"definition ({detail})"
            )
    return chosen


def _misfits(tried: list[tuple[str, dict[str, str]]], topic: str) -> str:
    """``ROS 2 Humble: message 1 of 10 leaves 4 bytes unread; 3 more did not fit``: why the
    first candidate tried did not fit ``topic``, and how many others did not either."""
    reasons = [(label, m[topic]) for label, m in tried if topic in m]
    if not reasons:
        return "none fits"
    (label, why), *others = reasons
    return f"{label}: {why}" + (f"; {len(others)} more did not fit" if others else "")


def _build_types(source: BagSource, default: Typestore, distribution: Stores | None = None) -> None:
    """The typestore of the bag's own definitions, one connection at a time.

    A type with no definition in a rosbag2 bag comes from the first distribution that fits
    its messages (:func:`_fitting_types`), else from ``default`` when it has it; a definition
    that does not parse, or disagrees with the hash recorded beside it, drops its topics. A
    service or action message rebuilt from its ``.srv`` / ``.action`` text is kept when the
    hash differs (the hash covers rosidl's generated message, not that text), with a note.
    """
    types: dict[str, Any] = {}
    digests: dict[str, str] = {}
    rebuilt: set[str] = set()
    bad: dict[str, str] = {}
    for conn in source.connections:
        if conn.msgdef.format == MessageDefinitionFormat.NONE or conn.msgtype in types:
            continue
        try:
            types.update(definition_types(conn.msgtype, conn.msgdef.format, conn.msgdef.data))
        except Exception as err:  # rosbags' parser raises several types
            bad[conn.msgtype] = f"its definition does not parse ({_reason(err, 100)})"
            continue
        if conn.digest:
            digests[conn.msgtype] = conn.digest
        if conn.msgdef.format == MessageDefinitionFormat.MSG and has_parts(conn.msgdef.data):
            rebuilt.add(conn.msgtype)
    if source.is2:
        types.update(_fitting_types(source, types, default, distribution, bad))
    needed = [c.msgtype for c in source.connections if c.msgtype not in bad]
    types.update(_closure(needed, types, default))
    store = get_typestore(Stores.EMPTY)
    store.register(types)
    for msgtype, digest in digests.items():
        try:
            have = store.hash_rihs01(msgtype) if source.is2 else store.generate_msgdef(msgtype)[1]
        except Exception as err:  # a definition that names a type it does not define
            bad[msgtype] = f"its definition is incomplete ({_reason(err, 100)})"
            continue
        if have != digest and msgtype in rebuilt:
            source.notes.append(
                f"type {msgtype} rebuilt from its interface text; its recorded hash {digest} "
                "is of rosidl's generated message and was not checked"
            )
        elif have != digest:
            bad[msgtype] = f"its definition does not match the hash recorded with it ({digest})"
    for msgtype, why in sorted(bad.items()):
        topics = sorted({c.topic for c in source.connections if c.msgtype == msgtype})
        source.skipped.update(dict.fromkeys(topics, f"type {msgtype}: {why}"))
        source.notes.append(f"{', '.join(topics)}: type {msgtype} skipped: {why}")
    known = source.storage_counts
    for conn in source.connections:
        if conn.topic not in source.skipped:
            continue
        if known is not None:
            source.skipped_counts[conn.topic] = known.get(conn.topic, 0)
        else:
            n = source.skipped_counts.get(conn.topic, 0) + int(conn.msgcount)
            source.skipped_counts[conn.topic] = n
    source.connections = [c for c in source.connections if c.topic not in source.skipped]
    source.typestore = store


def _without_metadata(path: Path, default: Typestore, distribution: Stores | None) -> BagSource:
    """A rosbag2 directory without ``metadata.yaml``: its storage files, read directly."""
    files = sorted(path.glob("*.mcap")) or sorted(path.glob("*.db3"))
    if not files:
        msg = "no metadata.yaml and no .mcap or .db3 storage file: not a rosbag2 directory"
        raise ImportDataError(msg, path=path)
    try:
        direct = _open_files(files)
    except Exception as err:  # rosbags raises many types on files that are not bags
        raise ImportDataError(f"cannot open bag: {_reason(err)}", path=path) from None
    note = f"no metadata.yaml: read its {len(files)} storage file(s) directly"
    source = BagSource(list(direct), True, get_typestore(Stores.EMPTY), [], [note])
    source.storage_counts = _counts(direct)
    return _with_types(source, default, distribution)


def _with_types(source: BagSource, default: Typestore, distribution: Stores | None) -> BagSource:
    """``source`` with its connections and their typestore; its readers closed on failure."""
    try:
        source.connections = [c for r in source.readers for c in r.connections]
        _build_types(source, default, distribution)
    except BaseException:
        source.close()
        raise
    return source


def open_bag(path: Path, default: Typestore, *, distribution: Stores | None = None) -> BagSource:
    """Open a ROS 1 ``.bag``, a rosbag2 directory or a bare ``.mcap`` / ``.db3`` file.

    ``default`` holds the definitions tried first for types the bag does not define, those
    of ``distribution`` (not tried again among the others). ImportDataError (one line) when
    it is no bag; notes on the result say what was skipped and which definitions were taken.
    """
    if not path.exists():
        raise ImportDataError(NO_BAG, path=path)
    info = _metadata(path)
    is2 = path.suffix != ".bag"
    notes: list[str] = []
    if path.is_dir() and info is None:  # no metadata.yaml (a crash before it was written)
        return _without_metadata(path, default, distribution)
    try:
        reader: Reader1 | Reader2 = Reader2(path) if is2 else Reader1(path)
        reader.open()
    except Exception as err:  # rosbags raises many types on files that are not bags
        files = _storage_files(path, info) if info is not None else None
        try:
            direct = _open_files(files) if files else None
        except Exception:  # the storage files are no better: report the first reason
            direct = None
        if direct is None:
            raise ImportDataError(f"cannot open bag: {_reason(err)}", path=path) from None
        notes.append(
            f"metadata.yaml (version {info.get('version', '?') if info else '?'}) not readable "
            f"({_reason(err, 100)}): read the storage file directly"
        )
        source = BagSource(list(direct), is2, get_typestore(Stores.EMPTY), [], notes)
        source.storage_counts = _counts(direct)
    else:
        source = BagSource([reader], is2, get_typestore(Stores.EMPTY), [], notes)
    if info is not None and isinstance(reader, Reader2) and source.readers == [reader]:
        try:
            _check_directory(path, reader, info, source)
        except BaseException:
            source.close()
            raise
    return _with_types(source, default, distribution)


__all__ = ["BagSource", "open_bag"]
