"""The background writer: a thread fed by a bounded queue that owns every file of a session.

The caller (a 30 Hz control loop) only copies its arrays and puts a command on the queue;
serialization, chunking, compression, fsync and renames happen here, and the file writes
themselves on one more thread (``ThreadedFileStream``) so that they overlap the encoding of
the next message. The queue is bounded, so a disk slower than the source blocks the caller
(back-pressure) instead of dropping data.
"""

from __future__ import annotations

import contextlib
import functools
import os
import queue
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from comgrasp import wellknown as wk
from comgrasp.errors import RecorderError
from comgrasp.msgs import schema_text
from comgrasp.recorder._threaded_stream import ThreadedFileStream
from comgrasp.storage.durable import append_line_durably, atomic_write_text, fsync_dir
from comgrasp.storage.layout import (
    METADATA_FILE,
    TRIAL_INDEX_FILE,
    partial_name,
    replaced_dir,
    trial_file_name,
)
from comgrasp.storage.mcap_writer import McapWriter
from comgrasp.storage.metadata_yaml import FileInfo, SessionIndex, offered_qos
from comgrasp.storage.ownership import refuse_unless_ours
from comgrasp.storage.trial_index import entry_line

Compression = Literal["none", "lz4", "zstd"]
Payload = bytes | memoryview
Encoder = Callable[[], Payload]


@dataclass(frozen=True, slots=True)
class AttachmentItem:
    """A session-level attachment, written into every trial file."""

    name: str
    media_type: str
    data: bytes
    log_time_ns: int


def _rename_no_replace(source: Path, target: Path) -> None:
    """Rename ``source`` to ``target``, failing (RecorderError) if ``target`` exists.

    A hard link is created atomically only where no file of that name exists; the source name
    is removed after. Where links are unsupported, the check and rename are two steps.
    """
    try:
        os.link(source, target)
    except FileExistsError:
        msg = f"{target}: exists; refusing to replace a finished trial file"
        raise RecorderError(msg) from None
    except OSError:  # no hard links here (some network and FAT file systems)
        if target.exists():
            msg = f"{target}: exists; refusing to replace a finished trial file"
            raise RecorderError(msg) from None
        source.rename(target)
        return
    source.unlink()


