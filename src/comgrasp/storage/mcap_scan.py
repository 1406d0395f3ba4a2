"""A strict, linear scanner over the MCAP record format, and the salvage of damaged files.

mcap's own readers do not salvage: the seeking reader needs the footer and summary, and the
non-seeking reader yields nothing before raising on a cut-off file. This scanner walks the
records (magic, then opcode byte + uint64 length + body) from the start, checks everything
that can be checked (record lengths, chunk CRCs, uncompressed sizes, chunk time ranges,
message indexes, attachment, data-section and summary CRCs) and stops at the first bad or
incomplete record, reporting its byte offset and what is known to be lost.

Everything it returns comes from records that were complete and passed their checks, so a
salvaged file is always a clean prefix of what was written, never garbage. The scan reads
through a :class:`~comgrasp.storage.mcap_records.ByteSource` in bounded pieces: every
claimed length is checked against the file and the :class:`~comgrasp.storage.mcap_records.
Budget` before it is read, chunks are streamed through their decompressors, and messages are
checked and dropped (counted per channel) unless a caller keeps them or takes them one
verified chunk at a time (``sink``). :func:`comgrasp.storage.trial_file.scan_file` scans a
file; record bodies are parsed by :mod:`comgrasp.storage.mcap_records`.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, TypedDict, Unpack

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from comgrasp.checksum import crc32
from comgrasp.storage.mcap_records import (
    DEFAULT_BUDGET,
    FOOTER_RECORD_SIZE,
    MAGIC,
    MESSAGE_FIXED_SIZE,
    PIECE_BYTES,
    RECORD_PREFIX_SIZE,
    Budget,
    ByteSource,
    BytesSource,
    ChunkRecords,
    OverBudget,
    RawMessage,
    Tally,
    check_message_index,
    message_index_count,
    over_limit,
    parse_attachment,
    parse_body,
    read_chunk,
    read_chunk_header,
    read_exact,
)
from comgrasp.wording import counted

_USER_OPCODE_MIN: Final = 0x80
_PREFIX: Final = struct.Struct("<BQ")
_MESSAGE_FIXED: Final = struct.Struct("<HIQQ")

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
#: Summary records read only to be checked (nothing of them is kept): the reader of each.
_CHECKED_ONLY: Final[dict[int, tuple[Callable[[ReadDataStream], object], str]]] = {
    Opcode.ATTACHMENT_INDEX: (AttachmentIndex.read, "attachment index"),
    Opcode.METADATA_INDEX: (MetadataIndex.read, "metadata index"),
    Opcode.SUMMARY_OFFSET: (SummaryOffset.read, "summary offset"),
}

#: Receives each verified batch of kept messages (one chunk's, or one loose message).
MessageSink = Callable[[list[RawMessage]], None]


class ScanOptions(TypedDict, total=False):
    """The keyword options of :func:`scan_source` (defaults there), for those that pass them on."""

    keep_messages: bool
    resync: bool
    budget: Budget
    sink: MessageSink | None
    keep: Callable[[Channel], bool] | None
    hold: int | None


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


@dataclass(frozen=True, slots=True)
class AttachmentRef:
    """A verified attachment: its fields and where it lies; its data is read again when used
    (:func:`read_attachment`), so a scan holds none."""

    offset: int
    record_length: int
    name: str
    media_type: str
    log_time: int
    create_time: int
    size: int


def read_attachment(source: ByteSource, ref: AttachmentRef) -> Attachment:
    """The attachment a scan found, read again and its CRC checked again; ValueError if the
    file no longer holds it."""
    record = read_exact(source, ref.offset, ref.record_length)
    opcode, length = _PREFIX.unpack_from(record, 0)
    if opcode != Opcode.ATTACHMENT or length != ref.record_length - RECORD_PREFIX_SIZE:
        msg = f"no attachment record at offset {ref.offset} any more"
        raise ValueError(msg)
    attachment = parse_attachment(record[RECORD_PREFIX_SIZE:])
    if attachment.name != ref.name or len(attachment.data) != ref.size:
        msg = f"the attachment at offset {ref.offset} changed since the file was scanned"
        raise ValueError(msg)
    return attachment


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
    #: The verified messages, held only when the scan was asked to keep them.
    messages: list[RawMessage] = field(default_factory=list)
    #: Messages read and verified (kept or not).
    message_total: int = 0
    #: Verified messages per channel id, in order of first appearance.
    channel_counts: dict[int, int] = field(default_factory=dict)
    #: Earliest and latest log time of the verified messages (None without any).
    first_log_ns: int | None = None
    last_log_ns: int | None = None
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[AttachmentRef] = field(default_factory=list)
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
        for cid, n in self.channel_counts.items():
            channel = self.channels.get(cid)
            counts[channel.topic if channel else f"<channel {cid}>"] += n
        return dict(counts)

    def time_range_ns(self) -> tuple[int, int] | None:
        """(first, last) log time of the salvaged messages, or None without any."""
        if self.first_log_ns is None or self.last_log_ns is None:
            return None
        return self.first_log_ns, self.last_log_ns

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

    def _keep_schema(self, schema: Schema, size: int, tally: Tally) -> None:
        """Hold a schema (the last of its id wins); its bytes counted once per id."""
        if schema.id not in self.schemas:
            tally.keep_payload(size, "schemas")
        self.schemas[schema.id] = schema

    def _keep_channel(self, channel: Channel, size: int, tally: Tally) -> None:
        """Hold a channel (the last of its id wins); its bytes counted once per id."""
        if channel.id not in self.channels:
            tally.keep_record(size, "channels")
        self.channels[channel.id] = channel

    def _count(self, counts: dict[int, int], first: int | None, last: int | None) -> None:
        """Add a verified batch's messages per channel and time range."""
        for cid, n in counts.items():
            self.channel_counts[cid] = self.channel_counts.get(cid, 0) + n
            self.message_total += n
        if first is not None and (self.first_log_ns is None or first < self.first_log_ns):
            self.first_log_ns = first
        if last is not None and (self.last_log_ns is None or last > self.last_log_ns):
            self.last_log_ns = last


