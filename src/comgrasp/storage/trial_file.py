"""Reading one trial file: through its MCAP summary when it has one, else salvaged by a scan.

Opening reads only the footer, the summary section and the metadata indexes (one read from
the end of the file). Messages are read through the chunk indexes on demand, every chunk's
CRC and header checked against its index, a chunk at a time and in log-time order. A file
whose index is unusable (truncated, no summary, a CRC mismatch) is read by a linear scan
(:mod:`comgrasp.storage.mcap_scan`) and what was lost is listed in ``problems``; its
messages are read by scanning it again, not held. What one file's reading may hold is its
:class:`~comgrasp.storage.mcap_records.Budget`: every claimed length is checked against the
file and the budget before it is read. This is the storage layer's reader, as rosbags'
storage plugins are to its ``Reader``: it knows MCAP, not trials tables.
"""

from __future__ import annotations

import heapq
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from functools import cached_property
from pathlib import Path
from typing import Any, Final, Unpack

from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    MetadataIndex,
    Schema,
    Statistics,
)

from comgrasp import wellknown as wk
from comgrasp.checksum import crc_problem
from comgrasp.errors import DamagedFileError
from comgrasp.msgs import typestore
from comgrasp.storage import mcap_records
from comgrasp.storage.layout import is_partial
from comgrasp.storage.mcap_records import (
    DEFAULT_BUDGET,
    FOOTER_RECORD_SIZE,
    MAGIC,
    RECORD_PREFIX_SIZE,
    Budget,
    OverBudget,
    RawMessage,
    Tally,
    over_limit,
    read_exact,
)
from comgrasp.storage.mcap_scan import ScanOptions, ScanResult, read_attachment, scan_source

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


