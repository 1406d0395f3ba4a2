"""Reading a recorded session: the trials table from indexes, clouds, TF and messages on demand.

Listing trials reads, per trial file, only the footer, the summary section and the
``comgrasp.trial`` metadata record (never a cloud payload). Clouds, TF and other messages are
read lazily through the chunk indexes, with every chunk's CRC checked. A file that cannot be
opened through its index (truncated, no summary) is salvaged by a linear scan
(:mod:`comgrasp.analysis.mcap_scan`) and what was lost is listed in ``Session.problems``.
"""

from __future__ import annotations

import json
import os
import re
import struct
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import polars as pl
import yaml
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    MetadataIndex,
    Schema,
    Statistics,
)
from numpy.typing import NDArray

from comgrasp import safe_yaml
from comgrasp import wellknown as wk
from comgrasp.analysis import mcap_scan, trials_schema
from comgrasp.analysis.mcap_scan import RECORD_PREFIX_SIZE, RawMessage, ScanResult
from comgrasp.analysis.tf_buffer import TfBuffer, TransformLookupError
from comgrasp.checksum import crc_problem
from comgrasp.errors import SessionError
from comgrasp.msgs import typestore
from comgrasp.msgs.convert import candidates_of, stamp_ns, transforms_of
from comgrasp.records import OUTCOME_SUMMARY_FIELDS, GraspCandidate

METADATA_FILE: Final = "metadata.yaml"
_TRIAL_FILE = re.compile(r"^trial_(\d+)\.mcap(\.partial)?$")
_POINTFIELD_FLOAT32: Final = 7

#: Columns of ``Session.trials`` and their types: the one trials-table schema.
TRIAL_SCHEMA: Final = trials_schema.SCHEMA

#: Other names a trial record may use for a column (first match wins).
_ALIASES: Final[dict[str, tuple[str, ...]]] = {
    "grasp_offset": ("grasp_offset", "offset_m", "grasp_offset_m", "candidate_offset_m"),
    "is_valid": ("is_valid", "candidate_is_valid"),
    "invalid_reason": ("invalid_reason", "candidate_invalid_reason"),
    "cell_i": ("cell_i", "candidate_cell_i"),
    "cell_j": ("cell_j", "candidate_cell_j"),
    "nx": ("nx", "candidate_nx"),
    "ny": ("ny", "candidate_ny"),
}
_NESTED: Final = ("outcome", "action", "candidate", "chosen_candidate", "trial")


@dataclass(frozen=True)
class CloudMessage:
    """A decoded point cloud: points (H, W, 3) or (N, 3) float32 with NaN holes, rgb or None."""

    points: NDArray[np.float32]
    rgb: NDArray[np.uint8] | None
    frame_id: str
    stamp_ns: int


# --------------------------------------------------------------------------------------------
# One trial file


def _decode_record_map(record: Mapping[str, str]) -> dict[str, Any]:
    """A comgrasp metadata record's dict: its canonical ``json`` key, else the plain map."""
    text = record.get("json")
    if text is not None:
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            return dict(record)
        if isinstance(value, dict):
            return value
    return dict(record)


def _iter_records(data: bytes, base: int) -> Iterator[tuple[int, int, bytes]]:
    """(absolute offset, opcode, body) of well-framed records in a byte range."""
    pos = 0
    while pos < len(data):
        if len(data) - pos < RECORD_PREFIX_SIZE:
            msg = "record cut off"
            raise ValueError(msg)
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        start = pos + RECORD_PREFIX_SIZE
        if length > len(data) - start:
            msg = f"record at offset {base + pos} overruns its section"
            raise ValueError(msg)
        yield base + pos, opcode, data[start : start + length]
        pos = start + length


_OP_METADATA_INDEX: Final = int(Opcode.METADATA_INDEX)
_OP_CHUNK_INDEX: Final = int(Opcode.CHUNK_INDEX)
_OP_STATISTICS: Final = int(Opcode.STATISTICS)
_OP_SUMMARY_OFFSET: Final = int(Opcode.SUMMARY_OFFSET)


def _iter_summary(data: bytes | memoryview) -> Iterator[tuple[int, memoryview]]:
    """(opcode, body view) of the records of a summary section; ValueError if cut."""
    view = memoryview(data)
    unpack = struct.unpack_from
    pos, end = 0, len(data)
    while pos < end:
        if end - pos < RECORD_PREFIX_SIZE:
            msg = "summary record cut off"
            raise ValueError(msg)
        opcode, length = unpack("<BQ", data, pos)
        start = pos + RECORD_PREFIX_SIZE
        pos = start + length
        if pos > end:
            msg = "summary record overruns the summary"
            raise ValueError(msg)
        yield opcode, view[start:pos]


def _summary_groups(
    summary: bytes, summary_start: int, offsets_start: int
) -> dict[int, memoryview] | None:
    """Record groups of a summary by opcode, from its summary offset records (None if absent).

    Each group's view starts at its first record (opcode byte included).
    """
    rel = offsets_start - summary_start
    if offsets_start == 0 or not 0 <= rel <= len(summary):
        return None
    view = memoryview(summary)
    groups: dict[int, memoryview] = {}
    size = 26  # opcode, length, group opcode, group start, group length
    region = view[rel:]
    if len(region) % size:
        return None
    for opcode, length, group, start, length_g in struct.iter_unpack("<BQBQQ", region):
        if opcode != _OP_SUMMARY_OFFSET or length != size - RECORD_PREFIX_SIZE:
            return None
        lo = start - summary_start
        if not 0 <= lo <= lo + length_g <= rel:
            msg = "summary offset outside the summary"
            raise ValueError(msg)
        groups[group] = view[lo : lo + length_g]
    return groups