class TrialFileWriter:
    """One trial's MCAP file, written as ``.partial`` and renamed once finished and fsync'd."""

    def __init__(
        self,
        final_path: Path,
        *,
        compression: Compression,
        chunk_size: int,
        library: str,
        session_records: list[tuple[str, dict[str, str]]],
        attachments: list[AttachmentItem],
        sync_every_bytes: int | None = None,
    ) -> None:
        self.final_path = final_path
        self.partial_path = final_path.with_name(partial_name(final_path.name))
        for existing in (final_path, self.partial_path):
            if existing.exists() or existing.is_symlink():  # never written over
                msg = f"{existing}: a trial file of that index exists; refusing to replace it"
                raise RecorderError(msg)
        self._stream = ThreadedFileStream(self.partial_path, sync_every_bytes=sync_every_bytes)
        self._writer = McapWriter(
            self._stream,  # write/tell are all it uses
            compression=compression,
            chunk_size=chunk_size,
            profile=wk.PROFILE,
            library=library,
            large_messages=True,
        )
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._counts: dict[str, list[str | int]] = {}
        self._min_ns: int | None = None
        self._max_ns = 0
        for name, value in session_records:
            self._writer.add_metadata(name, value)
        for item in attachments:
            self.attach(item)
        self._stream.flush()  # a crashed trial's .partial still names its session

    def attach(self, item: AttachmentItem) -> None:
        """Add an attachment record."""
        self._writer.add_attachment(
            item.log_time_ns, item.log_time_ns, item.name, item.media_type, item.data
        )

    def _channel(self, topic: str, typename: str, latched: bool) -> int:
        channel_id = self._channels.get(topic)
        if channel_id is not None:
            return channel_id
        schema_id = self._schemas.get(typename)
        if schema_id is None:
            schema_id = self._writer.register_schema(
                typename, wk.SCHEMA_ENCODING, schema_text(typename).encode("utf-8")
            )
            self._schemas[typename] = schema_id
        qos = offered_qos(topic, latched)
        channel_id = self._writer.register_channel(
            topic, wk.MESSAGE_ENCODING, schema_id, {"offered_qos_profiles": qos}
        )
        self._channels[topic] = channel_id
        self._counts[topic] = [typename, qos, 0]
        return channel_id

    def write(
        self,
        topic: str,
        typename: str,
        data: Payload,
        stamp_ns: int,
        latched: bool,
        *,
        on_written: Callable[[], None] | None = None,
    ) -> None:
        """Add one message; its log and publish time are its stamp.

        ``on_written`` runs once ``data`` is no longer referenced (copied into a chunk, or
        written to the file by the I/O thread).
        """
        known = self._counts.get(topic)
        if known is not None and known[0] != typename:
            msg = f"topic {topic} already carries {known[0]}, cannot log {typename}"
            raise RecorderError(msg)
        channel_id = self._channel(topic, typename, latched)
        self._writer.add_message(channel_id, stamp_ns, data, stamp_ns, on_written=on_written)
        count = self._counts[topic]
        count[2] = int(count[2]) + 1
        self._min_ns = stamp_ns if self._min_ns is None else min(self._min_ns, stamp_ns)
        self._max_ns = max(self._max_ns, stamp_ns)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the file (no fsync): what was
        logged so far survives a kill of the process in the ``.partial`` file."""
        self._writer.flush()
        self._stream.flush()

    def finish(
        self, trial_record: dict[str, str]
    ) -> tuple[FileInfo, dict[str, tuple[str, str, int]]]:
        """Write the trial record and summary, fsync, rename to the final name, fsync the dir."""
        self._writer.add_metadata(wk.METADATA_TRIAL, trial_record)
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        _rename_no_replace(self.partial_path, self.final_path)
        fsync_dir(self.final_path.parent)
        start = self._min_ns if self._min_ns is not None else 0
        counts = {t: (str(c[0]), str(c[1]), int(c[2])) for t, c in self._counts.items()}
        info = FileInfo(
            path=self.final_path.name,
            starting_time_ns=start,
            duration_ns=self._max_ns - start if self._min_ns is not None else 0,
            message_count=sum(c[2] for c in counts.values()),
        )
        return info, counts

    def abandon(self) -> None:
        """Close without a summary; the ``.partial`` file stays for salvage."""
        with contextlib.suppress(OSError, ValueError):
            self._stream.close()


# Commands ------------------------------------------------------------------------------------


@dataclass(slots=True)
class _Done:
    """Completion of a command the caller waits for."""

    event: threading.Event = field(default_factory=threading.Event)
    result: Path | None = None
    error: BaseException | None = None


@dataclass(frozen=True, slots=True)
class MessageCmd:
    """Log one message (encoded on the writer thread)."""

    topic: str
    typename: str
    encode: Encoder
    stamp_ns: int
    latched: bool = False
    static_tf: bool = False
    #: called with the encoded payload once no file needs it (pooled buffers go back)
    recycle: Callable[[Payload], None] | None = None


@dataclass(frozen=True, slots=True)
class BeginEpisodeCmd:
    """Forget the previous episode's latched messages."""


@dataclass(frozen=True, slots=True)
class OpenTrialCmd:
    """Open the file of trial ``trial``."""

    trial: int


@dataclass(frozen=True, slots=True)
class CloseTrialCmd:
    """Finish the open trial's file with its ``comgrasp.trial`` record."""

    trial_record: dict[str, str]
    done: _Done


@dataclass(frozen=True, slots=True)
class AttachCmd:
    """Add a session-level attachment."""

    item: AttachmentItem


@dataclass(frozen=True, slots=True)
class CustomDataCmd:
    """Set one ``custom_data`` entry of metadata.yaml (rewritten atomically now)."""

    key: str
    value: str


@dataclass(frozen=True, slots=True)
class StopCmd:
    """End the thread (after everything before it)."""

    done: _Done


Command = (
    MessageCmd
    | BeginEpisodeCmd
    | OpenTrialCmd
    | CloseTrialCmd
    | AttachCmd
    | CustomDataCmd
    | StopCmd
)


@dataclass(frozen=True, slots=True)
class _Stored:
    topic: str
    typename: str
    data: Payload
    stamp_ns: int
    latched: bool
    recycle: Callable[[], None] | None = None