class FileSource:
    """A file read by offset in pieces the caller bounds (never whole)."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_RDONLY)
        try:
            self._size = os.fstat(self._fd).st_size
        except OSError:
            os.close(self._fd)
            raise

    @property
    def size(self) -> int:
        """Bytes in the file when it was opened."""
        return self._size

    def pread(self, offset: int, length: int) -> bytes:
        """Up to ``length`` bytes at ``offset`` (fewer at the end of the file)."""
        return os.pread(self._fd, length, offset)

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> FileSource:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def open_source(path: Path) -> FileSource:
    """The file as a :class:`FileSource`; SessionError naming it when it cannot be read."""
    try:
        return FileSource(path)
    except OSError as err:
        raise DamagedFileError(f"cannot read file: {err.strerror}", path=path) from None


def scan_file(path: str | Path, **options: Unpack[ScanOptions]) -> ScanResult:
    """Linear scan of one MCAP file, read in bounded pieces, stopping at the first bad or
    incomplete record.

    Messages are verified and counted, not held: ``sink`` receives each verified chunk's
    messages (those of the channels ``keep`` selects), and ``keep_messages`` holds them all
    in the result (small files and tests only: it is bounded by nothing but the file);
    ``hold`` bounds what is passed on (:func:`~comgrasp.storage.mcap_scan.scan_source`). With
    ``resync`` a corrupt chunk that the file's own summary indexes is skipped (its messages
    counted as lost from their message indexes) and the scan goes on after it.
    """
    file_path = Path(path)
    with open_source(file_path) as source:
        try:
            return scan_source(source, file_path, **options)
        except OSError as err:
            raise DamagedFileError(f"cannot read file: {err.strerror}", path=file_path) from None


class TrialFile:
    """One MCAP trial file, opened through its summary or, failing that, salvaged by a scan."""

    #: Bytes read from the end of a file in one go: trial record, summary and footer.
    TAIL_READ_BYTES: Final = 32 * 1024
    #: Bytes read at once for a small indexed record elsewhere (and the records after it).
    WINDOW_READ_BYTES: Final = 32 * 1024
    #: Largest summary section kept from opening (a larger one is read again when used).
    SUMMARY_KEEP_BYTES: Final = 64 * 1024

    def __init__(
        self, path: Path, *, trial: int | None = None, budget: Budget = DEFAULT_BUDGET
    ) -> None:
        self.path = path
        self.trial = trial
        self.budget = budget
        self.problems: list[str] = []
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._statistics: Statistics | None = None
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self._summary_bytes = b""
        self._summary_span: tuple[int, int, int, bytes] = (0, 0, 0, b"")
        self._summary_parsed = True
        self._tail = b""
        self._tail_start = 0
        self._window: tuple[int, bytes] = (0, b"")
        self.scan: ScanResult | None = None
        self.partial = is_partial(path.name)
        self.size_bytes = 0
        try:
            reason = self._open_indexed()
        except OSError as err:
            raise DamagedFileError(f"cannot read file: {err.strerror}", path=path) from None
        if reason is not None:
            self._salvage(reason)

    # -- opening --------------------------------------------------------------------------

    def _check_extent(self, offset: int, length: int, size: int | None = None) -> None:
        """An index entry claiming more than the file holds is refused before any read."""
        size = self.size_bytes if size is None else size
        if offset < 0 or length < 0 or offset + length > size:
            raise DamagedFileError(
                f"index entry of {length} bytes at offset {offset} overruns the file "
                f"({size} bytes)",
                path=self.path,
                trial=self.trial,
                offset=offset,
            )

    def _read(self, offset: int, length: int) -> bytes:
        """Bytes of an indexed record: from the tail read at opening, or from a small window
        read once for neighbouring records (the session records lie side by side)."""
        self._check_extent(offset, length)
        for start, data in ((self._tail_start, self._tail), self._window):
            if start <= offset and offset + length <= start + len(data):
                return data[offset - start : offset - start + length]
        size = max(length, min(self.WINDOW_READ_BYTES, self.size_bytes - offset))
        with self.path.open("rb") as f:
            f.seek(offset)
            data = f.read(size)
        if size == length:
            return data
        self._window = (offset, data)  # small: kept for the next record
        return data[:length]

    def _open_indexed(self) -> str | None:
        """Read footer and summary in one read; None on success, else why the index is unusable."""
        magic = MAGIC
        tail_size = FOOTER_RECORD_SIZE + len(magic)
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
        if footer_at - summary_start > self.budget.records_bytes:
            return over_limit(
                "summary section", footer_at - summary_start, self.budget.records_bytes
            )
        summary = self._read(summary_start, footer_at - summary_start)
        if summary_crc != 0:
            computed = zlib.crc32(tail[: RECORD_PREFIX_SIZE + 16], zlib.crc32(summary))
            if computed != summary_crc:
                return "summary CRC mismatch"
        # kept when small (a trial file's is a few kB), else read again, CRC and all, when used
        self._summary_span = (
            summary_start,
            len(summary),
            summary_crc,
            tail[: RECORD_PREFIX_SIZE + 16],
        )
        self._summary_bytes = summary if len(summary) <= self.SUMMARY_KEEP_BYTES else b""
        self._summary_parsed = False
        try:
            groups = _summary_groups(summary, summary_start, offsets_start)
            has_chunk_index = False
            has_statistics = False
            message_count = 0
            if groups is None:  # no summary offsets: walk every summary record
                for opcode, body in _iter_summary(summary):
                    if opcode == _OP_METADATA_INDEX:
                        self.metadata_indexes.append(mcap_records.parse_metadata_index(bytes(body)))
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
                    self.metadata_indexes.append(mcap_records.parse_metadata_index(bytes(body)))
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
        self._keep_tail_records()
        return None

    def _keep_tail_records(self) -> None:
        """Keep of the tail only the metadata records it holds (the trial record): an open
        file costs its records, not the whole read."""
        start, end = self._tail_start, self._tail_start + len(self._tail)
        held = [(ix.offset, ix.offset + ix.length) for ix in self.metadata_indexes]
        held = [(a, b) for a, b in held if start <= a and b <= end]
        if not held:
            self._tail, self._tail_start = b"", 0
            return
        lo, hi = min(a for a, _ in held), max(b for _, b in held)
        self._tail = self._tail[lo - start : hi - start]
        self._tail_start = lo

    def _summary_section(self) -> bytes:
        """The summary section: kept from opening, or read again and its CRC checked again."""
        if self._summary_bytes:
            return self._summary_bytes
        start, length, crc, footer_fields = self._summary_span
        summary = self._read(start, length)
        if crc != 0 and zlib.crc32(footer_fields, zlib.crc32(summary)) != crc:
            msg = "summary CRC mismatch (the file changed since it was opened)"
            raise ValueError(msg)
        return summary

    def _parse_summary(self) -> None:
        """Parse the summary records other than metadata indexes (on first use)."""
        if self._summary_parsed:
            return
        self._summary_parsed = True
        parse = mcap_records.parse_body
        for opcode, view in _iter_summary(self._summary_section()):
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
            raise DamagedFileError(f"unreadable summary ({err})", path=self.path) from None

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
        scan = scan_file(self.path, budget=self.budget)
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
                        raise DamagedFileError(
                            f"metadata record {name}: {problem}", path=self.path, trial=self.trial
                        )
                    return dict(record.metadata)
            return None
        for index in self.metadata_indexes:
            if index.name == name:
                body = self._read_indexed(index.offset, index.length, Opcode.METADATA)
                try:
                    entries = mcap_records.parse_metadata_body(body)[1]
                except ValueError as err:
                    raise DamagedFileError(str(err), path=self.path, offset=index.offset) from None
                problem = crc_problem(entries)
                if problem is not None:
                    raise DamagedFileError(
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
        """Attachments by name (together no more than the budget's payload)."""
        out: dict[str, Attachment] = {}
        tally = Tally(self.budget)
        if self.scan is not None:  # salvaged: read again where the scan found them
            with open_source(self.path) as source:
                for ref in self.scan.attachments:
                    try:
                        tally.keep_payload(ref.size, "attachments")
                        out[ref.name] = read_attachment(source, ref)
                    except ValueError as err:
                        raise DamagedFileError(
                            str(err), path=self.path, offset=ref.offset
                        ) from None
            return out
        for index in self.attachment_indexes:
            body = self._read_indexed(index.offset, index.length, Opcode.ATTACHMENT)
            try:
                att = mcap_records.parse_attachment(body)
                tally.keep_payload(len(att.data), "attachments")
            except ValueError as err:
                raise DamagedFileError(str(err), path=self.path, offset=index.offset) from None
            out[att.name] = att
        return out

    def _read_indexed(self, offset: int, length: int, opcode: int) -> bytes:
        self._check_extent(offset, length)
        limit = self.budget.record_limit(opcode)
        if length - RECORD_PREFIX_SIZE > limit:  # refused before any read
            what = f"{Opcode(opcode).name.lower()} record"
            reason = over_limit(what, length - RECORD_PREFIX_SIZE, limit)
            raise DamagedFileError(reason, path=self.path, trial=self.trial, offset=offset)
        record = self._read(offset, length)
        if len(record) != length or length < RECORD_PREFIX_SIZE or record[0] != opcode:
            raise DamagedFileError(
                f"index points at no {Opcode(opcode).name.lower()} record",
                path=self.path,
                trial=self.trial,
                offset=offset,
            )
        (body_len,) = struct.unpack_from("<Q", record, 1)
        if body_len != length - RECORD_PREFIX_SIZE:
            raise DamagedFileError(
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

        A linear scan (every CRC checked, nothing held) does this: valid files may lack
        statistics, or define channels only inside chunks.
        """
        scan = scan_file(self.path, budget=self.budget)
        if not scan.ok:
            where = scan.stop_offset if scan.stop_offset is not None else scan.skipped[0][0]
            reason = scan.stop_reason or scan.skipped[0][1]
            raise DamagedFileError(
                f"unreadable messages ({reason})", path=self.path, trial=self.trial, offset=where
            )
        counts = scan.message_counts()
        types: dict[str, str] = {}
        for channel in scan.channels.values():
            if channel.topic in counts:
                schema = scan.schemas.get(channel.schema_id)
                types.setdefault(channel.topic, schema.name if schema else "")
        return counts, types, scan.time_range_ns()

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
            return self.scan.time_range_ns()
        if self.statistics is None:
            return self._streamed[2]
        if self.statistics.message_count == 0:
            return None
        return self.statistics.message_start_time, self.statistics.message_end_time

    def typename(self, channel: Channel) -> str:
        """The ROS type name of a channel, from its schema."""
        schema = self.schemas.get(channel.schema_id)
        if schema is None:
            raise DamagedFileError(
                f"channel {channel.topic!r} has no schema", path=self.path, trial=self.trial
            )
        return schema.name

    def iter_raw(self, topics: Iterable[str] | None = None) -> Iterator[tuple[Channel, RawMessage]]:
        """Messages of the given topics in log-time order, every chunk verified on the way.

        Chunks are read one at a time as the time order reaches them, so only the messages of
        chunks overlapping in time are held together (no more than the budget's payload).
        """
        wanted = None if topics is None else set(topics)
        if self.scan is not None:
            yield from self._salvaged_raw(wanted)
            return
        wanted_ids = (
            None
            if wanted is None
            else {cid for cid, ch in self.channels.items() if ch.topic in wanted}
        )
        indexes = [
            index
            for index in self.chunk_indexes
            if wanted_ids is None
            or not index.message_index_offsets
            or set(index.message_index_offsets) & wanted_ids
        ]
        # ties in log time keep file order, then chunk order (a stable sort of all of them)
        order = sorted(range(len(indexes)), key=lambda k: (indexes[k].message_start_time, k))
        heap: list[tuple[int, int, int, Channel, RawMessage]] = []
        held = 0
        limit = self.budget.payload_bytes
        loaded = 0
        tally = Tally(self.budget)  # one pass over the file: one inflation budget
        with open_source(self.path) as source:
            while loaded < len(order) or heap:
                while loaded < len(order) and (
                    not heap or indexes[order[loaded]].message_start_time <= heap[0][0]
                ):
                    k = order[loaded]
                    loaded += 1
                    index = indexes[k]
                    messages = self._read_chunk(source, index, wanted_ids, tally, limit - held)
                    for seq, message in enumerate(messages):
                        channel = self.channels.get(message.channel_id)
                        if channel is None:
                            raise DamagedFileError(
                                f"message on unknown channel {message.channel_id}",
                                path=self.path,
                                trial=self.trial,
                                offset=index.chunk_start_offset,
                            )
                        heapq.heappush(heap, (message.log_time_ns, k, seq, channel, message))
                        held += len(message.data)
                    if held > limit:
                        what = "messages of chunks overlapping in time"
                        raise DamagedFileError(
                            over_limit(what, held, limit),
                            path=self.path,
                            trial=self.trial,
                            offset=index.chunk_start_offset,
                        )
                if heap:
                    _, _, _, channel, message = heapq.heappop(heap)
                    held -= len(message.data)
                    yield channel, message

    def _salvaged_raw(self, wanted: set[str] | None) -> Iterator[tuple[Channel, RawMessage]]:
        """A salvaged file's messages: scanned again (nothing was held), sorted by log time.

        What is wanted is held until the scan ends (no more than the budget's payload).
        """
        found: list[RawMessage] = []
        try:
            scan = scan_file(
                self.path,
                budget=self.budget,
                sink=found.extend,
                keep=lambda channel: wanted is None or channel.topic in wanted,
                hold=self.budget.payload_bytes,
            )
        except OverBudget as err:
            raise DamagedFileError(
                over_limit("messages of a salvaged file", err.size, err.limit),
                path=self.path,
                trial=self.trial,
            ) from None
        found.sort(key=lambda m: m.log_time_ns)
        for message in found:
            yield scan.channels[message.channel_id], message

    def _read_chunk(
        self,
        source: FileSource,
        index: ChunkIndex,
        wanted_ids: set[int] | None,
        tally: Tally,
        allowance: int,
    ) -> list[RawMessage]:
        """The messages of one indexed chunk on the wanted channels (all when None), after the
        chunk's header matched its index and the whole chunk passed its checks; SessionError
        before their data would pass ``allowance`` bytes."""
        offset = index.chunk_start_offset
        length = index.chunk_length
        self._check_extent(offset, length, source.size)
        try:
            if length < RECORD_PREFIX_SIZE:
                msg = "chunk index points at no chunk record"
                raise ValueError(msg)
            opcode, body_len = struct.unpack("<BQ", read_exact(source, offset, RECORD_PREFIX_SIZE))
            if opcode != Opcode.CHUNK:
                msg = "chunk index points at no chunk record"
                raise ValueError(msg)
            if body_len != length - RECORD_PREFIX_SIZE:
                msg = "chunk record length disagrees with its index"
                raise ValueError(msg)
            header = mcap_records.read_chunk_header(
                source, offset + RECORD_PREFIX_SIZE, body_len, self.budget
            )
            if (
                header.compression != index.compression
                or header.uncompressed_size != index.uncompressed_size
                or header.compressed_size != index.compressed_size
                or header.message_start_time != index.message_start_time
                or header.message_end_time != index.message_end_time
            ):
                msg = "chunk header disagrees with its index"
                raise ValueError(msg)
            records = mcap_records.read_chunk(
                source,
                header,
                tally,
                self.channels,
                keep=(lambda _c: True) if wanted_ids is None else (lambda c: c.id in wanted_ids),
                allowance=allowance,
            )
            for schema in records.schemas:  # valid files may define them only in chunks
                if schema.id not in self._schemas:  # kept once per id: counted once
                    tally.keep_payload(records.schema_bytes[schema.id], "schemas")
                    self._schemas[schema.id] = schema
            for channel in records.channels:
                if channel.id not in self._channels:
                    tally.keep_record(records.channel_bytes[channel.id], "channels")
                    self._channels[channel.id] = channel
        except ValueError as err:
            raise DamagedFileError(
                f"corrupt chunk: {err}", path=self.path, trial=self.trial, offset=offset
            ) from None
        except OverBudget as err:
            what = "messages of chunks overlapping in time"
            raise DamagedFileError(
                over_limit(what, err.size + (self.budget.payload_bytes - allowance), err.limit),
                path=self.path,
                trial=self.trial,
                offset=offset,
            ) from None
        except OSError as err:
            raise DamagedFileError(f"cannot read file: {err.strerror}", path=self.path) from None
        return records.kept

    def decoded(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, object]]:
        """(topic, log_time_ns, decoded message) in log-time order."""
        store = typestore()
        for channel, message in self.iter_raw(topics):
            typename = self.typename(channel)
            try:
                msg = store.deserialize_cdr(message.data, typename)
            except Exception as err:  # rosbags raises several types for bad CDR
                raise DamagedFileError(
                    f"cannot decode {typename} on {channel.topic}: {err}",
                    path=self.path,
                    trial=self.trial,
                ) from None
            yield channel.topic, message.log_time_ns, msg


class DeferredTrialFile(TrialFile):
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


__all__ = ["DeferredTrialFile", "FileSource", "TrialFile", "open_source", "scan_file"]