class _Reader:
    """A file's bytes as the scan reads them: the CRC of what was read in order kept as it goes.

    Every byte of the data section is read once in order (chunks stream through it, skipped
    bytes are read in pieces when the CRC needs them), so the data-section and summary CRCs
    cost no second pass.
    """

    def __init__(self, source: ByteSource) -> None:
        self.source = source
        self.size = source.size
        self._start = 0  # the running CRC covers [_start, _pos)
        self._pos = 0
        self._crc = 0
        self._noted = (-1, 0)

    def pread(self, offset: int, length: int) -> bytes:
        """Up to ``length`` bytes at ``offset`` (a read across the CRC's end extends it)."""
        data = self.source.pread(offset, length)
        if offset <= self._pos < offset + len(data):
            self._crc = crc32(memoryview(data)[self._pos - offset :], self._crc)
            self._pos = offset + len(data)
        return data

    def note(self, at: int) -> None:
        """Remember the CRC at a record start, should the scan need it there."""
        if self._pos == at:
            self._noted = (at, self._crc)

    def restart(self, at: int) -> None:
        """Start a new running CRC at ``at`` (the summary's, after the data end)."""
        self._start = self._pos = at
        self._crc = 0
        self._noted = (-1, 0)

    def crc_upto(self, end: int) -> int:
        """CRC-32 of [start, end), reading in pieces what the scan passed over unread."""
        if self._noted[0] == end:
            return self._noted[1]
        if self._pos > end:  # read past it: start again (not on any path of an intact file)
            self._pos, self._crc = self._start, 0
        while self._pos < end:
            self.pread(self._pos, min(PIECE_BYTES, end - self._pos))
        return self._crc


