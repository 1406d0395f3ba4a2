"""A strict, linear scanner over the MCAP record format, and the salvage of damaged files.

mcap's own readers do not salvage: the seeking reader needs the footer and summary, and the
non-seeking reader yields nothing before raising on a cut-off file. This scanner walks the
records (magic, then opcode byte + uint64 length + body) from the start, checks everything
that can be checked (record lengths, chunk CRCs, uncompressed sizes, chunk time ranges,
message indexes, attachment, data-section and summary CRCs) and stops at the first bad or
incomplete record, reporting its byte offset and what is known to be lost.

Everything it returns comes from records that were complete and passed their checks, so a
salvaged file is always a clean prefix of what was written, never garbage.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, Final

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from comgrasp.checksum import crc32
from comgrasp.errors import SessionError

MAGIC: Final = b"\x89MCAP0\r\n"
RECORD_PREFIX_SIZE: Final = 9  # opcode byte + uint64 length
FOOTER_RECORD_SIZE: Final = RECORD_PREFIX_SIZE + 8 + 8 + 4
MESSAGE_FIXED_SIZE: Final = 2 + 4 + 8 + 8
#: Largest uncompressed chunk read (one 1280 x 720 cloud of 16-byte points is 15 MB).
MAX_CHUNK_UNCOMPRESSED: Final = 256 * 1024 * 1024
#: Opcodes 0x80-0xFF are user-defined and skipped; any other unknown opcode is corruption.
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
_CHUNK_OPCODES: Final = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE})


@dataclass(frozen=True, slots=True)
class RawMessage:
    """One message as stored: channel id, sequence, log and publish time (ns), CDR bytes."""

    channel_id: int
    sequence: int
    log_time_ns: int
    publish_time_ns: int
    data: bytes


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


# --------------------------------------------------------------------------------------------
# Record bodies


def _parse_body(
    reader: Callable[[ReadDataStream], Any], body: bytes, what: str, *, exact: bool = False
) -> Any:
    """Parse one record body with mcap's reader; its fields must fit in the body.

    Bytes after the last known field are padding that the MCAP specification tells readers
    to skip (newer format versions may append fields). With ``exact`` (files we wrote, which
    never pad) they are corruption: a grown record length is caught at that record.
    """
    stream = ReadDataStream(BytesIO(body))
    try:
        record = reader(stream)
    except (struct.error, EndOfFile, UnicodeDecodeError, ValueError, OverflowError) as err:
        msg = f"malformed {what} record ({type(err).__name__})"
        raise ValueError(msg) from None
    if stream.count > len(body) or (exact and stream.count != len(body)):
        msg = f"malformed {what} record: fields take {stream.count} of {len(body)} bytes"
        raise ValueError(msg)
    return record


def _string_at(body: bytes, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", body, pos)
    start = pos + 4
    if start + n > len(body):
        msg = "string overruns its record"
        raise ValueError(msg)
    return body[start : start + n].decode("utf-8"), start + n


def parse_metadata_index(body: bytes) -> MetadataIndex:
    """A metadata index record body (fast path for listing), fields checked."""
    try:
        offset, length = struct.unpack_from("<QQ", body, 0)
        name, end = _string_at(body, 16)
    except (struct.error, UnicodeDecodeError) as err:
        msg = f"malformed metadata index record ({type(err).__name__})"
        raise ValueError(msg) from None
    if end > len(body):
        msg = "malformed metadata index record: fields overrun the record"
        raise ValueError(msg)
    return MetadataIndex(offset=offset, length=length, name=name)


def parse_metadata_body(body: bytes, *, only: str | None = None) -> tuple[str, dict[str, str]]:
    """Name and key/value map of a metadata record body (fast path), fields checked.

    With ``only``, parsing stops at that key (listing needs only the ``json`` key, written first).
    """
    try:
        name, pos = _string_at(body, 0)
        (map_len,) = struct.unpack_from("<I", body, pos)
        pos += 4
        end = pos + map_len
        if end > len(body):  # bytes after the map are padding (skipped)
            msg = "malformed metadata record: map length overruns the record"
            raise ValueError(msg)
        out: dict[str, str] = {}
        while pos < end:
            key, pos = _string_at(body, pos)
            value, pos = _string_at(body, pos)
            out[key] = value
            if key == only:
                return name, out
        if pos != end:
            msg = "malformed metadata record: map overruns"
            raise ValueError(msg)
    except (struct.error, UnicodeDecodeError) as err:
        msg = f"malformed metadata record ({type(err).__name__})"
        raise ValueError(msg) from None
    return name, out


def _parse_chunk_header(body: bytes, *, exact: bool = False) -> Chunk:
    """A chunk record body; its stated compressed size must fit (be exactly, with ``exact``)."""
    chunk: Chunk = _parse_body(Chunk.read, body, "chunk")
    size_at = 8 + 8 + 8 + 4 + 4 + len(chunk.compression.encode())
    (stated,) = struct.unpack_from("<Q", body, size_at)
    end = size_at + 8 + stated
    if stated != len(chunk.data) or end > len(body) or (exact and end != len(body)):
        msg = f"chunk states {stated} compressed bytes, the record holds {len(chunk.data)}"
        raise ValueError(msg)
    return chunk


def _parse_message(body: bytes) -> Message:
    if len(body) < MESSAGE_FIXED_SIZE:
        msg = f"message record of {len(body)} bytes is shorter than its fixed fields"
        raise ValueError(msg)
    channel_id, sequence, log_time, publish_time = struct.unpack_from("<HIQQ", body, 0)
    return Message(
        channel_id=channel_id,
        sequence=sequence,
        log_time=log_time,
        publish_time=publish_time,
        data=bytes(body[MESSAGE_FIXED_SIZE:]),
    )


def parse_attachment(body: bytes, *, exact: bool = False) -> Attachment:
    """An attachment record body, its CRC (over the fields before it) checked when set."""
    attachment: Attachment = _parse_body(Attachment.read, body, "attachment", exact=exact)
    crc_at = 8 + 8 + 4 + len(attachment.name.encode()) + 4
    crc_at += len(attachment.media_type.encode()) + 8 + len(attachment.data)
    (stored,) = struct.unpack_from("<I", body, crc_at)
    if stored != 0:
        computed = crc32(body[:crc_at])
        if computed != stored:
            msg = f"attachment CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
            raise ValueError(msg)
    return attachment


def decompress_chunk(chunk: Chunk) -> bytes:
    """Decompressed records of a chunk, with its uncompressed size and CRC checked.

    The stated size is checked against :data:`MAX_CHUNK_UNCOMPRESSED` before anything is
    allocated, and no decompressor may produce more than it: a chunk claiming (or inflating
    to) a terabyte is an error, not an allocation.
    """
    if chunk.uncompressed_size > MAX_CHUNK_UNCOMPRESSED:
        msg = (
            f"chunk states {chunk.uncompressed_size} uncompressed bytes, over the "
            f"{MAX_CHUNK_UNCOMPRESSED}-byte limit"
        )
        raise ValueError(msg)
    if chunk.compression == "":
        data = chunk.data
    elif chunk.compression == "lz4":
        import lz4.frame

        try:
            inflater = lz4.frame.LZ4FrameDecompressor()
            data = inflater.decompress(chunk.data, max_length=chunk.uncompressed_size)
            if not inflater.eof:
                msg = f"lz4 chunk inflates past its stated {chunk.uncompressed_size} bytes"
                raise ValueError(msg)
        except ValueError:
            raise
        except Exception as err:  # lz4 raises RuntimeError on bad frames
            msg = f"lz4 chunk does not decompress ({err})"
            raise ValueError(msg) from None
    elif chunk.compression == "zstd":
        import zstandard

        try:
            declared = zstandard.frame_content_size(chunk.data)
            if declared > chunk.uncompressed_size:  # -1: not declared
                msg = f"zstd frame declares {declared} bytes, the chunk {chunk.uncompressed_size}"
                raise ValueError(msg)
            data = zstandard.ZstdDecompressor().decompress(  # 0 would mean "no limit"
                chunk.data, max_output_size=max(1, chunk.uncompressed_size)
            )
        except zstandard.ZstdError as err:
            msg = f"zstd chunk does not decompress ({err})"
            raise ValueError(msg) from None
    else:
        msg = f"unknown chunk compression {chunk.compression!r}"
        raise ValueError(msg)
    if len(data) != chunk.uncompressed_size:
        msg = (
            f"chunk uncompressed size {len(data)} differs from the stored {chunk.uncompressed_size}"
        )
        raise ValueError(msg)
    if chunk.uncompressed_crc != 0:
        computed = crc32(data)
        if computed != chunk.uncompressed_crc:
            msg = (
                f"chunk CRC mismatch (stored {chunk.uncompressed_crc:#010x}, "
                f"computed {computed:#010x})"
            )
            raise ValueError(msg)
    return data


def iter_chunk_records(data: bytes) -> Iterator[tuple[int, int, bytes]]:
    """(offset, opcode, body) of each record in decompressed chunk data; checks framing."""
    view = memoryview(data)
    pos = 0
    end = len(data)
    while pos < end:
        if end - pos < RECORD_PREFIX_SIZE:
            msg = f"chunk record at inner offset {pos} cut off"
            raise ValueError(msg)
        opcode = view[pos]
        (length,) = struct.unpack_from("<Q", view, pos + 1)
        if length > end - pos - RECORD_PREFIX_SIZE:
            msg = f"chunk record at inner offset {pos} overruns the chunk"
            raise ValueError(msg)
        if opcode not in _CHUNK_OPCODES:
            msg = f"unexpected opcode {opcode:#04x} inside a chunk at inner offset {pos}"
            raise ValueError(msg)
        start = pos + RECORD_PREFIX_SIZE
        yield pos, opcode, bytes(view[start : start + length])
        pos = start + length


@dataclass
class ParsedChunk:
    """Records of one verified chunk: schemas, channels, messages with their inner offsets."""

    schemas: list[Schema]
    channels: list[Channel]
    messages: list[tuple[int, Message]]


def parse_chunk_record(body: bytes) -> Chunk:
    """A chunk from its record body (after opcode and length), fields checked."""
    return _parse_chunk_header(body)


def parse_chunk(chunk: Chunk, known_channels: dict[int, Channel] | None = None) -> ParsedChunk:
    """Decompress and verify one chunk: CRC, size, framing, time range, channel ids.

    Raises ValueError saying what is wrong.
    """
    data = decompress_chunk(chunk)
    schemas: list[Schema] = []
    channels: list[Channel] = []
    messages: list[tuple[int, Message]] = []
    channel_ids = set(known_channels or ())
    for inner, opcode, body in iter_chunk_records(data):
        if opcode == Opcode.MESSAGE:
            message = _parse_message(body)
            if message.channel_id not in channel_ids:
                msg = f"message at inner offset {inner} names unknown channel {message.channel_id}"
                raise ValueError(msg)
            messages.append((inner, message))
        elif opcode == Opcode.CHANNEL:
            channel: Channel = _parse_body(Channel.read, body, "channel")
            channels.append(channel)
            channel_ids.add(channel.id)
        else:
            schemas.append(_parse_body(Schema.read, body, "schema"))
    if messages:
        first = min(m.log_time for _, m in messages)
        last = max(m.log_time for _, m in messages)
        if (first, last) != (chunk.message_start_time, chunk.message_end_time):
            msg = (
                f"chunk time range [{chunk.message_start_time}, {chunk.message_end_time}] "
                f"differs from its messages' [{first}, {last}]"
            )
            raise ValueError(msg)
    return ParsedChunk(schemas, channels, messages)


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
                channel: Channel = _parse_body(Channel.read, inner, "channel")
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
                index: ChunkIndex = _parse_body(ChunkIndex.read, body, "chunk index")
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
                schema: Schema = _parse_body(Schema.read, body, "schema")
                schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel: Channel = _parse_body(Channel.read, body, "channel")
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
                mi: MessageIndex = _parse_body(MessageIndex.read, body, "message index")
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
                header: Header = _parse_body(Header.read, body, "header")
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
                mi: MessageIndex = _parse_body(
                    MessageIndex.read, body, "message index", exact=exact
                )
                for log_time, inner in mi.records:
                    if pending_index.get(inner) != (mi.channel_id, log_time):
                        msg = "message index names no such message in the preceding chunk"
                        raise ValueError(msg)
                continue
            pending_index = {}
            skipped_chunk = False
            if opcode == Opcode.CHUNK:
                chunk = _parse_chunk_header(body, exact=exact)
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
                        result.messages.append(_raw(message))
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
                schema = _parse_body(Schema.read, body, "schema", exact=exact)
                if not in_summary:
                    result.schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel = _parse_body(Channel.read, body, "channel", exact=exact)
                if not in_summary:
                    result.channels[channel.id] = channel
            elif opcode == Opcode.MESSAGE:
                message = _parse_message(body)
                if message.channel_id not in result.channels:
                    msg = f"message names unknown channel {message.channel_id}"
                    raise ValueError(msg)
                result.message_total += 1
                if keep_messages:
                    result.messages.append(_raw(message))
            elif opcode == Opcode.ATTACHMENT:
                result.attachments.append(parse_attachment(body, exact=exact))
            elif opcode == Opcode.METADATA:
                result.metadata.append(_parse_body(Metadata.read, body, "metadata", exact=exact))
            elif opcode == Opcode.DATA_END:
                data_end: DataEnd = _parse_body(DataEnd.read, body, "data end", exact=exact)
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
                result.statistics = _parse_body(Statistics.read, body, "statistics", exact=exact)
            elif opcode == Opcode.CHUNK_INDEX:
                result.summary_chunk_indexes.append(
                    _parse_body(ChunkIndex.read, body, "chunk index", exact=exact)
                )
            elif opcode == Opcode.ATTACHMENT_INDEX:
                _parse_body(AttachmentIndex.read, body, "attachment index", exact=exact)
            elif opcode == Opcode.METADATA_INDEX:
                _parse_body(MetadataIndex.read, body, "metadata index", exact=exact)
            elif opcode == Opcode.SUMMARY_OFFSET:
                _parse_body(SummaryOffset.read, body, "summary offset", exact=exact)
            elif opcode == Opcode.FOOTER:
                footer: Footer = _parse_body(Footer.read, body, "footer", exact=exact)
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


def _raw(message: Message) -> RawMessage:
    return RawMessage(
        channel_id=message.channel_id,
        sequence=message.sequence,
        log_time_ns=message.log_time,
        publish_time_ns=message.publish_time,
        data=message.data,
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
            f"summary counts {stats.message_count} messages, the file holds {result.message_total}"
        )
        raise ValueError(msg)


def scan_file(path: str | Path, *, keep_messages: bool = True, resync: bool = False) -> ScanResult:
    """Linear scan of one MCAP file, stopping at the first bad or incomplete record.

    With ``resync`` a corrupt chunk that the file's own summary indexes is skipped (its
    messages counted as lost from their message indexes) and the scan goes on after it.
    """
    file_path = Path(path)
    try:
        data = file_path.read_bytes()
    except OSError as err:
        raise SessionError(f"cannot read file: {err.strerror}", path=file_path) from None
    return scan_bytes(data, file_path, keep_messages=keep_messages, resync=resync)


__all__ = [
    "MAGIC",
    "MAX_CHUNK_UNCOMPRESSED",
    "ChunkInfo",
    "LostData",
    "ParsedChunk",
    "RawMessage",
    "ScanResult",
    "decompress_chunk",
    "iter_chunk_records",
    "parse_attachment",
    "parse_chunk",
    "parse_chunk_record",
    "parse_metadata_body",
    "parse_metadata_index",
    "read_tail_summary",
    "scan_bytes",
    "scan_file",
]