class TrialFile:
    """One MCAP trial file, opened through its summary or, failing that, salvaged by a scan."""

    #: Bytes read from the end of a file in one go: trial record, summary and footer.
    TAIL_READ_BYTES: Final = 32 * 1024

    def __init__(self, path: Path, *, trial: int | None = None) -> None:
        self.path = path
        self.trial = trial
        self.problems: list[str] = []
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._statistics: Statistics | None = None
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self._summary_bytes = b""
        self._summary_parsed = True
        self._tail = b""
        self._tail_start = 0
        self.scan: ScanResult | None = None
        self.partial = path.name.endswith(".partial")
        self.size_bytes = 0
        try:
            reason = self._open_indexed()
        except OSError as err:
            raise SessionError(f"cannot read file: {err.strerror}", path=path) from None
        if reason is not None:
            self._salvage(reason)

    # -- opening --------------------------------------------------------------------------

    def _read(self, offset: int, length: int) -> bytes:
        if offset < 0 or length < 0 or offset + length > self.size_bytes:
            # an index entry claiming more than the file holds: refused before any read
            raise SessionError(
                f"index entry of {length} bytes at offset {offset} overruns the file "
                f"({self.size_bytes} bytes)",
                path=self.path,
                trial=self.trial,
                offset=offset,
            )
        if offset >= self._tail_start and offset + length <= self._tail_start + len(self._tail):
            return self._tail[offset - self._tail_start : offset - self._tail_start + length]
        with self.path.open("rb") as f:
            f.seek(offset)
            return f.read(length)

    def _open_indexed(self) -> str | None:
        """Read footer and summary in one read; None on success, else why the index is unusable."""
        magic = mcap_scan.MAGIC
        tail_size = mcap_scan.FOOTER_RECORD_SIZE + len(magic)
        fd = os.open(self.path, os.O_RDONLY)
        try:
            self.size_bytes = os.fstat(fd).st_size
            if self.partial:
                return "unfinished trial file (.partial)"
            if self.size_bytes < tail_size + len(magic):
                return "file too short for an MCAP footer"
            head = os.pread(fd, len(magic), 0)
            self._tail_start = max(0, self.size_bytes - self.TAIL_READ_BYTES)
            self._tail = os.pread(fd, self.size_bytes - self._tail_start, self._tail_start)
        finally:
            os.close(fd)
        if head != magic:
            return "bad or missing magic"
        tail = self._tail[-tail_size:]
        if not tail.endswith(magic) or tail[0] != Opcode.FOOTER:
            return "no footer (file truncated or not finished)"
        summary_start, offsets_start, summary_crc = struct.unpack_from(
            "<QQI", tail, RECORD_PREFIX_SIZE
        )
        footer_at = self.size_bytes - tail_size
        if summary_start == 0 or not len(magic) <= summary_start <= footer_at:
            return "no summary section (unindexed file)"
        summary = self._read(summary_start, footer_at - summary_start)
        if summary_crc != 0:
            computed = zlib.crc32(tail[: RECORD_PREFIX_SIZE + 16], zlib.crc32(summary))
            if computed != summary_crc:
                return "summary CRC mismatch"
        self._summary_bytes = summary
        self._summary_parsed = False
        try:
            groups = _summary_groups(summary, summary_start, offsets_start)
            has_chunk_index = False
            has_statistics = False
            message_count = 0
            if groups is None:  # no summary offsets: walk every summary record
                for opcode, body in _iter_summary(summary):
                    if opcode == _OP_METADATA_INDEX:
                        self.metadata_indexes.append(mcap_scan.parse_metadata_index(bytes(body)))
                    elif opcode == _OP_CHUNK_INDEX:
                        has_chunk_index = True
                    elif opcode == _OP_STATISTICS:
                        has_statistics = True
                        (message_count,) = struct.unpack_from("<Q", body, 0)
            else:
                for opcode, body in _iter_summary(groups.get(_OP_METADATA_INDEX, b"")):
                    if opcode != _OP_METADATA_INDEX:
                        msg = "summary offset of metadata indexes points elsewhere"
                        raise ValueError(msg)
                    self.metadata_indexes.append(mcap_scan.parse_metadata_index(bytes(body)))
                has_chunk_index = len(groups.get(_OP_CHUNK_INDEX, b"")) > 0
                stats = groups.get(_OP_STATISTICS, b"")
                if len(stats) >= RECORD_PREFIX_SIZE + 8:
                    has_statistics = True
                    (message_count,) = struct.unpack_from("<Q", stats, RECORD_PREFIX_SIZE)
            # messages outside chunks are reachable only by a scan (statistics say if any)
            if not has_chunk_index and (message_count or not has_statistics):
                return "summary has no chunk indexes (unindexed file)"
        except (ValueError, struct.error) as err:
            return f"unreadable summary ({err})"
        return None

    def _parse_summary(self) -> None:
        """Parse the summary records other than metadata indexes (on first use)."""
        if self._summary_parsed:
            return
        self._summary_parsed = True
        parse = mcap_scan._parse_body
        for opcode, view in _iter_summary(self._summary_bytes):
            if opcode == _OP_METADATA_INDEX:
                continue
            body = bytes(view)
            if opcode == Opcode.SCHEMA:
                schema: Schema = parse(Schema.read, body, "schema")
                self._schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel: Channel = parse(Channel.read, body, "channel")
                self._channels[channel.id] = channel
            elif opcode == Opcode.STATISTICS:
                self._statistics = parse(Statistics.read, body, "statistics")
            elif opcode == Opcode.CHUNK_INDEX:
                self._chunk_indexes.append(parse(ChunkIndex.read, body, "chunk index"))
            elif opcode == Opcode.ATTACHMENT_INDEX:
                self._attachment_indexes.append(
                    parse(AttachmentIndex.read, body, "attachment index")
                )

    def _summary(self) -> None:
        try:
            self._parse_summary()
        except ValueError as err:
            raise SessionError(f"unreadable summary ({err})", path=self.path) from None

    @property
    def schemas(self) -> dict[int, Schema]:
        """Schemas by id."""
        self._summary()
        return self._schemas

    @property
    def channels(self) -> dict[int, Channel]:
        """Channels by id."""
        self._summary()
        return self._channels

    @property
    def statistics(self) -> Statistics | None:
        """The summary's statistics record, if any."""
        self._summary()
        return self._statistics

    @property
    def chunk_indexes(self) -> list[ChunkIndex]:
        """Chunk indexes of the summary."""
        self._summary()
        return self._chunk_indexes

    @property
    def attachment_indexes(self) -> list[AttachmentIndex]:
        """Attachment indexes of the summary."""
        self._summary()
        return self._attachment_indexes

    def _salvage(self, reason: str) -> None:
        scan = mcap_scan.scan_file(self.path)
        self.scan = scan
        self._summary_parsed = True
        self._schemas = dict(scan.schemas)
        self._channels = dict(scan.channels)
        if scan.ok:
            if scan.library.startswith("comgrasp"):  # valid MCAP, but ours are always indexed
                self.problems.append(f"{self.path}: {reason}; read by a linear scan, nothing lost")
        else:
            self.problems.append(f"{self.path}: {reason}; salvaged by a linear scan")
            self.problems.extend(scan.problems())

    @property
    def salvaged(self) -> bool:
        """True when this file was read by a linear scan instead of its index."""
        return self.scan is not None

    # -- metadata and attachments ---------------------------------------------------------

    def metadata_record(self, name: str, *, only: str | None = None) -> dict[str, str] | None:
        """The raw key/value map of the first metadata record of that name, or None.

        With ``only`` the map may hold just that key (a fast path for listing).
        """
        if self.scan is not None:
            for record in self.scan.metadata:
                if record.name == name:
                    problem = crc_problem(record.metadata)
                    if problem is not None:
                        raise SessionError(
                            f"metadata record {name}: {problem}", path=self.path, trial=self.trial
                        )
                    return dict(record.metadata)
            return None
        for index in self.metadata_indexes:
            if index.name == name:
                body = self._read_indexed(index.offset, index.length, Opcode.METADATA)
                try:
                    entries = mcap_scan.parse_metadata_body(body)[1]
                except ValueError as err:
                    raise SessionError(str(err), path=self.path, offset=index.offset) from None
                problem = crc_problem(entries)
                if problem is not None:
                    raise SessionError(
                        f"metadata record {name}: {problem}",
                        path=self.path,
                        trial=self.trial,
                        offset=index.offset,
                    )
                return entries
        return None

    def metadata_names(self) -> list[str]:
        """Names of this file's metadata records, in file order."""
        if self.scan is not None:
            return [m.name for m in self.scan.metadata]
        return [m.name for m in self.metadata_indexes]

    def attachments(self) -> dict[str, Attachment]:
        """Attachments by name."""
        if self.scan is not None:
            return {a.name: a for a in self.scan.attachments}
        out: dict[str, Attachment] = {}
        for index in self.attachment_indexes:
            body = self._read_indexed(index.offset, index.length, Opcode.ATTACHMENT)
            try:
                att = mcap_scan.parse_attachment(body)
            except ValueError as err:
                raise SessionError(str(err), path=self.path, offset=index.offset) from None
            out[att.name] = att
        return out

    def _read_indexed(self, offset: int, length: int, opcode: int) -> bytes:
        record = self._read(offset, length)
        if len(record) != length or length < RECORD_PREFIX_SIZE or record[0] != opcode:
            raise SessionError(
                f"index points at no {Opcode(opcode).name.lower()} record",
                path=self.path,
                trial=self.trial,
                offset=offset,
            )
        (body_len,) = struct.unpack_from("<Q", record, 1)
        if body_len != length - RECORD_PREFIX_SIZE:
            raise SessionError(
                "record length disagrees with its index", path=self.path, offset=offset
            )
        return record[RECORD_PREFIX_SIZE:]

    # -- messages -------------------------------------------------------------------------

    def _statistics_complete(self) -> bool:
        """True when the summary's statistics name every channel they count.

        Valid files may have no statistics, or channels only inside chunks (summaries are
        optional); their counts then come from reading the messages.
        """
        stats = self.statistics
        if stats is None:
            return False
        counted = sum(stats.channel_message_counts.values())
        known = all(cid in self.channels for cid in stats.channel_message_counts)
        return known and counted == stats.message_count

    @cached_property
    def _streamed(self) -> tuple[dict[str, int], dict[str, str], tuple[int, int] | None]:
        """Counts per topic, type per topic and time range, from reading every message.

        mcap's streaming reader (CRCs validated) does this; its seeking reader cannot read
        files whose channels appear only inside chunks.
        """
        from mcap.reader import NonSeekingReader

        counts: dict[str, int] = {}
        types: dict[str, str] = {}
        first, last = None, None
        try:
            with self.path.open("rb") as stream:
                reader = NonSeekingReader(
                    stream, validate_crcs=True, record_size_limit=max(self.size_bytes, 1)
                )
                for schema, channel, message in reader.iter_messages():
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
                    types.setdefault(channel.topic, schema.name if schema else "")
                    t = message.log_time
                    first = t if first is None else min(first, t)
                    last = t if last is None else max(last, t)
        except OSError as err:
            raise SessionError(f"cannot read file: {err.strerror}", path=self.path) from None
        except Exception as err:  # mcap raises several types on damaged files
            raise SessionError(
                f"unreadable messages ({type(err).__name__}: {err})".splitlines()[0],
                path=self.path,
                trial=self.trial,
            ) from None
        span = None if first is None or last is None else (first, last)
        return counts, types, span

    def topic_counts(self) -> dict[str, int]:
        """Messages per topic, from the statistics (indexed) or the salvaged messages."""
        if self.scan is not None:
            return self.scan.message_counts()
        if not self._statistics_complete():
            return dict(self._streamed[0])
        counts: dict[str, int] = {}
        assert self.statistics is not None
        for cid, n in self.statistics.channel_message_counts.items():
            topic = self.channels[cid].topic
            counts[topic] = counts.get(topic, 0) + n
        return counts

    def topic_types(self) -> dict[str, str]:
        """Type name per topic (empty for schemaless channels)."""
        if self.scan is None and not self._statistics_complete():
            return dict(self._streamed[1])
        return {
            ch.topic: self.schemas[ch.schema_id].name if ch.schema_id in self.schemas else ""
            for ch in self.channels.values()
        }

    def time_range_ns(self) -> tuple[int, int] | None:
        """(first, last) log time of the file's messages, or None when it has none."""
        if self.scan is not None:
            stamps = [m.log_time_ns for m in self.scan.messages]
            return (min(stamps), max(stamps)) if stamps else None
        if self.statistics is None:
            return self._streamed[2]
        if self.statistics.message_count == 0:
            return None
        return self.statistics.message_start_time, self.statistics.message_end_time

    def typename(self, channel: Channel) -> str:
        """The ROS type name of a channel, from its schema."""
        schema = self.schemas.get(channel.schema_id)
        if schema is None:
            raise SessionError(
                f"channel {channel.topic!r} has no schema", path=self.path, trial=self.trial
            )
        return schema.name

    def iter_raw(self, topics: Iterable[str] | None = None) -> Iterator[tuple[Channel, RawMessage]]:
        """Messages of the given topics in log-time order, every chunk verified on the way."""
        wanted = None if topics is None else set(topics)
        if self.scan is not None:
            found = [
                (self.channels[m.channel_id], m)
                for m in self.scan.messages
                if wanted is None or self.channels[m.channel_id].topic in wanted
            ]
            found.sort(key=lambda cm: cm[1].log_time_ns)
            yield from found
            return
        wanted_ids = (
            None
            if wanted is None
            else {cid for cid, ch in self.channels.items() if ch.topic in wanted}
        )
        out: list[tuple[Channel, RawMessage]] = []
        for index in self.chunk_indexes:
            offsets = index.message_index_offsets
            if wanted_ids is not None and offsets and not (set(offsets) & wanted_ids):
                continue
            for message in self._read_chunk(index):
                if wanted_ids is None or message.channel_id in wanted_ids:
                    channel = self.channels.get(message.channel_id)
                    if channel is None:
                        raise SessionError(
                            f"message on unknown channel {message.channel_id}",
                            path=self.path,
                            trial=self.trial,
                            offset=index.chunk_start_offset,
                        )
                    out.append((channel, message))
        out.sort(key=lambda cm: cm[1].log_time_ns)
        yield from out

    def _read_chunk(self, index: ChunkIndex) -> list[RawMessage]:
        offset = index.chunk_start_offset
        record = self._read(offset, index.chunk_length)
        try:
            if len(record) != index.chunk_length or record[0] != Opcode.CHUNK:
                msg = "chunk index points at no chunk record"
                raise ValueError(msg)
            (body_len,) = struct.unpack_from("<Q", record, 1)
            if body_len != index.chunk_length - RECORD_PREFIX_SIZE:
                msg = "chunk record length disagrees with its index"
                raise ValueError(msg)
            chunk: Chunk = mcap_scan.parse_chunk_record(record[RECORD_PREFIX_SIZE:])
            if (
                chunk.compression != index.compression
                or chunk.uncompressed_size != index.uncompressed_size
                or len(chunk.data) != index.compressed_size
                or chunk.message_start_time != index.message_start_time
                or chunk.message_end_time != index.message_end_time
            ):
                msg = "chunk header disagrees with its index"
                raise ValueError(msg)
            parsed = mcap_scan.parse_chunk(chunk, self.channels)
            for schema in parsed.schemas:  # valid files may define them only in chunks
                self._schemas.setdefault(schema.id, schema)
            for channel in parsed.channels:
                self._channels.setdefault(channel.id, channel)
        except ValueError as err:
            raise SessionError(
                f"corrupt chunk: {err}", path=self.path, trial=self.trial, offset=offset
            ) from None
        return [mcap_scan._raw(m) for _, m in parsed.messages]

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, object]]:
        """(topic, log_time_ns, decoded message) in log-time order."""
        store = typestore()
        for channel, message in self.iter_raw(topics):
            typename = self.typename(channel)
            try:
                msg = store.deserialize_cdr(message.data, typename)
            except Exception as err:  # rosbags raises several types for bad CDR
                raise SessionError(
                    f"cannot decode {typename} on {channel.topic}: {err}",
                    path=self.path,
                    trial=self.trial,
                ) from None
            yield channel.topic, message.log_time_ns, msg

    @cached_property
    def tf_buffer(self) -> TfBuffer:
        """Static and dynamic TF of this file."""
        buffer = TfBuffer()
        for topic, _, msg in self.decoded([wk.TOPIC_TF, wk.TOPIC_TF_STATIC]):
            for tf in transforms_of(msg):
                try:
                    buffer.add(tf, static=topic == wk.TOPIC_TF_STATIC)
                except ValueError as err:
                    raise SessionError(str(err), path=self.path, trial=self.trial) from None
        return buffer