class BackgroundWriter:
    """Owns the session directory; applies commands in order on one thread."""

    def __init__(
        self,
        *,
        work_dir: Path,
        final_dir: Path,
        compression: Compression,
        chunk_size: int,
        queue_size: int,
        library: str,
        session_records: list[tuple[str, dict[str, str]]],
        index: SessionIndex,
        flush_interval_s: float | None = None,
        sync_every_bytes: int | None = None,
    ) -> None:
        self.work_dir = work_dir
        self._sync_every_bytes = sync_every_bytes
        #: the open trial's file is flushed at least this often (None: when chunks fill)
        self._flush_interval_s = flush_interval_s
        self._flushed_at = 0.0
        self._unflushed = False
        self.final_dir = final_dir
        self._compression: Compression = compression
        self._chunk_size = chunk_size
        self._library = library
        self._session_records = session_records
        self._index = index
        self._attachments: list[AttachmentItem] = []
        self._static_tf: list[_Stored] = []
        self._latched: dict[str, _Stored] = {}
        self._pending: list[_Stored] = []
        self._file: TrialFileWriter | None = None
        self.error: BaseException | None = None
        self.trials_written = 0
        self._queue: queue.Queue[Command] = queue.Queue(maxsize=queue_size)
        self._thread = threading.Thread(target=self._run, name="comgrasp-recorder", daemon=True)
        self._thread.start()

    # caller side -----------------------------------------------------------------------------

    def check(self) -> None:
        """Re-raise a writer-thread failure in the caller."""
        if self.error is not None:
            msg = f"{self.work_dir}: session writer failed: {self.error}"
            raise RecorderError(msg) from self.error

    def submit(self, cmd: Command) -> None:
        """Queue a command; blocks while the queue is full (back-pressure, never drops)."""
        self.check()
        if not self._thread.is_alive():
            msg = f"{self.work_dir}: session writer is stopped"
            raise RecorderError(msg)
        self._queue.put(cmd)

    def close_trial(self, trial_record: dict[str, str]) -> Path:
        """Finish the open trial file and wait until it is durable; returns its path."""
        done = _Done()
        self.submit(CloseTrialCmd(trial_record, done))
        self._wait(done)
        self.check()
        assert done.result is not None
        return done.result

    def stop(self) -> None:
        """Drain the queue and end the thread; re-raises a writer failure.

        A replacing recording (``overwrite``) that wrote no trial leaves the old session as it
        was: its own work directory is removed.
        """
        try:
            if self._thread.is_alive():
                done = _Done()
                self._queue.put(StopCmd(done))
                self._wait(done)
                self._thread.join()
            self.check()
        finally:
            work = self.work_dir
            if work != self.final_dir and self.trials_written == 0 and work.exists():
                shutil.rmtree(work)

    def _wait(self, done: _Done) -> None:
        while not done.event.wait(0.05):
            if not self._thread.is_alive():
                break

    # writer thread ---------------------------------------------------------------------------

    def _next_command(self) -> Command | None:
        """The next command; None when the open file is due for its periodic flush."""
        interval = self._flush_interval_s
        if interval is None or not self._unflushed:
            return self._queue.get()
        wait_s = self._flushed_at + interval - time.monotonic()
        if wait_s > 0:
            with contextlib.suppress(queue.Empty):
                return self._queue.get(timeout=wait_s)
        return None

    def _flush_due(self) -> None:
        if self._file is not None and self.error is None:
            try:
                self._file.flush()
            except BaseException as err:  # re-raised in the caller via check()
                self.error = err
        self._unflushed = False
        self._flushed_at = time.monotonic()

    def _run(self) -> None:
        while True:
            cmd = self._next_command()
            if cmd is None:
                self._flush_due()
                continue
            try:
                if self.error is None:
                    self._apply(cmd)
                elif isinstance(cmd, CloseTrialCmd):
                    cmd.done.error = self.error
            except BaseException as err:  # re-raised in the caller via check()
                self.error = err
                if isinstance(cmd, CloseTrialCmd):
                    cmd.done.error = err
                if self._file is not None:
                    self._file.abandon()
                    self._file = None
            if isinstance(cmd, CloseTrialCmd | StopCmd):
                cmd.done.event.set()
            if isinstance(cmd, StopCmd):
                if self._file is not None:
                    self._file.abandon()
                    self._file = None
                return

    def _apply(self, cmd: Command) -> None:
        if isinstance(cmd, MessageCmd):
            self._message(cmd, cmd.encode())
        elif isinstance(cmd, OpenTrialCmd):
            self._open(cmd.trial)
        elif isinstance(cmd, CloseTrialCmd):
            cmd.done.result = self._close(cmd.trial_record)
        elif isinstance(cmd, BeginEpisodeCmd):
            self._latched.clear()
        elif isinstance(cmd, AttachCmd):
            self._attachments.append(cmd.item)
            if self._file is not None:
                self._file.attach(cmd.item)
        elif isinstance(cmd, CustomDataCmd):
            self._index.custom_data[cmd.key] = cmd.value
            atomic_write_text(self.work_dir / METADATA_FILE, self._index.render())

    def _message(self, cmd: MessageCmd, data: Payload) -> None:
        kept = cmd.static_tf or cmd.latched  # written again into later trial files
        recycle = None
        if cmd.recycle is not None and not kept:
            recycle = functools.partial(cmd.recycle, data)
        item = _Stored(cmd.topic, cmd.typename, data, cmd.stamp_ns, cmd.latched, recycle)
        if cmd.static_tf:
            self._static_tf.append(item)
        elif cmd.latched:
            self._latched[cmd.topic] = item
        elif self._file is None:
            self._pending.append(item)
        if self._file is not None:
            self._write(self._file, item)
            self._mark_written()

    def _mark_written(self) -> None:
        if self._flush_interval_s is None:
            return
        if not self._unflushed:
            self._unflushed = True
            self._flushed_at = time.monotonic()
        elif time.monotonic() - self._flushed_at >= self._flush_interval_s:
            self._flush_due()  # a steady stream is flushed too, not only an idle one

    @staticmethod
    def _write(file: TrialFileWriter, item: _Stored) -> None:
        file.write(
            item.topic,
            item.typename,
            item.data,
            item.stamp_ns,
            item.latched,
            on_written=item.recycle,
        )

    def _open(self, trial: int) -> None:
        if self._file is not None:
            msg = "a trial file is already open"
            raise RecorderError(msg)
        final = self.work_dir / trial_file_name(trial)
        self._file = TrialFileWriter(
            final,
            compression=self._compression,
            chunk_size=self._chunk_size,
            library=self._library,
            session_records=self._session_records,
            attachments=self._attachments,
            sync_every_bytes=self._sync_every_bytes,
        )
        for item in [*self._static_tf, *self._latched.values(), *self._pending]:
            self._write(self._file, item)
        self._pending.clear()
        self._mark_written()

    def _close(self, trial_record: dict[str, str]) -> Path:
        if self._file is None:
            msg = "no trial file is open"
            raise RecorderError(msg)
        file, self._file = self._file, None
        self._unflushed = False
        info, counts = file.finish(trial_record)
        self._index.add_file(info, counts)
        # The listing index beside metadata.yaml: one line per finished file, with its size, so
        # a reader lists trials without opening every file (and notices a changed file).
        size = (self.work_dir / info.path).stat().st_size
        line = entry_line(info.path, size, trial_record.get("json", ""))
        append_line_durably(self.work_dir / TRIAL_INDEX_FILE, line)
        atomic_write_text(self.work_dir / METADATA_FILE, self._index.render())
        self.trials_written += 1
        if self.work_dir != self.final_dir:
            self._swap_in()
        return self.final_dir / info.path

    def _swap_in(self) -> None:
        """Replace an existing session (overwrite=True) only once the new one holds a trial."""
        replaced = replaced_dir(self.final_dir)
        if replaced.exists() or replaced.is_symlink():
            refuse_unless_ours(replaced, what="delete")
            shutil.rmtree(replaced)
        if self.final_dir.exists():
            refuse_unless_ours(self.final_dir, what="replace")  # changed since the start?
            self.final_dir.rename(replaced)
        self.work_dir.rename(self.final_dir)
        fsync_dir(self.final_dir.parent)
        self.work_dir = self.final_dir
        if replaced.exists():
            shutil.rmtree(replaced)
