"""MCAP records: the byte layout of each record body, parsed strictly, and read in bounded pieces.

Every parser checks lengths against the bytes it is given and raises ValueError naming the
record. What one file's reading may hold is a :class:`Budget`: a length a file claims is
checked against the file's size and the budget before anything is allocated, and a chunk is
never held whole: :func:`read_chunk` streams it through its decompressor in pieces, its CRC
and size checked as the bytes come, and keeps only the messages asked for (one copy each).
The indexed reader (:mod:`comgrasp.storage.trial_file`) and the linear scan
(:mod:`comgrasp.storage.mcap_scan`) both read records through these.
"""

from __future__ import annotations

import struct
from array import array
from bisect import bisect_left
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from io import BytesIO
from typing import Any, Final, Protocol

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    MetadataIndex,
    Schema,
)

from comgrasp.checksum import crc32

MAGIC: Final = b"\x89MCAP0\r\n"
RECORD_PREFIX_SIZE: Final = 9  # opcode byte + uint64 length
FOOTER_RECORD_SIZE: Final = RECORD_PREFIX_SIZE + 8 + 8 + 4
MESSAGE_FIXED_SIZE: Final = 2 + 4 + 8 + 8
#: Opcodes 0x80-0xFF are user-defined and skipped; any other unknown opcode is corruption.
_CHUNK_OPCODES: Final = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE})
_PREFIX: Final = struct.Struct("<BQ")
_MESSAGE_FIXED: Final = struct.Struct("<HIQQ")
#: start, end, uncompressed size, uncompressed CRC, length of the compression name
_CHUNK_FIXED: Final = struct.Struct("<QQQII")
_MAX_COMPRESSION_NAME: Final = 16
#: Chunk compressions read ("" is none).
CHUNK_COMPRESSIONS: Final = ("", "lz4", "zstd")

# --------------------------------------------------------------------------------------------
# What reading one file may hold

#: Largest payload held at once (a message, schema or attachment; a chunk's uncompressed
#: size), and the most payload kept for one file: one 1280 x 720 cloud of 16-byte points is
#: 15 MB, a recorder chunk 4 MiB.
MAX_PAYLOAD_BYTES: Final = 64 * 1024 * 1024
#: Largest record parsed into maps and lists (metadata, channels, indexes), which take several
#: times their bytes in memory; a trial record is a few kB.
MAX_RECORD_BYTES: Final = 1024 * 1024
#: Most bytes of parsed records kept for one file, its summary section included (a trial
#: file's come to some 20 kB).
MAX_RECORDS_BYTES: Final = 4 * 1024 * 1024
#: Most bytes inflated from one file's compressed chunks in one pass: what a bomb may cost.
MAX_INFLATED_BYTES: Final = 4 * 1024**3
#: Most chunks in one file (a 1 GB trial file of 4 MiB chunks has 256).
MAX_CHUNKS: Final = 100_000
#: Bytes read from a file, or inflated, in one go while streaming.
PIECE_BYTES: Final = 1024 * 1024
#: Records whose bodies are payload (bytes kept as they are, or checked as they stream).
_PAYLOAD_OPCODES: Final = frozenset(
    {Opcode.MESSAGE, Opcode.SCHEMA, Opcode.ATTACHMENT, Opcode.MESSAGE_INDEX}
)


@dataclass(frozen=True, slots=True)
class Budget:
    """What reading one file may hold and inflate: the defaults, or lower ones (tests).

    Memory stays bounded whatever the bytes claim: a chunk or record larger than its limit is
    refused before it is read, and a decompressor is stopped at the size its chunk states.
    """

    payload_bytes: int = MAX_PAYLOAD_BYTES
    record_bytes: int = MAX_RECORD_BYTES
    records_bytes: int = MAX_RECORDS_BYTES
    inflated_bytes: int = MAX_INFLATED_BYTES
    chunks: int = MAX_CHUNKS

    def record_limit(self, opcode: int) -> int:
        """Largest body a record of this opcode may have: payload, else a parsed record's."""
        return self.payload_bytes if opcode in _PAYLOAD_OPCODES else self.record_bytes


DEFAULT_BUDGET: Final = Budget()


def over_limit(what: str, size: int, limit: int) -> str:
    """The one wording of a refused size, so every reader says it alike."""
    return f"{what} of {size} bytes is over the {limit}-byte limit"