class _Window:
    """Forward reads of small fields far apart, served from one bounded piece at a time."""

    def __init__(self, reader: _Reader, end: int) -> None:
        self._reader = reader
        self._end = end
        self._at = 0
        self._data = b""

    def read(self, offset: int, length: int) -> bytes:
        """Bytes at ``offset`` (fewer at the end)."""
        if not self._at <= offset <= offset + length <= self._at + len(self._data):
            if length > PIECE_BYTES:
                return self._reader.pread(offset, min(length, self._end - offset))
            self._at = offset
            self._data = self._reader.pread(offset, min(PIECE_BYTES, self._end - offset))
        start = offset - self._at
        return self._data[start : start + length]


def _count_partial_uncompressed(
    reader: _Reader, body_at: int, end: int, channels: dict[int, Channel], budget: Budget
) -> tuple[dict[str, int], bool]:
    """Messages visible in the readable part of a cut-off uncompressed chunk (at least lost)."""
    counts: Counter[str] = Counter()
    header_size = 8 + 8 + 8 + 4
    if end - body_at < header_size + 4:
        return {}, False
    (comp_len,) = struct.unpack("<I", reader.pread(body_at + header_size, 4))
    if comp_len != 0:
        return {}, False
    pos = body_at + header_size + 4 + 8
    window = _Window(reader, end)
    local = dict(channels)
    while end - pos >= RECORD_PREFIX_SIZE:
        opcode, length = _PREFIX.unpack(window.read(pos, RECORD_PREFIX_SIZE))
        left = end - pos - RECORD_PREFIX_SIZE
        if length > left:
            if opcode == Opcode.MESSAGE and left >= 2:
                (cid,) = struct.unpack("<H", window.read(pos + RECORD_PREFIX_SIZE, 2))
                if cid in local:
                    counts[local[cid].topic] += 1
            break
        if opcode == Opcode.MESSAGE and length >= 2:
            (cid,) = struct.unpack("<H", window.read(pos + RECORD_PREFIX_SIZE, 2))
            counts[local[cid].topic if cid in local else f"<channel {cid}>"] += 1
        elif opcode == Opcode.CHANNEL:
            if length > budget.record_bytes:
                break
            try:
                body = window.read(pos + RECORD_PREFIX_SIZE, length)
                channel: Channel = parse_body(Channel.read, body, "channel")
            except ValueError:
                break
            local[channel.id] = channel
        pos += RECORD_PREFIX_SIZE + length
    return dict(counts), False


# --------------------------------------------------------------------------------------------
# The footer and summary, read from the end


def read_tail_summary(
    data: bytes | ByteSource, *, limit: int = DEFAULT_BUDGET.records_bytes
) -> tuple[Footer, bytes] | None:
    """Footer and summary bytes of a file that ends in a well-formed footer + magic, else None
    (None too for a summary section larger than ``limit``: it is not read)."""
    source = BytesSource(data) if isinstance(data, bytes | bytearray | memoryview) else data
    size = source.size
    if size < len(MAGIC) * 2 + FOOTER_RECORD_SIZE:
        return None
    footer_at = size - len(MAGIC) - FOOTER_RECORD_SIZE
    tail = source.pread(footer_at, FOOTER_RECORD_SIZE + len(MAGIC))
    if len(tail) != FOOTER_RECORD_SIZE + len(MAGIC) or not tail.endswith(MAGIC):
        return None
    opcode, length = _PREFIX.unpack_from(tail, 0)
    if opcode != Opcode.FOOTER or length != FOOTER_RECORD_SIZE - RECORD_PREFIX_SIZE:
        return None
    summary_start, summary_offset_start, summary_crc = struct.unpack_from(
        "<QQI", tail, RECORD_PREFIX_SIZE
    )
    footer = Footer(summary_start, summary_offset_start, summary_crc)
    if summary_start == 0:
        return footer, b""
    if not len(MAGIC) <= summary_start <= footer_at or footer_at - summary_start > limit:
        return None
    summary = source.pread(summary_start, footer_at - summary_start)
    if len(summary) != footer_at - summary_start:
        return None
    return footer, summary


