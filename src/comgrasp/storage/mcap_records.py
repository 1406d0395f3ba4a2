"""MCAP records: the byte layout of each record body, parsed strictly (pure, bytes in).

Every parser checks lengths against the bytes it is given and raises ValueError naming the
record; chunk bodies are decompressed only after their stated size is checked against
:data:`MAX_CHUNK_UNCOMPRESSED`. The indexed reader (:mod:`comgrasp.storage.trial_file`) and
the linear scan (:mod:`comgrasp.storage.mcap_scan`) both read records through these.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from io import BytesIO
from typing import Any, Final

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Message,
    MetadataIndex,
    Schema,
)

from comgrasp.checksum import crc32

MAGIC: Final = b"\x89MCAP0\r\n"
RECORD_PREFIX_SIZE: Final = 9  # opcode byte + uint64 length
FOOTER_RECORD_SIZE: Final = RECORD_PREFIX_SIZE + 8 + 8 + 4
MESSAGE_FIXED_SIZE: Final = 2 + 4 + 8 + 8
#: Largest uncompressed chunk read (one 1280 x 720 cloud of 16-byte points is 15 MB).
MAX_CHUNK_UNCOMPRESSED: Final = 256 * 1024 * 1024
#: Opcodes 0x80-0xFF are user-defined and skipped; any other unknown opcode is corruption.
_CHUNK_OPCODES: Final = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE})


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


def parse_chunk_header(body: bytes, *, exact: bool = False) -> Chunk:
    """A chunk record body; its stated compressed size must fit (be exactly, with ``exact``)."""
    chunk: Chunk = parse_body(Chunk.read, body, "chunk")
    size_at = 8 + 8 + 8 + 4 + 4 + len(chunk.compression.encode())
    (stated,) = struct.unpack_from("<Q", body, size_at)
    end = size_at + 8 + stated
    if stated != len(chunk.data) or end > len(body) or (exact and end != len(body)):
        msg = f"chunk states {stated} compressed bytes, the record holds {len(chunk.data)}"
        raise ValueError(msg)
    return chunk


def parse_message(body: bytes) -> Message:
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
    return parse_chunk_header(body)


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
            message = parse_message(body)
            if message.channel_id not in channel_ids:
                msg = f"message at inner offset {inner} names unknown channel {message.channel_id}"
                raise ValueError(msg)
            messages.append((inner, message))
        elif opcode == Opcode.CHANNEL:
            channel: Channel = parse_body(Channel.read, body, "channel")
            channels.append(channel)
            channel_ids.add(channel.id)
        else:
            schemas.append(parse_body(Schema.read, body, "schema"))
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


def raw_message(message: Message) -> RawMessage:
    return RawMessage(
        channel_id=message.channel_id,
        sequence=message.sequence,
        log_time_ns=message.log_time,
        publish_time_ns=message.publish_time,
        data=message.data,
    )


__all__ = [
    "FOOTER_RECORD_SIZE",
    "MAGIC",
    "MAX_CHUNK_UNCOMPRESSED",
    "MESSAGE_FIXED_SIZE",
    "RECORD_PREFIX_SIZE",
    "ParsedChunk",
    "RawMessage",
    "decompress_chunk",
    "iter_chunk_records",
    "parse_attachment",
    "parse_body",
    "parse_chunk",
    "parse_chunk_header",
    "parse_chunk_record",
    "parse_message",
    "parse_metadata_body",
    "parse_metadata_index",
    "raw_message",
]
