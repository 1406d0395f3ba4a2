"""The one MCAP writer: every MCAP byte comgrasp writes (the recorder, doctor's recovery).

:class:`McapWriter` is mcap's ``Writer`` set up as every comgrasp file is written: chunked,
every index, data CRCs on (so a later ``doctor`` sees flips outside chunks too), started with
the profile and library it is given.

With ``large_messages`` (the recorder, uncompressed or lz4), a message of at least
``chunk_size`` bytes is written as its own chunk without copying (lz4: compressed in one
pass straight from the caller's buffer). mcap's ``Writer.add_message`` copies a
message into the chunk buffer, copies the chunk into a record and again into the output
buffer, then takes zlib's CRC32: four passes over a 6.5 MB D415 cloud, more than the disk
write itself (bench/record.py). For such a payload, which the library would close into a
chunk of its own anyway, :func:`_add_large_message` closes the chunk in progress, then hands
the stream the 80-byte chunk-and-message header and the payload itself, and registers the
chunk index, message index and statistics exactly as ``Writer`` does, so the file is the same
standard chunked, indexed, CRC-checked MCAP (CRC32 from :mod:`comgrasp.checksum`). With lz4
the chunk's records are one LZ4 frame, as mcap writes it (``lz4.frame``), compressed from the
header and the payload in turn, never joined.

The writer's state is private (name-mangled) in mcap 1.x; :func:`_supports_large_messages`
checks that it is where this module expects, and the writer falls back to ``add_message``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from typing import IO, Any, Final

import lz4.frame
from mcap.data_stream import RecordBuilder
from mcap.records import ChunkIndex, MessageIndex
from mcap.writer import CompressionType, IndexType, Writer

from comgrasp.checksum import crc32, crc32_combine

_OP_MESSAGE: Final = 0x05
_OP_CHUNK: Final = 0x06
#: opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_HEADER: Final = struct.Struct("<BQHIQQ")
#: opcode, record length, start, end, uncompressed size, CRC, compression "" , records length
_CHUNK_HEADER: Final = struct.Struct("<BQQQQIIQ")
#: the same up to the CRC; then the compression name and the records' length follow
_CHUNK_HEAD: Final = struct.Struct("<BQQQQI")
#: Chunk compression by name ("" is how a file's chunk records name none).
COMPRESSION: Final[Mapping[str, CompressionType]] = {
    "none": CompressionType.NONE,
    "": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}
_STATE: Final = (
    "_Writer__chunk_builder",
    "_Writer__chunk_indices",
    "_Writer__statistics",
    "_Writer__stream",
    "_Writer__record_builder",
    "_Writer__finalize_chunk",
    "_Writer__flush",
)


def _supports_large_messages(writer: Writer) -> bool:
    """True when the installed mcap keeps the writer state this module updates, and the
    writer is set up as this module writes: chunked, every index, no data-section CRC."""
    w: Any = writer
    if not all(hasattr(writer, name) for name in _STATE):
        return False
    return (
        w._Writer__chunk_builder is not None
        and getattr(w, "_Writer__index_types", None) == IndexType.ALL
        and isinstance(getattr(w, "_Writer__enable_data_crcs", None), bool)
        and isinstance(getattr(w, "_Writer__data_section_crc", None), int)
    )


def _add_large_message(
    writer: Writer,
    *,
    channel_id: int,
    log_time: int,
    publish_time: int,
    data: memoryview,
    on_written: Callable[[], None] | None = None,
    compression: str = "",
) -> None:
    """Write one message as a single-message chunk; ``data`` is not copied (``"lz4"``: it
    is compressed straight from the buffer, which is free again when this returns).

    The stream keeps ``data`` by reference until it is written, so it must not change;
    ``on_written`` runs when the stream no longer needs it.
    """
    w: Any = writer
    stats = w._Writer__statistics
    if stats.message_count == 0:
        stats.message_start_time = log_time
    else:
        stats.message_start_time = min(log_time, stats.message_start_time)
    stats.message_end_time = max(log_time, stats.message_end_time)
    stats.channel_message_counts[channel_id] += 1
    stats.message_count += 1

    chunk = w._Writer__chunk_builder
    w._Writer__finalize_chunk()  # earlier messages stay earlier, in their own chunk
    # what it left (schema and channel records of a new topic, no message) opens this chunk
    pending = chunk.end()
    chunk.reset()
    size = data.nbytes
    records_head = pending + _MESSAGE_HEADER.pack(
        _OP_MESSAGE, 2 + 4 + 8 + 8 + size, channel_id, 0, log_time, publish_time
    )
    records_size = len(records_head) + size
    crc = crc32(data, crc32(records_head))
    body: tuple[bytes | memoryview, ...] = (records_head, data)
    if compression == "lz4":
        packer = lz4.frame.LZ4FrameCompressor(content_checksum=False)
        body = (
            packer.begin(records_size) + packer.compress(records_head),
            packer.compress(data),
            packer.flush(),
        )
        if on_written is not None:  # the compressed copy is what the stream keeps
            on_written()
            on_written = None
    stored = sum(len(part) for part in body)
    name = compression.encode()
    chunk_header = (
        _CHUNK_HEAD.pack(
            _OP_CHUNK,
            8 + 8 + 8 + 4 + 4 + len(name) + 8 + stored,
            log_time,
            log_time,
            records_size,
            crc,
        )
        + struct.pack("<I", len(name))
        + name
        + struct.pack("<Q", stored)
    )
    index = RecordBuilder()
    MessageIndex(channel_id=channel_id, records=[(log_time, len(pending))]).write(index)
    index_record: bytes = index.end()  # type: ignore[no-untyped-call]
    w._Writer__flush()
    stream = w._Writer__stream
    chunk_start = stream.tell()
    parts = (chunk_header + body[0], *body[1:], index_record)
    if w._Writer__enable_data_crcs:  # the data-section CRC covers what bypasses the writer too
        data_crc = w._Writer__data_section_crc
        if compression == "" and crc32_combine is not None:
            # the stored records are the ones ``crc`` covers: join that CRC to the header's
            # instead of reading the 6.5 MB payload a second time
            data_crc = crc32_combine(crc32(chunk_header, data_crc), crc, records_size)
            data_crc = crc32(index_record, data_crc)
        else:
            for part in parts:
                data_crc = crc32(part, data_crc)
        w._Writer__data_section_crc = data_crc
    write_parts = getattr(stream, "write_parts", None)
    if write_parts is not None:  # ThreadedFileStream: one writev, no joined copy
        write_parts(parts, on_written)
    else:
        for part in parts:
            stream.write(part)
        if on_written is not None:
            on_written()
    chunk_length = len(chunk_header) + stored
    index_start = chunk_start + chunk_length
    index_length = len(index_record)
    stats.chunk_count += 1
    w._Writer__chunk_indices.append(
        ChunkIndex(
            message_start_time=log_time,
            message_end_time=log_time,
            chunk_start_offset=chunk_start,
            chunk_length=chunk_length,
            message_index_offsets={channel_id: index_start},
            message_index_length=index_length,
            compression=compression,
            compressed_size=stored,
            uncompressed_size=records_size,
        )
    )


class McapWriter:
    """An MCAP file being written: chunked, fully indexed, data CRCs on."""

    def __init__(
        self,
        stream: IO[bytes] | Any,
        *,
        compression: str,
        chunk_size: int,
        profile: str,
        library: str,
        large_messages: bool = False,
    ) -> None:
        if compression not in COMPRESSION:
            msg = f"unknown MCAP compression {compression!r} (one of {sorted(COMPRESSION)})"
            raise ValueError(msg)
        self._writer = Writer(
            stream,
            chunk_size=chunk_size,
            compression=COMPRESSION[compression],
            # covers every byte outside chunks (header, metadata records, message indexes)
            enable_data_crcs=True,
        )
        self._writer.start(profile=profile, library=library)
        # messages that would fill a chunk alone skip mcap's copies (uncompressed or lz4)
        kind = COMPRESSION[compression]
        zero_copy = (
            large_messages
            and kind in (CompressionType.NONE, CompressionType.LZ4)
            and _supports_large_messages(self._writer)
        )
        self._large_at = chunk_size if zero_copy else None
        self._large_compression = "lz4" if kind == CompressionType.LZ4 else ""

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Register a schema; its id."""
        schema_id: int = self._writer.register_schema(name=name, encoding=encoding, data=data)
        return schema_id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str]
    ) -> int:
        """Register a channel; its id."""
        channel_id: int = self._writer.register_channel(
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata),
        )
        return channel_id

    def add_message(
        self,
        channel_id: int,
        log_time: int,
        data: bytes | memoryview,
        publish_time: int,
        sequence: int = 0,
        *,
        on_written: Callable[[], None] | None = None,
    ) -> None:
        """Add one message. ``on_written`` runs once ``data`` is no longer referenced (copied
        into a chunk, or written to the file by the stream)."""
        view = memoryview(data)
        if self._large_at is not None and view.nbytes >= self._large_at and sequence == 0:
            _add_large_message(
                self._writer,
                channel_id=channel_id,
                log_time=log_time,
                publish_time=publish_time,
                data=view,
                on_written=on_written,
                compression=self._large_compression,
            )
            return
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time,
            data=data,  # type: ignore[arg-type]  # any buffer works: it is only written out
            publish_time=publish_time,
            sequence=sequence,
        )
        if on_written is not None:  # the chunk builder holds its own copy
            on_written()

    def add_attachment(
        self, create_time: int, log_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        """Add an attachment record."""
        self._writer.add_attachment(
            create_time=create_time,
            log_time=log_time,
            name=name,
            media_type=media_type,
            data=data,
        )

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add a metadata record."""
        self._writer.add_metadata(name, dict(data))

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the stream."""
        self._writer.flush()  # type: ignore[no-untyped-call]

    def finish(self) -> None:
        """Write the summary section and the footer."""
        self._writer.finish()  # type: ignore[no-untyped-call]


__all__ = ["COMPRESSION", "McapWriter"]