class OverBudget(Exception):
    """More messages asked for at once than the budget holds.

    Not a ValueError, which a scan takes for damage: it stops the read, and the reader turns
    it into one line naming the file.
    """

    def __init__(self, size: int, limit: int) -> None:
        self.size = size
        self.limit = limit
        super().__init__(over_limit("messages held at once", size, limit))


class Tally:
    """What one file's reading has inflated and kept so far, checked against its budget."""

    __slots__ = ("budget", "inflated", "payload", "records")

    def __init__(self, budget: Budget = DEFAULT_BUDGET) -> None:
        self.budget = budget
        self.inflated = 0
        self.payload = 0
        self.records = 0

    def inflate(self, n: int) -> None:
        """Count what a compressed chunk states it inflates to; ValueError past the limit."""
        self.inflated += n
        if self.inflated > self.budget.inflated_bytes:
            what = "the file's compressed chunks, inflated,"
            raise ValueError(over_limit(what, self.inflated, self.budget.inflated_bytes))

    def keep_payload(self, n: int, what: str) -> None:
        """Count payload kept for the file (attachments, schemas); ValueError past the limit."""
        self.payload += n
        if self.payload > self.budget.payload_bytes:
            raise ValueError(over_limit(f"{what} kept", self.payload, self.budget.payload_bytes))

    def keep_record(self, n: int, what: str) -> None:
        """Count parsed records kept for the file; ValueError past the limit."""
        self.records += n
        if self.records > self.budget.records_bytes:
            raise ValueError(over_limit(f"{what} kept", self.records, self.budget.records_bytes))


class ByteSource(Protocol):
    """A file's bytes read at an offset, in pieces the caller bounds (a file, or memory)."""

    @property
    def size(self) -> int:
        """Bytes in the source."""
        ...

    def pread(self, offset: int, length: int) -> bytes:
        """Up to ``length`` bytes at ``offset`` (fewer only at the end)."""
        ...


class BytesSource:
    """Bytes already in memory, read as a :class:`ByteSource`."""

    def __init__(self, data: bytes | bytearray | memoryview) -> None:
        self._view = memoryview(data)
        self._size = len(self._view)

    @property
    def size(self) -> int:
        """Bytes held."""
        return self._size

    def pread(self, offset: int, length: int) -> bytes:
        """A copy of the bytes at ``offset`` (fewer at the end)."""
        return bytes(self._view[offset : offset + length])


def read_exact(source: ByteSource, offset: int, length: int) -> bytes:
    """Exactly ``length`` bytes at ``offset``; ValueError when the file ends first (it may
    have shrunk since its size was read)."""
    data = source.pread(offset, length)
    if len(data) != length:
        msg = f"file ends {length - len(data)} bytes short of a record at offset {offset}"
        raise ValueError(msg)
    return data