def _iter_summary(summary: bytes) -> list[tuple[int, bytes]]:
    """(opcode, body) of the whole records of a summary section (stops at a cut one)."""
    out = []
    pos = 0
    while len(summary) - pos >= RECORD_PREFIX_SIZE:
        opcode, length = _PREFIX.unpack_from(summary, pos)
        body = summary[pos + RECORD_PREFIX_SIZE : pos + RECORD_PREFIX_SIZE + length]
        if len(body) != length:
            break
        out.append((opcode, body))
        pos += RECORD_PREFIX_SIZE + length
    return out


def _summary_chunk_indexes(tail: tuple[Footer, bytes] | None) -> dict[int, ChunkIndex]:
    """Chunk indexes by chunk offset from a file's summary, when it has a readable one."""
    if tail is None:
        return {}
    out: dict[int, ChunkIndex] = {}
    for opcode, body in _iter_summary(tail[1]):
        if opcode == Opcode.CHUNK_INDEX:
            try:
                index: ChunkIndex = parse_body(ChunkIndex.read, body, "chunk index")
            except ValueError:
                break
            out[index.chunk_start_offset] = index
    return out


def _verified_summary_records(
    reader: _Reader, tail: tuple[Footer, bytes] | None
) -> tuple[dict[int, Schema], dict[int, Channel]]:
    """Schemas and channels of a summary whose CRC holds (empty without one).

    A writer defines a channel once, in the first chunk that uses it; when that chunk is
    damaged, these copies let a salvage keep the later chunks on the same channel.
    """
    if tail is None or tail[0].summary_crc == 0 or not tail[1]:
        return {}, {}
    footer, summary = tail
    footer_at = reader.size - len(MAGIC) - FOOTER_RECORD_SIZE
    fields = reader.source.pread(footer_at, RECORD_PREFIX_SIZE + 16)
    if crc32(fields, crc32(summary)) != footer.summary_crc:
        return {}, {}
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    try:
        for opcode, body in _iter_summary(summary):
            if opcode == Opcode.SCHEMA:
                schema: Schema = parse_body(Schema.read, body, "schema")
                schemas[schema.id] = schema
            elif opcode == Opcode.CHANNEL:
                channel: Channel = parse_body(Channel.read, body, "channel")
                channels[channel.id] = channel
    except ValueError:
        return {}, {}
    return schemas, channels


def _lost_from_indexes(
    reader: _Reader, indexes: list[ChunkIndex], channels: dict[int, Channel]
) -> dict[str, int] | None:
    """Messages per topic that the given chunks held, from their message index records
    (their entry counts, read from each record's first bytes)."""
    counts: Counter[str] = Counter()
    for index in indexes:
        if not index.message_index_offsets:
            return None
        for cid, offset in index.message_index_offsets.items():
            if offset + RECORD_PREFIX_SIZE + 6 > reader.size:
                return None
            opcode, length = _PREFIX.unpack(reader.pread(offset, RECORD_PREFIX_SIZE))
            if opcode != Opcode.MESSAGE_INDEX:
                return None
            readable = min(length, reader.size - offset - RECORD_PREFIX_SIZE)
            n = message_index_count(reader.pread(offset + RECORD_PREFIX_SIZE, 6), readable)
            if n is None:
                return None
            topic = channels[cid].topic if cid in channels else f"<channel {cid}>"
            counts[topic] += n
    return dict(counts)


# --------------------------------------------------------------------------------------------
# The file scan


def scan_bytes(
    data: bytes, path: str | Path = "<memory>", **options: Unpack[ScanOptions]
) -> ScanResult:
    """Scan a whole MCAP file held in memory, its messages kept unless ``keep_messages`` is
    False; the options of :func:`scan_source`."""
    options.setdefault("keep_messages", True)
    return scan_source(BytesSource(data), path, **options)