# --------------------------------------------------------------------------------------------
# Message conversion


def cloud_of(msg: Any) -> CloudMessage:
    """Points (and colours) of a decoded ``PointCloud2``; ValueError if not x, y, z float32."""
    fields = {str(f.name): (int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields}
    for name, offset in (("x", 0), ("y", 4), ("z", 8)):
        if fields.get(name, (None,))[0] != offset or fields[name][1] != _POINTFIELD_FLOAT32:
            msg_text = f"cloud field {name!r} is not FLOAT32 at offset {offset}"
            raise ValueError(msg_text)
    if msg.is_bigendian:
        msg_text = "big-endian clouds are not supported"
        raise ValueError(msg_text)
    height, width, step = int(msg.height), int(msg.width), int(msg.point_step)
    n = height * width
    raw = np.asarray(msg.data, dtype=np.uint8)
    if step < 12 or raw.size != n * step:
        msg_text = f"cloud data holds {raw.size} bytes, expected {n} points x {step}"
        raise ValueError(msg_text)
    rows = raw.reshape(n, step)
    points: NDArray[np.float32] = (
        np.ascontiguousarray(rows[:, :12]).view("<f4").astype(np.float32).reshape(n, 3)
    )
    rgb: NDArray[np.uint8] | None = None
    if "rgb" in fields and fields["rgb"][0] == 12 and step >= 16:
        packed = np.ascontiguousarray(rows[:, 12:16]).view("<u4").reshape(n)
        rgb = np.stack(
            [(packed >> 16) & 0xFF, (packed >> 8) & 0xFF, packed & 0xFF], axis=-1
        ).astype(np.uint8)
    if height > 1:
        points = points.reshape(height, width, 3)
        rgb = None if rgb is None else rgb.reshape(height, width, 3)
    return CloudMessage(points, rgb, str(msg.header.frame_id), stamp_ns(msg.header))


# --------------------------------------------------------------------------------------------
# Trial rows


def _lookup(record: Mapping[str, Any], column: str) -> Any:
    value = record.get(column)
    if value is not None and not isinstance(value, dict):
        return value
    names = _ALIASES.get(column, (column,))
    for name in names:
        if name in record and not isinstance(record[name], dict):
            return record[name]
    for nest in _NESTED:
        sub = record.get(nest)
        if isinstance(sub, dict):
            for name in (*names, column.removeprefix("candidate_")):
                if name in sub and not isinstance(sub[name], dict):
                    return sub[name]
    return None


def _extra_of(record: Mapping[str, Any]) -> dict[str, Any]:
    """The source-specific scalars a trial record carries under ``extra``."""
    extra = record.get("extra")
    if not isinstance(extra, dict):
        return {}
    return {
        str(k): v for k, v in extra.items() if v is None or isinstance(v, bool | int | float | str)
    }


def _extra_column(name: str, values: list[Any]) -> pl.Series:
    """An extra column: Float64 when every value is a number (NaN kept), else String."""
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pl.Series(name, values, dtype=pl.Boolean)
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        floats = [None if v is None else float(v) for v in values]
        return pl.Series(name, floats, dtype=pl.Float64, nan_to_null=False)
    return pl.Series(name, [None if v is None else str(v) for v in values], dtype=pl.String)


def _row_from_record(record: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for col in TRIAL_SCHEMA:
        value = record.get(col)
        out[col] = _lookup(record, col) if value is None or isinstance(value, dict) else value
    return out


def _row_from_messages(tf: TrialFile) -> dict[str, Any]:
    """A trial row rebuilt from the small messages of a file that has no trial record."""
    row: dict[str, Any] = {}
    candidates: list[GraspCandidate] = []
    topics = [wk.TOPIC_TRIAL_EVENT, wk.TOPIC_ACTION, wk.TOPIC_OUTCOME, wk.TOPIC_CANDIDATES]
    try:
        for topic, stamp, msg in tf.decoded(topics):
            m: Any = msg
            if topic == wk.TOPIC_TRIAL_EVENT:
                if m.event == wk.EVENT_TRIAL_BEGIN:
                    row.update(episode=m.episode, trial=m.trial, phase=m.phase, start_ns=stamp)
                elif m.event in (wk.EVENT_TRIAL_END, wk.EVENT_TRIAL_ABORTED):
                    row["end_ns"] = stamp
                    row["detail"] = m.detail
            elif topic == wk.TOPIC_CANDIDATES:
                candidates = candidates_of(m)
                row.update(object_id=m.object_id, strategy=m.strategy)
            elif topic == wk.TOPIC_ACTION:
                row.update(
                    episode=m.episode,
                    trial=m.trial,
                    phase=m.phase,
                    state_key=m.state_key,
                    action=m.action,
                    epsilon=m.epsilon,
                    explored=m.explored,
                )
            elif topic == wk.TOPIC_OUTCOME:
                for name in OUTCOME_SUMMARY_FIELDS:
                    row[name] = getattr(m, name)
    except SessionError as err:
        tf.problems.append(str(err))
    action = row.get("action")
    chosen = next((c for c in candidates if action is not None and c.index == action), None)
    if chosen is None and action is not None and 0 <= int(action) < len(candidates):
        chosen = candidates[int(action)]
    if chosen is not None:
        row.update(
            grasp_offset=chosen.offset_m,
            cell_i=chosen.cell_i,
            cell_j=chosen.cell_j,
            nx=chosen.nx,
            ny=chosen.ny,
            is_valid=chosen.is_valid,
            invalid_reason=chosen.invalid_reason,
        )
    return row


class _DeferredTrialFile(TrialFile):
    """A finished trial file listed in the session's trial index: opened only when used.

    Listing trials reads its ``comgrasp.trial`` record from the index line; anything else
    (messages, clouds, TF, metadata) opens the file through its summary on first use.
    """

    def __init__(self, path: Path, *, trial: int | None, record_json: str) -> None:
        self.__dict__.update(
            path=path, trial=trial, partial=False, problems=[], _record_json=record_json
        )

    def __getattr__(self, name: str) -> Any:
        state = self.__dict__
        if name.startswith("__") or "_record_json" not in state:
            raise AttributeError(name)
        state.pop("_record_json")  # open it for real, once
        trial, problems = state["trial"], state["problems"]
        TrialFile.__init__(self, state["path"], trial=trial)
        self.problems[:0] = problems
        return getattr(self, name)

    @property
    def salvaged(self) -> bool:
        """Deferred files are complete and indexed (their size matched the index)."""
        return "_record_json" not in self.__dict__ and self.scan is not None

    def metadata_record(self, name: str, *, only: str | None = None) -> dict[str, str] | None:
        """The trial record straight from the index while the file is not open."""
        record_json = self.__dict__.get("_record_json")
        if name == wk.METADATA_TRIAL and record_json is not None:
            return {"json": record_json}
        return super().metadata_record(name, only=only)


def _trial_index(directory: Path, problems: list[str]) -> dict[str, tuple[int, str]]:
    """File name -> (size, trial record JSON) from the trial index (torn lines skipped; a
    line failing its CRC is left out and named in ``problems``)."""
    path = directory / wk.TRIAL_INDEX_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return {}
    out: dict[str, tuple[int, str]] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        try:
            entry = json.loads(line)
            if (why := crc_problem(entry)) is not None:
                # a changed line: the file is read from its own (CRC-checked) record
                problems.append(f"{path}: line {number}: {why}; that trial read from its file")
                continue
            out[str(entry["file"])] = (int(entry["size"]), str(entry["record"]))
        except (ValueError, KeyError, TypeError, AttributeError):
            continue  # a crash mid-append tears at most the last line
    return out


def _empty_trials() -> pl.DataFrame:
    return pl.DataFrame(schema=TRIAL_SCHEMA)


# --------------------------------------------------------------------------------------------
# The session


class Session:
    """A recorded session: the trials table, session metadata, and lazy access to each trial.

    Attributes:
        trials: polars DataFrame, one row per trial (columns, types and units:
            ``comgrasp.analysis.trials_columns()``), read from the trial records only.
        config: the ``comgrasp.config`` record (seed, stability, reward, qlearning, policy,
            twin settings); :class:`comgrasp.analysis.SessionConfig` reads it.
        metadata: every session-level metadata record by name (``comgrasp.session``,
            ``comgrasp.config``, ``comgrasp.calibration``, ``comgrasp.object``).
        name: the session name (its directory name); path: its directory.
        problems: what could not be read (one line each, naming the file).

    Clouds, TF and messages are read on demand: :meth:`cloud`, :meth:`tf`,
    :meth:`candidates`, :meth:`messages`.
    """

    def __init__(self, path: Path, files: list[TrialFile], problems: list[str]) -> None:
        self.path = path
        self._files = files
        self._by_trial: dict[int, TrialFile] = {}
        self.problems = list(problems)
        for index, tf in enumerate(files):
            self.problems.extend(tf.problems)
            if tf.trial is None:
                tf.trial = index
        self.metadata = self._read_metadata()
        self.config: dict[str, Any] = dict(self.metadata.get(wk.METADATA_CONFIG, {}))
        info = self.metadata.get(wk.METADATA_SESSION, {})
        default = path.stem if path.suffix == ".mcap" else path.name
        name = next((info[k] for k in ("name", "session", "session_id") if info.get(k)), default)
        self.name = str(name)
        self.trials = self._build_trials()
        for tf in self._files:
            if tf.trial is not None:
                self._by_trial.setdefault(tf.trial, tf)

    @property
    def trial_files(self) -> list[Path]:
        """Trial files in trial order (``.partial`` ones included, salvaged)."""
        return [tf.path for tf in self._files]

    def trial_file(self, trial: int) -> TrialFile:
        """The file of one trial; SessionError if the session has no such trial."""
        tf = self._by_trial.get(int(trial))
        if tf is None:
            known = ", ".join(str(t) for t in sorted(self._by_trial)) or "none"
            raise SessionError(f"no trial {trial} (trials: {known})", path=self.path, trial=trial)
        return tf

    def _read_metadata(self) -> dict[str, dict[str, Any]]:
        """Session records from the first file whose copies all pass their CRCs.

        Every trial file carries the session records, so a damaged copy costs nothing.
        """
        for tf in self._files:
            names = [n for n in tf.metadata_names() if n != wk.METADATA_TRIAL]
            if names:
                out: dict[str, dict[str, Any]] = {}
                try:
                    for name in names:
                        raw = tf.metadata_record(name)
                        if raw is not None:
                            out[name] = _decode_record_map(raw)
                except SessionError as err:
                    self.problems.append(f"{err}; session records read from another file")
                    continue
                return out
        return {}

    @cached_property
    def attachments(self) -> dict[str, bytes]:
        """Session-level attachments (object meshes) by name, from the first file holding any."""
        for tf in self._files:
            found = tf.attachments()
            if found:
                return {name: att.data for name, att in found.items()}
        return {}

    def _build_trials(self) -> pl.DataFrame:
        rows: list[dict[str, Any]] = []
        extra_names: set[str] = set()
        default_object = self.config.get("object_id")
        default_strategy = self.config.get("strategy")
        for tf in self._files:
            try:
                raw = tf.metadata_record(wk.METADATA_TRIAL, only="json")
            except SessionError as err:  # a changed record: rebuilt from the messages
                self.problems.append(f"{err}; trial row rebuilt from its messages")
                raw = None
            row = _row_from_record(_decode_record_map(raw)) if raw is not None else {}
            if raw is None or row.get("trial") is None:
                fallback = _row_from_messages(tf)
                row = {**fallback, **{k: v for k, v in row.items() if v is not None}}
            if row.get("trial") is None:
                row["trial"] = tf.trial
            elif tf.trial is not None and int(row["trial"]) != tf.trial:
                self.problems.append(
                    f"{tf.path}: file name says trial {tf.trial}, its record says {row['trial']}"
                )
            tf.trial = int(row["trial"])
            row.setdefault("object_id", None)
            if row.get("object_id") is None:
                row["object_id"] = default_object
            if row.get("strategy") is None:
                row["strategy"] = default_strategy
            if tf.salvaged and not (tf.scan is not None and tf.scan.ok):
                row["status"] = "salvaged"
            elif row.get("status") is None:
                row["status"] = "complete" if raw is not None else "salvaged"
            row["session"] = self.name
            row["file"] = tf.path.name
            out = trials_schema.build_row(row)
            extra = _extra_of(_decode_record_map(raw)) if raw is not None else {}
            extra_names.update(name for name in extra if name not in out)
            rows.append({**extra, **out})
        if not rows:
            return _empty_trials()
        table = trials_schema.frame(rows)
        for name in sorted(extra_names):
            table = table.with_columns(_extra_column(name, [r.get(name) for r in rows]))
        return table.sort("trial")

    # -- per-trial access -----------------------------------------------------------------

    def messages(
        self, trial: int, topics: Sequence[str] | None = None
    ) -> Iterator[tuple[str, int, object]]:
        """(topic, log_time_ns, decoded message) of one trial's file, in log-time order."""
        return self.trial_file(trial).decoded(topics)

    def cloud_message(self, trial: int, phase: str) -> CloudMessage:
        """The cloud of one trial and phase (grasp, lift, scene) with colours, frame and stamp."""
        topic = wk.CLOUD_TOPIC_BY_PHASE.get(phase)
        if topic is None:
            known = ", ".join(wk.CLOUD_TOPIC_BY_PHASE)
            raise SessionError(f"unknown cloud phase {phase!r} (one of {known})", trial=trial)
        for tf in self._cloud_files(trial, phase):
            for _, _, msg in tf.decoded([topic]):
                try:
                    return cloud_of(msg)
                except ValueError as err:
                    raise SessionError(str(err), path=tf.path, trial=trial) from None
        raise SessionError(
            f"no {phase} cloud on {topic}", path=self.trial_file(trial).path, trial=trial
        )

    def _cloud_files(self, trial: int, phase: str) -> list[TrialFile]:
        """The trial's file and, for the scene cloud, earlier files of the same episode."""
        own = self.trial_file(trial)
        if phase != "scene":
            return [own]
        episode = self.trials.filter(pl.col("trial") == trial)["episode"].to_list()
        if not episode or episode[0] is None:
            return [own]
        same = self.trials.filter((pl.col("episode") == episode[0]) & (pl.col("trial") <= trial))
        earlier = [
            self._by_trial[t] for t in reversed(same["trial"].to_list()) if t in self._by_trial
        ]
        return earlier or [own]

    def cloud(self, trial: int, phase: Literal["grasp", "lift", "scene"]) -> NDArray[np.float32]:
        """Points of one trial's cloud: float32 (H, W, 3) organized or (N, 3), NaN holes."""
        return self.cloud_message(trial, phase).points

    def candidates(self, trial: int) -> list[GraspCandidate]:
        """The candidate set in force for a trial (the last one logged in its file)."""
        found: list[GraspCandidate] | None = None
        for _, _, msg in self.messages(trial, [wk.TOPIC_CANDIDATES]):
            found = candidates_of(msg)
        if found is None:
            raise SessionError(
                "no candidates logged", path=self.trial_file(trial).path, trial=trial
            )
        return found

    def tf_buffer(self, trial: int) -> TfBuffer:
        """The TF buffer (static + dynamic) of one trial's file."""
        return self.trial_file(trial).tf_buffer

    def _trial_at(self, stamp_ns: int) -> int:
        rows = self.trials.filter(
            (pl.col("start_ns") <= stamp_ns) & (pl.col("end_ns") >= stamp_ns)
        )["trial"].to_list()
        if rows:
            return int(rows[0])
        if len(self._by_trial) == 1:
            return next(iter(self._by_trial))
        raise SessionError(f"no trial spans stamp {stamp_ns} ns; pass trial=", path=self.path)

    def tf(
        self, target: str, source: str, stamp_ns: int, *, trial: int | None = None
    ) -> NDArray[np.float64]:
        """4 x 4 ``target_from_source`` at a stamp, from the TF of the trial spanning it."""
        t = self._trial_at(stamp_ns) if trial is None else trial
        tf_file = self.trial_file(t)
        try:
            return tf_file.tf_buffer.lookup(target, source, stamp_ns)
        except TransformLookupError as err:
            raise SessionError(err.reason, path=tf_file.path, trial=t) from None

    # -- summary --------------------------------------------------------------------------

    def info(self) -> dict[str, Any]:
        """What ``comgrasp info`` prints: format, trials, episodes, topics, size, duration."""
        topics: dict[str, dict[str, Any]] = {}
        ranges: list[tuple[int, int]] = []
        for tf in self._files:
            types = tf.topic_types()
            for topic, n in tf.topic_counts().items():
                entry = topics.setdefault(topic, {"type": types.get(topic, ""), "count": 0})
                entry["count"] += n
            span = tf.time_range_ns()
            if span is not None:
                ranges.append(span)
        start = min((r[0] for r in ranges), default=0)
        end = max((r[1] for r in ranges), default=0)
        session_meta = self.metadata.get(wk.METADATA_SESSION, {})
        episodes = self.trials["episode"].drop_nulls().unique().to_list()
        statuses = self.trials["status"].value_counts(sort=True)
        return {
            "path": str(self.path),
            "name": self.name,
            "format_version": session_meta.get("format_version"),
            "software_version": session_meta.get("software_version"),
            "trials": self.trials.height,
            "episodes": len(episodes),
            "status": {str(s): int(c) for s, c in statuses.iter_rows()},
            "files": len(self._files),
            "size_bytes": sum(tf.size_bytes for tf in self._files),
            "start_ns": start,
            "end_ns": end,
            "duration_s": (end - start) / 1e9,
            "topics": dict(sorted(topics.items())),
            "problems": list(self.problems),
        }


# --------------------------------------------------------------------------------------------
# Opening


_FILE_LIST = re.compile(r"^( *)relative_file_paths:[ \t]*\n((?:\1- [^\n]*\n)*)", re.MULTILINE)
_EMPTY_FILE_LIST = re.compile(r"^ *relative_file_paths:[ \t]*\[\][ \t]*$", re.MULTILINE)
_PLAIN_NAME = re.compile(r"^[A-Za-z0-9_.\-/]+$")


def _fast_file_list(text: str) -> list[str] | None:
    """``relative_file_paths`` of a block-style metadata.yaml without a YAML parse, or None.

    metadata.yaml grows with every trial; a full YAML parse would dominate listing.
    """
    if "rosbag2_bagfile_information:" not in text:
        return None
    if _EMPTY_FILE_LIST.search(text):
        return []
    match = _FILE_LIST.search(text)
    if match is None:
        return None
    names = [line.strip()[2:].strip() for line in match.group(2).splitlines()]
    if not names or not all(_PLAIN_NAME.match(n) for n in names):
        return None
    return names


def _listed_files(directory: Path) -> tuple[list[str] | None, list[str]]:
    """Files metadata.yaml lists (None without one) and problems reading it."""
    meta = directory / METADATA_FILE
    if not meta.is_file():
        return None, [f"{directory}: no {METADATA_FILE}"]
    try:
        text = meta.read_text(encoding="utf-8")
    except OSError as err:
        return None, [f"{meta}: unreadable ({err.strerror}); trial files found by name"]
    fast = _fast_file_list(text)
    if fast is not None:
        return fast, []
    try:
        doc = safe_yaml.loads(text)
        info = doc["rosbag2_bagfile_information"]
        return [str(p) for p in info.get("relative_file_paths") or []], []
    except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
        return None, [f"{meta}: unreadable ({type(err).__name__}); trial files found by name"]


def open_session(path: str | Path) -> Session:
    """Open a session directory (or a single trial ``.mcap``) and list its trials."""
    root = Path(path)
    if root.is_file():
        _refuse_foreign_file(root)
        return Session(root, [TrialFile(root, trial=_trial_number(root))], [])
    if not root.is_dir():
        raise SessionError("no such session directory or trial file", path=root)
    listed, problems = _listed_files(root)
    with os.scandir(root) as entries:  # d_type from the directory listing: no stat per file
        on_disk = sorted(
            root / e.name for e in entries if _TRIAL_FILE.match(e.name) and e.is_file()
        )
    names = {p.name for p in on_disk}
    if listed is not None:
        for name in listed:
            if name not in names:
                problems.append(f"{root / name}: listed in {METADATA_FILE} but missing")
        for p in on_disk:
            if p.name not in listed and not p.name.endswith(".partial"):
                problems.append(f"{p}: not listed in {METADATA_FILE} (unlisted trial file)")
    if not on_disk:
        raise SessionError("no trial files (trial_NNNNNN.mcap)", path=root)
    index = _trial_index(root, problems)
    files: list[TrialFile] = []
    for p in on_disk:
        entry = index.get(p.name)
        if entry is not None and entry[1] and p.stat().st_size == entry[0]:
            files.append(_DeferredTrialFile(p, trial=_trial_number(p), record_json=entry[1]))
        else:  # not indexed, or changed since: read its own summary (or salvage it)
            files.append(TrialFile(p, trial=_trial_number(p)))
    files.sort(key=lambda tf: (tf.trial if tf.trial is not None else -1, tf.partial))
    return Session(root, files, problems)


def _refuse_foreign_file(path: Path) -> None:
    """A file named alone must at least begin with the MCAP magic, so a stray picture, text or
    a ``.mcap`` holding no MCAP at all is refused, not "salvaged" into an empty row; inside a
    session directory such a file is listed with its problem instead. A ``.partial`` (cut
    before its header was flushed) is salvaged whatever its state."""
    if path.name.endswith(".partial"):
        return
    try:
        with path.open("rb") as f:
            head = f.read(len(mcap_scan.MAGIC))
    except OSError as err:
        raise SessionError(f"cannot read file: {err.strerror}", path=path) from None
    if head == mcap_scan.MAGIC:
        return
    if path.name.endswith(".mcap"):
        raise SessionError("not an MCAP file (no MCAP magic) nor a session", path=path)
    raise SessionError(
        "not a session: expected a session directory, a trial .mcap file or a trial table "
        "(.parquet/.csv)",
        path=path,
    )


def _trial_number(path: Path) -> int | None:
    match = _TRIAL_FILE.match(path.name)
    return int(match.group(1)) if match else None


def _is_session_dir(path: Path) -> bool:
    if (path / METADATA_FILE).is_file():
        return True
    return any(_TRIAL_FILE.match(p.name) for p in path.iterdir())


def open_sessions(paths: Iterable[str | Path]) -> list[Session]:
    """Open several sessions: each path a session dir, a folder of session dirs, or one .mcap."""
    sessions: list[Session] = []
    for item in paths:
        p = Path(item)
        if p.is_dir() and not _is_session_dir(p):
            subdirs = sorted(d for d in p.iterdir() if d.is_dir() and _is_session_dir(d))
            if not subdirs:
                raise SessionError("folder holds no sessions", path=p)
            sessions.extend(open_session(d) for d in subdirs)
        else:
            sessions.append(open_session(p))
    return sessions


def trials_table(sessions: Sequence[Session]) -> pl.DataFrame:
    """The trials of several sessions in one table (session, then trial order)."""
    if not sessions:
        return _empty_trials()
    return pl.concat([s.trials for s in sessions], how="diagonal_relaxed")


def write_trials(sessions: Sequence[Session], out: str | Path) -> Path:
    """Write the trials table as parquet or csv by suffix (deterministic bytes); a parquet
    file also carries the sessions' configs, objects and candidates."""
    from comgrasp.analysis.trial_tables import session_extras, write_trialset

    target = Path(out)
    if target.suffix.lower() not in (".parquet", ".csv"):
        raise SessionError("output must end in .parquet or .csv", path=target)
    extra = session_extras(sessions)
    return write_trialset(replace(extra, trials=trials_table(sessions)), target)


__all__ = [
    "TRIAL_SCHEMA",
    "CloudMessage",
    "Session",
    "TrialFile",
    "candidates_of",
    "cloud_of",
    "open_session",
    "open_sessions",
    "transforms_of",
    "trials_table",
    "write_trials",
]