@dataclass(frozen=True, slots=True)
class RawMessage:
    """One message as stored: channel id, sequence, log and publish time (ns), CDR bytes."""

    channel_id: int
    sequence: int
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def parse_body(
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


def parse_attachment(body: bytes, *, exact: bool = False) -> Attachment:
    """An attachment record body, its CRC (over the fields before it) checked when set."""
    attachment: Attachment = parse_body(Attachment.read, body, "attachment", exact=exact)
    crc_at = 8 + 8 + 4 + len(attachment.name.encode()) + 4
    crc_at += len(attachment.media_type.encode()) + 8 + len(attachment.data)
    (stored,) = struct.unpack_from("<I", body, crc_at)
    if stored != 0:
        computed = crc32(body[:crc_at])
        if computed != stored:
            msg = f"attachment CRC mismatch (stored {stored:#010x}, computed {computed:#010x})"
            raise ValueError(msg)
    return attachment


# --------------------------------------------------------------------------------------------
# Chunks, streamed


@dataclass(frozen=True, slots=True)
class ChunkHeader:
    """A chunk record's fields before its data, and where its stored data lies in the file."""

    message_start_time: int
    message_end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    compressed_size: int
    data_at: int


def read_chunk_header(
    source: ByteSource, body_at: int, body_length: int, budget: Budget, *, exact: bool = False
) -> ChunkHeader:
    """A chunk's header, read without its data; its stated sizes checked against the record
    (exactly, with ``exact``) and its uncompressed size against the budget."""
    room = body_length - _CHUNK_FIXED.size - 8
    if room < 0:
        msg = "malformed chunk record: fields overrun the record"
        raise ValueError(msg)
    fixed = read_exact(source, body_at, _CHUNK_FIXED.size)
    start, end, size, crc, name_length = _CHUNK_FIXED.unpack(fixed)
    if name_length > room:
        msg = "malformed chunk record: compression name overruns the record"
        raise ValueError(msg)
    if name_length > _MAX_COMPRESSION_NAME:
        msg = f"unknown chunk compression (a {name_length}-byte name)"
        raise ValueError(msg)
    rest = read_exact(source, body_at + _CHUNK_FIXED.size, name_length + 8)
    try:
        compression = rest[:name_length].decode("utf-8")
    except UnicodeDecodeError:
        msg = "malformed chunk record (UnicodeDecodeError)"
        raise ValueError(msg) from None
    (stated,) = struct.unpack_from("<Q", rest, name_length)
    room -= name_length
    if stated > room or (exact and stated != room):
        msg = f"chunk states {stated} compressed bytes, the record holds {room}"
        raise ValueError(msg)
    if compression not in CHUNK_COMPRESSIONS:
        msg = f"unknown chunk compression {compression!r}"
        raise ValueError(msg)
    if size > budget.payload_bytes:
        msg = f"chunk states {size} uncompressed bytes, over the {budget.payload_bytes}-byte limit"
        raise ValueError(msg)
    if compression == "" and stated != size:
        msg = f"chunk uncompressed size {stated} differs from the stored {size}"
        raise ValueError(msg)
    data_at = body_at + body_length - room
    return ChunkHeader(start, end, size, crc, compression, stated, data_at)


class _Stored:
    """A chunk's stored bytes, read in pieces from the file (a decompressor's input)."""

    def __init__(self, source: ByteSource, at: int, size: int) -> None:
        self._source = source
        self.pos = at
        self.end = at + size

    def read(self, n: int = -1) -> bytes:
        """Up to ``n`` bytes (``-1``: all that is left, for callers that insist)."""
        n = self.end - self.pos if n < 0 else min(n, self.end - self.pos)
        data = read_exact(self._source, self.pos, n)
        self.pos += n
        return data


def _window_limit(budget: Budget) -> int:
    """Largest zstd window accepted: a chunk never needs more than its size, so a frame asking
    for more is refused before the decompressor allocates it."""
    return max(1 << 23, 1 << max(0, budget.payload_bytes - 1).bit_length())


class _Decoder(Protocol):
    """A chunk's decompressor, read in pieces: ``read(n)`` gives at most ``n`` bytes."""

    def read(self, n: int) -> bytes:
        """Up to ``n`` more bytes (empty at the end)."""
        ...

    def ended(self) -> bool:
        """True when the compressed data ended where it should (a whole frame)."""
        ...


class _ZstdDecoder:
    """A zstd frame inflated in pieces; its window limited by the budget."""

    def __init__(self, source: ByteSource, header: ChunkHeader, budget: Budget) -> None:
        import zstandard

        self._error = zstandard.ZstdError
        head = source.pread(header.data_at, min(18, header.compressed_size))
        try:
            declared = zstandard.frame_content_size(head)
            decompressor = zstandard.ZstdDecompressor(max_window_size=_window_limit(budget))
        except zstandard.ZstdError as err:
            msg = f"zstd chunk does not decompress ({err})"
            raise ValueError(msg) from None
        if declared > header.uncompressed_size:  # -1: not declared
            msg = f"zstd frame declares {declared} bytes, the chunk {header.uncompressed_size}"
            raise ValueError(msg)
        stored = _Stored(source, header.data_at, header.compressed_size)
        self._stream = decompressor.stream_reader(
            stored, read_size=PIECE_BYTES, read_across_frames=False
        )

    def read(self, n: int) -> bytes:
        """Up to ``n`` more bytes."""
        try:
            out: bytes = self._stream.read(n)
        except self._error as err:
            msg = f"zstd chunk does not decompress ({err})"
            raise ValueError(msg) from None
        return out

    def ended(self) -> bool:
        """zstd's reader stops at the frame's end."""
        return True


class _Lz4Decoder:
    """An lz4 frame inflated in pieces (lz4 blocks are at most 4 MiB)."""

    def __init__(self, source: ByteSource, header: ChunkHeader) -> None:
        import lz4.frame

        head = source.pread(header.data_at, min(19, header.compressed_size))
        try:
            declared = int(lz4.frame.get_frame_info(head)["content_size"])
        except Exception as err:  # lz4 raises RuntimeError (and others) on bad frames
            msg = f"lz4 chunk does not decompress ({err})"
            raise ValueError(msg) from None
        if declared > header.uncompressed_size:  # 0: not declared
            msg = f"lz4 frame declares {declared} bytes, the chunk {header.uncompressed_size}"
            raise ValueError(msg)
        self._stored = _Stored(source, header.data_at, header.compressed_size)
        self._inflater = lz4.frame.LZ4FrameDecompressor()

    def read(self, n: int) -> bytes:
        """Up to ``n`` more bytes: input fed a piece at a time, output capped at ``n``."""
        inflater = self._inflater
        parts: list[bytes] = []
        got = 0
        try:
            while got < n and not inflater.eof:
                piece = self._stored.read(PIECE_BYTES) if inflater.needs_input else b""
                if inflater.needs_input and not piece:
                    break  # the stored bytes end mid-frame: the size check says so
                out = inflater.decompress(piece, max_length=n - got)
                if out:
                    parts.append(out)
                    got += len(out)
                elif not piece:
                    break
        except Exception as err:  # lz4 raises RuntimeError on bad frames
            msg = f"lz4 chunk does not decompress ({err})"
            raise ValueError(msg) from None
        return parts[0] if len(parts) == 1 else b"".join(parts)

    def ended(self) -> bool:
        """True once the frame's end mark was read."""
        return bool(self._inflater.eof)


class ChunkStream:
    """The uncompressed bytes of one chunk, read in order and in bounded pieces.

    Every byte goes through the CRC as it is read; no decompressor may produce more than the
    chunk states (it is stopped there), and the chunk's bytes are never held whole.
    """

    def __init__(self, source: ByteSource, header: ChunkHeader, tally: Tally) -> None:
        self.header = header
        self._stored: _Stored | None = None
        self._decoder: _Decoder | None = None
        self._decode: Callable[[int], bytes]
        if header.compression == "":
            self._stored = _Stored(source, header.data_at, header.compressed_size)
            self._decode = self._stored.read
        else:
            tally.inflate(header.uncompressed_size)
            if header.compression == "zstd":
                self._decoder = _ZstdDecoder(source, header, tally.budget)
            else:
                self._decoder = _Lz4Decoder(source, header)
            self._decode = self._decoder.read
        self._buf = b""
        self._at = 0
        self._pulled = 0  # bytes taken from the decompressor (or the file)
        self.crc = 0

    def _pull(self, n: int) -> bytes:
        """Exactly ``n`` more bytes from the decompressor; ValueError if it ends first."""
        parts: list[bytes] = []
        got = 0
        while got < n:
            piece = self._decode(n - got)
            if not piece:
                size = self.header.uncompressed_size
                msg = f"chunk uncompressed size {self._pulled + got} differs from the stored {size}"
                raise ValueError(msg)
            parts.append(piece)
            got += len(piece)
        self._pulled += n
        return parts[0] if len(parts) == 1 else b"".join(parts)

    def read(self, n: int) -> bytes:
        """The next ``n`` bytes of the chunk (the caller keeps ``n`` within what is left)."""
        avail = len(self._buf) - self._at
        if n <= avail:
            out = self._buf[self._at : self._at + n]
            self._at += n
        elif n >= PIECE_BYTES and self._stored is not None:
            # stored data: step back over the buffered bytes and read it in one piece, one copy
            self._stored.pos -= avail
            self._pulled -= avail
            self._buf, self._at = b"", 0
            out = self._pull(n)
        elif n >= PIECE_BYTES:
            # inflated in pieces into one buffer of n bytes, which becomes the result: one copy
            whole = BytesIO()
            whole.seek(n - 1)
            whole.write(b"\0")
            whole.seek(0)
            whole.write(memoryview(self._buf)[self._at :])
            self._buf, self._at = b"", 0
            left = n - avail
            while left:
                piece = self._pull(min(left, PIECE_BYTES))
                whole.write(piece)
                left -= len(piece)
            out = whole.getvalue()  # the buffer itself (CPython hands it over uncopied)
        else:
            left = self.header.uncompressed_size - self._pulled
            self._buf = self._buf[self._at :] + self._pull(min(left, max(n - avail, PIECE_BYTES)))
            self._at = n
            out = self._buf[:n]
        self.crc = crc32(out, self.crc)
        return out

    def skip(self, n: int) -> None:
        """Pass over ``n`` bytes (through the CRC, never held whole)."""
        while n > 0:
            step = min(n, PIECE_BYTES)
            self.read(step)
            n -= step

    def finish(self) -> None:
        """After the last byte: nothing more may come out, and the CRC must hold."""
        header = self.header
        if self._pulled != header.uncompressed_size or self._at != len(self._buf):
            msg = "chunk records end before the chunk"  # the framing walk never leaves any
            raise ValueError(msg)
        if self._decoder is not None:
            if self._decode(1):
                size = header.uncompressed_size
                msg = f"{header.compression} chunk inflates past its stated {size} bytes"
                raise ValueError(msg)
            if not self._decoder.ended():
                msg = f"{header.compression} chunk ends mid-frame"
                raise ValueError(msg)
        if header.uncompressed_crc != 0 and self.crc != header.uncompressed_crc:
            msg = (
                f"chunk CRC mismatch (stored {header.uncompressed_crc:#010x}, "
                f"computed {self.crc:#010x})"
            )
            raise ValueError(msg)


@dataclass
class ChunkRecords:
    """The records of one verified chunk: schemas, channels, the messages kept, and where
    every message lies (inner offset, channel, log time: what its message indexes name)."""

    schemas: list[Schema] = field(default_factory=list)
    channels: list[Channel] = field(default_factory=list)
    kept: list[RawMessage] = field(default_factory=list)
    #: Messages per channel id, in order of first appearance.
    counts: dict[int, int] = field(default_factory=dict)
    message_count: int = 0
    #: Body bytes of each channel and schema record by id (what keeping one costs).
    channel_bytes: dict[int, int] = field(default_factory=dict)
    schema_bytes: dict[int, int] = field(default_factory=dict)
    first_log_ns: int | None = None
    last_log_ns: int | None = None
    offsets: array[int] = field(default_factory=lambda: array("Q"))
    channel_ids: array[int] = field(default_factory=lambda: array("H"))
    log_times: array[int] = field(default_factory=lambda: array("Q"))


def read_chunk(
    source: ByteSource,
    header: ChunkHeader,
    tally: Tally,
    known: Mapping[int, Channel],
    *,
    keep: Callable[[Channel], bool] | None = None,
    index: bool = False,
    allowance: int | None = None,
) -> ChunkRecords:
    """Stream one chunk and verify it: framing, channel ids, time range, size and CRC.

    Only the messages of channels ``keep`` selects are held (each copied once); the rest are
    checked and dropped as they pass. Nothing is returned before the whole chunk passed, so
    no byte of a message reaches a caller unchecked. With ``index``, every message's place is
    listed too (compactly) for checking the message indexes that follow. Raises ValueError,
    or :class:`OverBudget` before the kept messages' data would pass ``allowance`` bytes.
    """
    stream = ChunkStream(source, header, tally)
    budget = tally.budget
    out = ChunkRecords()
    here: dict[int, Channel] = {}
    size = header.uncompressed_size
    pos = kept = parsed = 0
    first = last = None
    while pos < size:
        if size - pos < RECORD_PREFIX_SIZE:
            msg = f"chunk record at inner offset {pos} cut off"
            raise ValueError(msg)
        opcode, length = _PREFIX.unpack(stream.read(RECORD_PREFIX_SIZE))
        if length > size - pos - RECORD_PREFIX_SIZE:
            msg = f"chunk record at inner offset {pos} overruns the chunk"
            raise ValueError(msg)
        if opcode not in _CHUNK_OPCODES:
            msg = f"unexpected opcode {opcode:#04x} inside a chunk at inner offset {pos}"
            raise ValueError(msg)
        if opcode == Opcode.MESSAGE:
            if length < MESSAGE_FIXED_SIZE:
                msg = f"message record of {length} bytes is shorter than its fixed fields"
                raise ValueError(msg)
            cid, sequence, log_time, publish_time = _MESSAGE_FIXED.unpack(
                stream.read(MESSAGE_FIXED_SIZE)
            )
            channel = here.get(cid) or known.get(cid)
            if channel is None:
                msg = f"message at inner offset {pos} names unknown channel {cid}"
                raise ValueError(msg)
            if keep is not None and keep(channel):
                kept += length - MESSAGE_FIXED_SIZE
                if allowance is not None and kept > allowance:
                    raise OverBudget(kept, allowance)
                data = stream.read(length - MESSAGE_FIXED_SIZE)
                out.kept.append(RawMessage(cid, sequence, log_time, publish_time, data))
            else:
                stream.skip(length - MESSAGE_FIXED_SIZE)
            out.counts[cid] = out.counts.get(cid, 0) + 1
            first = log_time if first is None or log_time < first else first
            last = log_time if last is None or log_time > last else last
            if index:
                out.offsets.append(pos)
                out.channel_ids.append(cid)
                out.log_times.append(log_time)
        else:
            limit = budget.record_limit(opcode)
            name = "channel" if opcode == Opcode.CHANNEL else "schema"
            if length > limit:
                raise ValueError(over_limit(f"{name} record", length, limit))
            if opcode == Opcode.CHANNEL:  # parsed maps, held until the chunk has passed
                parsed += length
                if parsed > budget.records_bytes:
                    what = "channel records of one chunk"
                    raise ValueError(over_limit(what, parsed, budget.records_bytes))
            body = stream.read(length)
            if opcode == Opcode.CHANNEL:
                channel = parse_body(Channel.read, body, "channel")
                out.channels.append(channel)
                out.channel_bytes[channel.id] = length
                here[channel.id] = channel
            else:
                schema = parse_body(Schema.read, body, "schema")
                out.schemas.append(schema)
                out.schema_bytes[schema.id] = length
        pos += RECORD_PREFIX_SIZE + length
    stream.finish()
    out.message_count = sum(out.counts.values())
    span = (header.message_start_time, header.message_end_time)
    if first is not None and last is not None and (first, last) != span:
        msg = (
            f"chunk time range [{span[0]}, {span[1]}] differs from its messages' [{first}, {last}]"
        )
        raise ValueError(msg)
    out.first_log_ns, out.last_log_ns = first, last
    return out


def check_message_index(body: bytes, chunk: ChunkRecords | None, *, exact: bool = False) -> None:
    """A message index record must name only messages of the chunk before it (channel, log
    time and inner offset), checked as its entries stream by; ValueError otherwise."""
    if len(body) < 6:
        msg = "malformed message index record (EndOfFile)"
        raise ValueError(msg)
    channel_id, records_length = struct.unpack_from("<HI", body, 0)
    end = 6 + records_length
    if records_length % 16 or end > len(body) or (exact and end != len(body)):
        msg = f"malformed message index record: fields take {end} of {len(body)} bytes"
        raise ValueError(msg)
    offsets = chunk.offsets if chunk is not None else array("Q")
    for log_time, inner in struct.iter_unpack("<QQ", memoryview(body)[6:end]):
        at = bisect_left(offsets, inner)
        if (
            chunk is None
            or at == len(offsets)
            or offsets[at] != inner
            or chunk.channel_ids[at] != channel_id
            or chunk.log_times[at] != log_time
        ):
            msg = "message index names no such message in the preceding chunk"
            raise ValueError(msg)


def message_index_count(head: bytes, length: int) -> int | None:
    """Entries of a message index record from its first 6 body bytes, or None if malformed."""
    if len(head) < 6 or length < 6:
        return None
    _, records_length = struct.unpack_from("<HI", head, 0)
    if records_length % 16 or 6 + records_length > length:
        return None
    return int(records_length) // 16


__all__ = [
    "CHUNK_COMPRESSIONS",
    "DEFAULT_BUDGET",
    "FOOTER_RECORD_SIZE",
    "MAGIC",
    "MAX_CHUNKS",
    "MAX_INFLATED_BYTES",
    "MAX_PAYLOAD_BYTES",
    "MAX_RECORDS_BYTES",
    "MAX_RECORD_BYTES",
    "MESSAGE_FIXED_SIZE",
    "PIECE_BYTES",
    "RECORD_PREFIX_SIZE",
    "Budget",
    "ByteSource",
    "BytesSource",
    "ChunkHeader",
    "ChunkRecords",
    "ChunkStream",
    "OverBudget",
    "RawMessage",
    "Tally",
    "check_message_index",
    "message_index_count",
    "over_limit",
    "parse_attachment",
    "parse_body",
    "parse_metadata_body",
    "parse_metadata_index",
    "read_chunk",
    "read_chunk_header",
    "read_exact",
]
