"""A strict, linear scanner over the MCAP record format, and the salvage of damaged files.

mcap's own readers do not salvage: the seeking reader needs the footer and summary, and the
non-seeking reader yields nothing before raising on a cut-off file. This scanner walks the
records (magic, then opcode byte + uint64 length + body) from the start, checks everything
that can be checked (record lengths, chunk CRCs, uncompressed sizes, chunk time ranges,
message indexes, attachment, data-section and summary CRCs) and stops at the first bad or
incomplete record, reporting its byte offset and what is known to be lost.

Everything it returns comes from records that were complete and passed their checks, so a
salvaged file is always a clean prefix of what was written, never garbage. The scan is pure
(bytes in, :class:`ScanResult` out); :func:`comgrasp.storage.trial_file.scan_file` reads the
file. Record bodies are parsed by :mod:`comgrasp.storage.mcap_records`.
"""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from comgrasp.checksum import crc32
from comgrasp.storage.mcap_records import (
    FOOTER_RECORD_SIZE,
    MAGIC,
    RECORD_PREFIX_SIZE,
    RawMessage,
    parse_attachment,
    parse_body,
    parse_chunk,
    parse_chunk_header,
    parse_message,
    raw_message,
)
from comgrasp.wording import counted

_USER_OPCODE_MIN: Final = 0x80

_DATA_OPCODES: Final = frozenset(
    {
        Opcode.SCHEMA,
        Opcode.CHANNEL,
        Opcode.MESSAGE,
        Opcode.CHUNK,
        Opcode.MESSAGE_INDEX,
        Opcode.ATTACHMENT,
        Opcode.METADATA,
        Opcode.DATA_END,
    }
)
_SUMMARY_OPCODES: Final = frozenset(
    {
        Opcode.SCHEMA,
        Opcode.CHANNEL,
        Opcode.STATISTICS,
        Opcode.CHUNK_INDEX,
        Opcode.ATTACHMENT_INDEX,
        Opcode.METADATA_INDEX,
        Opcode.SUMMARY_OFFSET,
        Opcode.FOOTER,
    }
)


@dataclass(frozen=True, slots=True)
class ChunkInfo:
    """Where a verified chunk lies and what it held."""

    offset: int
    record_length: int
    compression: str
    message_start_ns: int
    message_end_ns: int
    uncompressed_size: int
    message_count: int


@dataclass(frozen=True)
class LostData:
    """What a damaged file is known to have lost beyond its clean prefix."""

    bytes_lost: int
    messages_by_topic: dict[str, int] = field(default_factory=dict)
    chunks: int = 0
    count_known: bool = False

    def describe(self) -> str:
        """One line for humans: bytes lost and, when known, messages per topic."""
        parts = [f"{self.bytes_lost} bytes unreadable"]
        if self.chunks:
            parts.append(f"{self.chunks} chunk(s)")
        if self.messages_by_topic:
            listed = ", ".join(f"{t}: {n}" for t, n in sorted(self.messages_by_topic.items()))
            prefix = "messages lost" if self.count_known else "messages lost (at least)"
            parts.append(f"{prefix}: {listed}")
        elif not self.count_known and self.bytes_lost:
            parts.append("number of lost messages unknown")
        return "; ".join(parts)