def scan_source(
    source: ByteSource,
    path: str | Path = "<memory>",
    *,
    keep_messages: bool = False,
    resync: bool = False,
    budget: Budget = DEFAULT_BUDGET,
    sink: MessageSink | None = None,
    keep: Callable[[Channel], bool] | None = None,
    hold: int | None = None,
) -> ScanResult:
    """Scan one MCAP file, stopping at the first bad or incomplete record.

    Messages are verified and counted; ``keep_messages`` also holds them in the result, and a
    ``sink`` receives each verified batch instead (the messages of channels ``keep`` selects,
    default all). A caller that holds what it receives gives ``hold``: the scan raises
    :class:`~comgrasp.storage.mcap_records.OverBudget` before the messages passed on would
    exceed it. With ``resync`` a corrupt chunk that the file's own summary indexes is skipped
    (its messages counted as lost from their message indexes) and the scan goes on.
    """
    reader = _Reader(source)
    end = reader.size
    result = ScanResult(path=Path(path), file_size=end)
    tally = Tally(budget)
    emitting = keep_messages or sink is not None
    selected = keep if keep is not None else (lambda _channel: True)
    emitted = 0

    def emit(batch: list[RawMessage]) -> None:
        nonlocal emitted
        emitted += sum(len(m.data) for m in batch)
        if keep_messages:
            result.messages.extend(batch)
        if sink is not None and batch:
            sink(batch)

    def fail(reason: str, at: int, lost: LostData) -> ScanResult:
        result.stop_offset = at
        result.stop_reason = reason
        result.lost = lost
        return result

    if end < len(MAGIC) or reader.pread(0, len(MAGIC)) != MAGIC:
        return fail("not an MCAP file (bad or missing magic)", 0, LostData(bytes_lost=end))
    tail_cache: list[tuple[Footer, bytes] | None] = []

    def tail() -> tuple[Footer, bytes] | None:
        if not tail_cache:
            tail_cache.append(read_tail_summary(source, limit=budget.records_bytes))
        return tail_cache[0]

    pos = len(MAGIC)
    in_summary = False
    pending: ChunkRecords | None = None  # the chunk the next message indexes describe
    summary_indexes: dict[int, ChunkIndex] | None = None
    skipped_chunk = False  # message indexes right after a skipped chunk describe it
    spare_schemas, spare_channels = (
        _verified_summary_records(reader, tail()) if resync else ({}, {})
    )
    first = True
    exact = False  # set once the header says the file is ours (we never pad records)

    def body_of(opcode: int, body_at: int, length: int, name: str) -> bytes:
        limit = budget.record_limit(opcode)
        if length > limit:
            raise ValueError(over_limit(f"{name} record", length, limit))
        return read_exact(reader, body_at, length)

    while True:
        record_at = pos
        reader.note(record_at)
        remaining = end - pos
        if remaining < RECORD_PREFIX_SIZE:
            reason = "file ends mid-record" if remaining else "file ends without footer"
            return fail(f"truncated: {reason}", pos, LostData(bytes_lost=remaining))
        prefix = read_exact(reader, pos, RECORD_PREFIX_SIZE)
        opcode, length = _PREFIX.unpack(prefix)
        body_at = pos + RECORD_PREFIX_SIZE
        try:
            name = Opcode(opcode).name.lower()
        except ValueError:
            name = f"opcode {opcode:#04x}"
        if length > end - body_at:
            lost = LostData(bytes_lost=remaining)
            if opcode == Opcode.CHUNK:
                counts, known = _count_partial_uncompressed(
                    reader, body_at, end, result.channels, budget
                )
                lost = LostData(remaining, counts, 1, known)
            if tail() is not None:
                reason = f"corrupt {name} record: length {length} overruns the file"
                if resync and not in_summary:
                    if summary_indexes is None:
                        summary_indexes = _summary_chunk_indexes(tail())
                    after = [off for off in sorted(summary_indexes) if off > record_at]
                    if after:  # framing lost here; the next indexed chunk is found again
                        result.skipped.append((record_at, reason, LostData(after[0] - record_at)))
                        pos, pending = after[0], None
                        continue
                return fail(reason, record_at, LostData(bytes_lost=remaining))
            return fail(
                f"truncated: {name} record needs {length} bytes, {end - body_at} left",
                record_at,
                lost,
            )
        pos = body_at + length
        try:
            if first:
                if opcode != Opcode.HEADER:
                    msg = f"first record is {name}, not a header"
                    raise ValueError(msg)
                body = body_of(opcode, body_at, length, name)
                header: Header = parse_body(Header.read, body, "header")
                result.profile, result.library = header.profile, header.library
                exact = header.library.startswith("comgrasp")
                first = False
                continue
            if opcode >= _USER_OPCODE_MIN:
                continue  # skipped unread (the data-section CRC reads it in pieces)
            allowed = _SUMMARY_OPCODES if in_summary else _DATA_OPCODES
            if opcode not in allowed:
                where = "summary" if in_summary else "data section"
                msg = f"unexpected {name} record in the {where}"
                raise ValueError(msg)
            if opcode == Opcode.MESSAGE_INDEX and skipped_chunk:
                continue
            if opcode == Opcode.MESSAGE_INDEX:
                body = body_of(opcode, body_at, length, name)
                check_message_index(body, pending, exact=exact)
                continue
            pending = None
            skipped_chunk = False
            if opcode == Opcode.CHUNK:
                if len(result.chunks) >= budget.chunks:
                    msg = f"more than {budget.chunks} chunks, the limit of one file"
                    raise ValueError(msg)
                chunk = read_chunk_header(reader, body_at, length, budget, exact=exact)
                usable = {**spare_channels, **result.channels}
                try:
                    records = read_chunk(
                        reader,
                        chunk,
                        tally,
                        usable,
                        keep=selected if emitting else None,
                        index=True,
                        allowance=None if hold is None else hold - emitted,
                    )
                except OverBudget as err:  # counted with what was passed on before
                    raise OverBudget(emitted + err.size, err.limit + emitted) from None
                for cid in records.counts:  # channels defined in a lost chunk
                    spare = spare_channels.get(cid)
                    if cid not in result.channels and spare is not None:
                        result.channels[spare.id] = spare
                        if spare.schema_id in spare_schemas:
                            result.schemas.setdefault(
                                spare.schema_id, spare_schemas[spare.schema_id]
                            )
                for schema in records.schemas:
                    result._keep_schema(schema, records.schema_bytes[schema.id], tally)
                for channel in records.channels:
                    result._keep_channel(channel, records.channel_bytes[channel.id], tally)
                result._count(records.counts, records.first_log_ns, records.last_log_ns)
                emit(records.kept)
                records.kept = []
                pending = records
                result.chunks.append(
                    ChunkInfo(
                        offset=record_at,
                        record_length=pos - record_at,
                        compression=chunk.compression,
                        message_start_ns=chunk.message_start_time,
                        message_end_ns=chunk.message_end_time,
                        uncompressed_size=chunk.uncompressed_size,
                        message_count=records.message_count,
                    )
                )
            elif opcode == Opcode.SCHEMA:
                body = body_of(opcode, body_at, length, name)
                schema = parse_body(Schema.read, body, "schema", exact=exact)
                if not in_summary:
                    result._keep_schema(schema, len(body), tally)
            elif opcode == Opcode.CHANNEL:
                body = body_of(opcode, body_at, length, name)
                channel = parse_body(Channel.read, body, "channel", exact=exact)
                if not in_summary:
                    result._keep_channel(channel, len(body), tally)
            elif opcode == Opcode.MESSAGE:
                if length < MESSAGE_FIXED_SIZE:
                    msg = f"message record of {length} bytes is shorter than its fixed fields"
                    raise ValueError(msg)
                fixed = read_exact(reader, body_at, MESSAGE_FIXED_SIZE)
                cid, sequence, log_time, publish_time = _MESSAGE_FIXED.unpack(fixed)
                on = result.channels.get(cid)
                if on is None:
                    msg = f"message names unknown channel {cid}"
                    raise ValueError(msg)
                batch = []
                if emitting and selected(on):
                    size = length - MESSAGE_FIXED_SIZE
                    if size > budget.payload_bytes:
                        raise ValueError(over_limit("message", size, budget.payload_bytes))
                    if hold is not None and emitted + size > hold:
                        raise OverBudget(emitted + size, hold)
                    data = read_exact(reader, body_at + MESSAGE_FIXED_SIZE, size)
                    batch.append(RawMessage(cid, sequence, log_time, publish_time, data))
                result._count({cid: 1}, log_time, log_time)
                emit(batch)
            elif opcode == Opcode.ATTACHMENT:
                attachment = parse_attachment(body_of(opcode, body_at, length, name), exact=exact)
                ref = AttachmentRef(
                    offset=record_at,
                    record_length=pos - record_at,
                    name=attachment.name,
                    media_type=attachment.media_type,
                    log_time=attachment.log_time,
                    create_time=attachment.create_time,
                    size=len(attachment.data),
                )
                del attachment  # checked; its data is read again when wanted
                tally.keep_record(64 + len(ref.name) + len(ref.media_type), "attachment entries")
                result.attachments.append(ref)
            elif opcode == Opcode.METADATA:
                body = body_of(opcode, body_at, length, name)
                tally.keep_record(len(body), "metadata records")
                result.metadata.append(parse_body(Metadata.read, body, "metadata", exact=exact))
            elif opcode == Opcode.DATA_END:
                body = body_of(opcode, body_at, length, name)
                data_end: DataEnd = parse_body(DataEnd.read, body, "data end", exact=exact)
                if data_end.data_section_crc != 0:
                    computed = reader.crc_upto(record_at)
                    if computed != data_end.data_section_crc:
                        if not resync:
                            msg = "data section CRC mismatch"
                            raise ValueError(msg)
                        # the records were checked one by one; the summary is read still
                        lost = LostData(0, {}, 0, not result.skipped)
                        result.skipped.append((record_at, "data section CRC mismatch", lost))
                result.data_end_reached = True
                in_summary = True
                reader.restart(pos)
            elif opcode == Opcode.STATISTICS:
                body = body_of(opcode, body_at, length, name)
                result.statistics = parse_body(Statistics.read, body, "statistics", exact=exact)
            elif opcode == Opcode.CHUNK_INDEX:
                body = body_of(opcode, body_at, length, name)
                tally.keep_record(len(body), "chunk indexes")
                result.summary_chunk_indexes.append(
                    parse_body(ChunkIndex.read, body, "chunk index", exact=exact)
                )
            elif opcode in _CHECKED_ONLY:
                read, what = _CHECKED_ONLY[opcode]
                parse_body(read, body_of(opcode, body_at, length, name), what, exact=exact)
            elif opcode == Opcode.FOOTER:
                body = body_of(opcode, body_at, length, name)
                footer: Footer = parse_body(Footer.read, body, "footer", exact=exact)
                if footer.summary_crc != 0:
                    covered = reader.crc_upto(record_at)
                    computed = crc32(body[:16], crc32(prefix, covered))
                    if computed != footer.summary_crc:
                        msg = "summary CRC mismatch"
                        raise ValueError(msg)
                closing = reader.pread(pos, len(MAGIC))
                if closing != MAGIC:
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
                summary_indexes = _summary_chunk_indexes(tail())
            if in_summary:
                return fail(reason, record_at, LostData(end - record_at, {}, 0, True))
            later = [ix for off, ix in sorted(summary_indexes.items()) if off >= record_at]
            bad_index = summary_indexes.get(record_at)
            if resync and bad_index is not None and opcode == Opcode.CHUNK:
                bad_counts = _lost_from_indexes(reader, [bad_index], result.channels)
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
                pos, pending = after[0], None
                continue
            later_counts = _lost_from_indexes(reader, later, result.channels) if later else None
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


__all__ = [
    "AttachmentRef",
    "ChunkInfo",
    "LostData",
    "MessageSink",
    "ScanOptions",
    "ScanResult",
    "read_attachment",
    "read_tail_summary",
    "scan_bytes",
    "scan_source",
]