@dataclass
class ScanResult:
    """What a linear scan read from one MCAP file, and where and why it stopped."""

    path: Path
    file_size: int
    profile: str = ""
    library: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[RawMessage] = field(default_factory=list)
    #: Messages read and verified (also counted when ``keep_messages`` is False).
    message_total: int = 0
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    chunks: list[ChunkInfo] = field(default_factory=list)
    #: The summary section as found in the file (None when not reached or absent).
    summary_chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    statistics: Statistics | None = None
    data_end_reached: bool = False
    complete: bool = False
    stop_offset: int | None = None
    stop_reason: str = ""
    lost: LostData | None = None
    #: Damage skipped over by a resynchronizing scan (offset, reason, lost).
    skipped: list[tuple[int, str, LostData]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when the whole file was read and every check passed."""
        return self.complete and self.stop_offset is None and not self.skipped

    def message_counts(self) -> dict[str, int]:
        """Salvaged messages per topic."""
        counts: Counter[str] = Counter()
        for message in self.messages:
            channel = self.channels.get(message.channel_id)
            counts[channel.topic if channel else f"<channel {message.channel_id}>"] += 1
        return dict(counts)

    def problems(self) -> list[str]:
        """Human-readable lines naming file, offset, reason and what was lost."""
        lines = [
            f"{self.path}: offset {offset}: {reason}; skipped: {lost.describe()}"
            for offset, reason, lost in self.skipped
        ]
        if self.stop_offset is not None:
            lost = self.lost.describe() if self.lost else "unknown"
            lines.append(
                f"{self.path}: offset {self.stop_offset}: {self.stop_reason}; lost: {lost}"
            )
        return lines


def _count_partial_uncompressed(
    body: bytes, channels: dict[int, Channel]
) -> tuple[dict[str, int], bool]:
    """Messages visible in the readable part of a cut-off uncompressed chunk (at least lost)."""
    counts: Counter[str] = Counter()
    header_size = 8 + 8 + 8 + 4
    if len(body) < header_size + 4:
        return {}, False
    (comp_len,) = struct.unpack_from("<I", body, header_size)
    if comp_len != 0:
        return {}, False
    start = header_size + 4 + 8
    data = memoryview(body)[start:]
    pos = 0
    local = dict(channels)
    while len(data) - pos >= RECORD_PREFIX_SIZE:
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if length > len(data) - pos - RECORD_PREFIX_SIZE:
            if opcode == Opcode.MESSAGE and len(data) - pos >= RECORD_PREFIX_SIZE + 2:
                (cid,) = struct.unpack_from("<H", data, pos + RECORD_PREFIX_SIZE)
                if cid in local:
                    counts[local[cid].topic] += 1
            break
        inner = bytes(data[pos + RECORD_PREFIX_SIZE : pos + RECORD_PREFIX_SIZE + length])
        if opcode == Opcode.MESSAGE and len(inner) >= 2:
            (cid,) = struct.unpack_from("<H", inner, 0)
            counts[local[cid].topic if cid in local else f"<channel {cid}>"] += 1
        elif opcode == Opcode.CHANNEL:
            try:
                channel: Channel = parse_body(Channel.read, inner, "channel")
            except ValueError:
                break
            local[channel.id] = channel
        pos += RECORD_PREFIX_SIZE + length
    return dict(counts), False


# --------------------------------------------------------------------------------------------
# The file scan


def read_tail_summary(data: bytes) -> tuple[Footer, bytes] | None:
    """Footer and summary bytes of a file that ends in a well-formed footer + magic, else None."""
    if len(data) < len(MAGIC) * 2 + FOOTER_RECORD_SIZE or not data.endswith(MAGIC):
        return None
    footer_at = len(data) - len(MAGIC) - FOOTER_RECORD_SIZE
    if data[footer_at] != Opcode.FOOTER:
        return None
    (length,) = struct.unpack_from("<Q", data, footer_at + 1)
    if length != FOOTER_RECORD_SIZE - RECORD_PREFIX_SIZE:
        return None
    summary_start, summary_offset_start, summary_crc = struct.unpack_from(
        "<QQI", data, footer_at + RECORD_PREFIX_SIZE
    )
    footer = Footer(summary_start, summary_offset_start, summary_crc)
    if summary_start == 0:
        return footer, b""
    if not len(MAGIC) <= summary_start <= footer_at:
        return None
    return footer, data[summary_start:footer_at]


def _summary_chunk_indexes(data: bytes) -> dict[int, ChunkIndex]:
    """Chunk indexes by chunk offset from a file's summary, when it has a readable one."""
    tail = read_tail_summary(data)
    if tail is None:
        return {}
    _, summary = tail
    out: dict[int, ChunkIndex] = {}
    pos = 0
    while len(summary) - pos >= RECORD_PREFIX_SIZE:
        opcode = summary[pos]
        (length,) = struct.unpack_from("<Q", summary, pos + 1)
        body = summary[pos + RECORD_PREFIX_SIZE : pos + RECORD_PREFIX_SIZE + length]
        if len(body) != length:
            break
        if opcode == Opcode.CHUNK_INDEX:
            try:
                index: ChunkIndex = parse_body(ChunkIndex.read, body, "chunk index")
            except ValueError:
                break
            out[index.chunk_start_offset] = index
        pos += RECORD_PREFIX_SIZE + length
    return out


def _verified_summary_records(data: bytes) -> tuple[dict[int, Schema], dict[int, Channel]]:
    """Schemas and channels of a summary whose CRC holds (empty without one).

    A writer defines a channel once, in the first chunk that uses it; when that chunk is
    damaged, these copies let a salvage keep the later chunks on the same channel.
    """
    tail = read_tail_summary(data)
    if tail is None or tail[0].summary_crc == 0 or not tail[1]:
        return {}, {}
    footer, summary = tail
    footer_at = len(data) - len(MAGIC) - FOOTER_RECORD_SIZE
    covered = crc32(data[footer_at : footer_at + RECORD_PREFIX_SIZE + 16], crc32(summary))
    if covered != footer.summary_crc:
        return {}, {}
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    pos = 0
    try:
        while len(summary) - pos >= RECORD_PREFIX_SIZE:
            opcode = summary[pos]
            (length,) = struct.unpack_from("<Q", summary, pos + 1)
            body = summary[pos + RECORD_PREFIX_SIZE : pos + RECORD_PREFIX_SIZE + length]
            if opcode == Opcode.SCHEMA:
                schema: Schema = parse_body(Schema.read, body, "schema")
                schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel: Channel = parse_body(Channel.read, body, "channel")
                channels[channel.id] = channel
            pos += RECORD_PREFIX_SIZE + length
    except ValueError:
        return {}, {}
    return schemas, channels


def _lost_from_indexes(
    data: bytes, indexes: list[ChunkIndex], channels: dict[int, Channel]
) -> dict[str, int] | None:
    """Messages per topic that the given chunks held, from their message index records."""
    counts: Counter[str] = Counter()
    for index in indexes:
        if not index.message_index_offsets:
            return None
        for cid, offset in index.message_index_offsets.items():
            if offset + RECORD_PREFIX_SIZE > len(data) or data[offset] != Opcode.MESSAGE_INDEX:
                return None
            (length,) = struct.unpack_from("<Q", data, offset + 1)
            body = data[offset + RECORD_PREFIX_SIZE : offset + RECORD_PREFIX_SIZE + length]
            try:
                mi: MessageIndex = parse_body(MessageIndex.read, body, "message index")
            except ValueError:
                return None
            topic = channels[cid].topic if cid in channels else f"<channel {cid}>"
            counts[topic] += len(mi.records)
    return dict(counts)


def scan_bytes(
    data: bytes,
    path: str | Path = "<memory>",
    *,
    keep_messages: bool = True,
    resync: bool = False,
) -> ScanResult:
    """Scan a whole MCAP file held in memory; see :func:`scan_file`."""
    result = ScanResult(path=Path(path), file_size=len(data))
    view = memoryview(data)
    end = len(data)
    if end < len(MAGIC) or data[: len(MAGIC)] != MAGIC:
        result.stop_offset = 0
        result.stop_reason = "not an MCAP file (bad or missing magic)"
        result.lost = LostData(bytes_lost=end)
        return result
    pos = len(MAGIC)
    in_summary = False
    summary_start = 0
    pending_index: dict[int, tuple[int, int]] = {}  # inner offset -> (channel, log time)
    pending_chunk: ChunkInfo | None = None
    summary_indexes: dict[int, ChunkIndex] | None = None
    skipped_chunk = False  # message indexes right after a skipped chunk describe it
    spare_schemas, spare_channels = _verified_summary_records(data) if resync else ({}, {})
    first = True
    exact = False  # set once the header says the file is ours (we never pad records)

    def fail(reason: str, at: int, lost: LostData) -> ScanResult:
        result.stop_offset = at
        result.stop_reason = reason
        result.lost = lost
        return result

    while True:
        record_at = pos
        remaining = end - pos
        if remaining < RECORD_PREFIX_SIZE:
            reason = "file ends mid-record" if remaining else "file ends without footer"
            return fail(f"truncated: {reason}", pos, LostData(bytes_lost=remaining))
        opcode = view[pos]
        (length,) = struct.unpack_from("<Q", view, pos + 1)
        body_at = pos + RECORD_PREFIX_SIZE
        try:
            name = Opcode(opcode).name.lower()
        except ValueError:
            name = f"opcode {opcode:#04x}"
        if length > end - body_at:
            lost = LostData(bytes_lost=remaining)
            if opcode == Opcode.CHUNK:
                counts, known = _count_partial_uncompressed(
                    bytes(view[body_at:end]), result.channels
                )
                lost = LostData(remaining, counts, 1, known)
            if read_tail_summary(data) is not None:
                reason = f"corrupt {name} record: length {length} overruns the file"
                if resync and not in_summary:
                    if summary_indexes is None:
                        summary_indexes = _summary_chunk_indexes(data)
                    after = [off for off in sorted(summary_indexes) if off > record_at]
                    if after:  # framing lost here; the next indexed chunk is found again
                        result.skipped.append((record_at, reason, LostData(after[0] - record_at)))
                        pos, pending_index = after[0], {}
                        continue
                return fail(reason, record_at, LostData(bytes_lost=remaining))
            return fail(
                f"truncated: {name} record needs {length} bytes, {end - body_at} left",
                record_at,
                lost,
            )
        body = bytes(view[body_at : body_at + length])
        pos = body_at + length
        try:
            if first:
                if opcode != Opcode.HEADER:
                    msg = f"first record is {name}, not a header"
                    raise ValueError(msg)
                header: Header = parse_body(Header.read, body, "header")
                result.profile, result.library = header.profile, header.library
                exact = header.library.startswith("comgrasp")
                first = False
                continue
            if opcode >= _USER_OPCODE_MIN:
                continue
            allowed = _SUMMARY_OPCODES if in_summary else _DATA_OPCODES
            if opcode not in allowed:
                where = "summary" if in_summary else "data section"
                msg = f"unexpected {name} record in the {where}"
                raise ValueError(msg)
            if opcode == Opcode.MESSAGE_INDEX and skipped_chunk:
                continue
            if opcode == Opcode.MESSAGE_INDEX:
                mi: MessageIndex = parse_body(MessageIndex.read, body, "message index", exact=exact)
                for log_time, inner in mi.records:
                    if pending_index.get(inner) != (mi.channel_id, log_time):
                        msg = "message index names no such message in the preceding chunk"
                        raise ValueError(msg)
                continue
            pending_index = {}
            skipped_chunk = False
            if opcode == Opcode.CHUNK:
                chunk = parse_chunk_header(body, exact=exact)
                parsed = parse_chunk(chunk, {**spare_channels, **result.channels})
                for _, message in parsed.messages:  # channels defined in a lost chunk
                    spare = spare_channels.get(message.channel_id)
                    if message.channel_id not in result.channels and spare is not None:
                        result.channels[spare.id] = spare
                        if spare.schema_id in spare_schemas:
                            result.schemas.setdefault(
                                spare.schema_id, spare_schemas[spare.schema_id]
                            )
                for schema in parsed.schemas:
                    result.schemas[schema.id] = schema
                for channel in parsed.channels:
                    result.channels[channel.id] = channel
                for inner, message in parsed.messages:
                    pending_index[inner] = (message.channel_id, message.log_time)
                    result.message_total += 1
                    if keep_messages:
                        result.messages.append(raw_message(message))
                pending_chunk = ChunkInfo(
                    offset=record_at,
                    record_length=pos - record_at,
                    compression=chunk.compression,
                    message_start_ns=chunk.message_start_time,
                    message_end_ns=chunk.message_end_time,
                    uncompressed_size=chunk.uncompressed_size,
                    message_count=len(parsed.messages),
                )
                result.chunks.append(pending_chunk)
            elif opcode == Opcode.SCHEMA:
                schema = parse_body(Schema.read, body, "schema", exact=exact)
                if not in_summary:
                    result.schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel = parse_body(Channel.read, body, "channel", exact=exact)
                if not in_summary:
                    result.channels[channel.id] = channel
            elif opcode == Opcode.MESSAGE:
                message = parse_message(body)
                if message.channel_id not in result.channels:
                    msg = f"message names unknown channel {message.channel_id}"
                    raise ValueError(msg)
                result.message_total += 1
                if keep_messages:
                    result.messages.append(raw_message(message))
            elif opcode == Opcode.ATTACHMENT:
                result.attachments.append(parse_attachment(body, exact=exact))
            elif opcode == Opcode.METADATA:
                result.metadata.append(parse_body(Metadata.read, body, "metadata", exact=exact))
            elif opcode == Opcode.DATA_END:
                data_end: DataEnd = parse_body(DataEnd.read, body, "data end", exact=exact)
                if data_end.data_section_crc != 0:
                    computed = crc32(view[:record_at])
                    if computed != data_end.data_section_crc:
                        if not resync:
                            msg = "data section CRC mismatch"
                            raise ValueError(msg)
                        # the records were checked one by one; the summary is read still
                        lost = LostData(0, {}, 0, not result.skipped)
                        result.skipped.append((record_at, "data section CRC mismatch", lost))
                result.data_end_reached = True
                in_summary = True
                summary_start = pos
            elif opcode == Opcode.STATISTICS:
                result.statistics = parse_body(Statistics.read, body, "statistics", exact=exact)
            elif opcode == Opcode.CHUNK_INDEX:
                result.summary_chunk_indexes.append(
                    parse_body(ChunkIndex.read, body, "chunk index", exact=exact)
                )
            elif opcode == Opcode.ATTACHMENT_INDEX:
                parse_body(AttachmentIndex.read, body, "attachment index", exact=exact)
            elif opcode == Opcode.METADATA_INDEX:
                parse_body(MetadataIndex.read, body, "metadata index", exact=exact)
            elif opcode == Opcode.SUMMARY_OFFSET:
                parse_body(SummaryOffset.read, body, "summary offset", exact=exact)
            elif opcode == Opcode.FOOTER:
                footer: Footer = parse_body(Footer.read, body, "footer", exact=exact)
                if footer.summary_crc != 0:
                    computed = crc32(view[summary_start : pos - 4])
                    if computed != footer.summary_crc:
                        msg = "summary CRC mismatch"
                        raise ValueError(msg)
                if bytes(view[pos : pos + len(MAGIC)]) != MAGIC:
                    if end - pos < len(MAGIC):
                        return fail(
                            "truncated: closing magic cut off",
                            pos,
                            LostData(end - pos, {}, 0, True),
                        )
                    msg = "bad closing magic"
                    raise ValueError(msg)
                if end != pos + len(MAGIC):
                    msg = f"{end - pos - len(MAGIC)} bytes after the closing magic"
                    raise ValueError(msg)
                _check_summary(result)
                result.complete = True
                return result
        except ValueError as err:
            reason = f"corrupt {name} record: {err}"
            if summary_indexes is None:
                summary_indexes = _summary_chunk_indexes(data)
            if in_summary:
                return fail(reason, record_at, LostData(end - record_at, {}, 0, True))
            later = [ix for off, ix in sorted(summary_indexes.items()) if off >= record_at]
            bad_index = summary_indexes.get(record_at)
            if resync and bad_index is not None and opcode == Opcode.CHUNK:
                bad_counts = _lost_from_indexes(data, [bad_index], result.channels)
                lost = LostData(
                    length + RECORD_PREFIX_SIZE, bad_counts or {}, 1, bad_counts is not None
                )
                result.skipped.append((record_at, reason, lost))
                pos = record_at + bad_index.chunk_length
                skipped_chunk = True
                continue
            after = [off for off in sorted(summary_indexes) if off > record_at]
            if resync and after and not first:
                # a bad record outside the chunks: later chunks are indexed, so the scan
                # goes on from the next one (what lies between is counted as lost)
                result.skipped.append((record_at, reason, LostData(after[0] - record_at)))
                pos, pending_index = after[0], {}
                continue
            later_counts = _lost_from_indexes(data, later, result.channels) if later else None
            if later_counts is None:
                return fail(reason, record_at, LostData(end - record_at))
            return fail(
                reason, record_at, LostData(end - record_at, later_counts, len(later), True)
            )


def _check_summary(result: ScanResult) -> None:
    """The summary must agree with the data section it indexes."""
    if result.summary_chunk_indexes:
        scanned = {(c.offset, c.record_length, c.compression) for c in result.chunks}
        indexed = {
            (ix.chunk_start_offset, ix.chunk_length, ix.compression)
            for ix in result.summary_chunk_indexes
        }
        if scanned != indexed:
            msg = "summary chunk indexes disagree with the chunks in the file"
            raise ValueError(msg)
    stats = result.statistics
    if stats is not None and stats.message_count != result.message_total:
        msg = (
            f"summary counts {counted(stats.message_count, 'message')}, "
            f"the file holds {result.message_total}"
        )
        raise ValueError(msg)


__all__ = ["ChunkInfo", "LostData", "ScanResult", "read_tail_summary", "scan_bytes"]
