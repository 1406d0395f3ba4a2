"""A write-only file stream whose ``write`` returns at once and an I/O thread does the writing.

The mcap writer builds each chunk in memory and hands it to ``write``; with this stream the
disk write of one cloud overlaps the encoding of the next (the two threads release the GIL
in ``os.write`` and in numpy / compression). Buffers passed to ``write`` must not change
afterwards (the mcap writer passes ``bytes``). Order is kept; errors are re-raised by the next
``write``, ``flush`` or ``close``.
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

#: Writes in flight between the writer thread and the I/O thread (at most a few clouds).
MAX_PENDING_WRITES = 16

_STOP = object()


@dataclass(frozen=True, slots=True)
class _Parts:
    """Buffers of one ``writev`` and what to call once they are written."""

    parts: tuple[bytes | bytearray | memoryview, ...]
    on_written: Callable[[], None] | None


class ThreadedFileStream:
    """Exclusive-create a file and write to it from a background I/O thread."""

    def __init__(self, path: Path, *, sync_every_bytes: int | None = None) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._position = 0
        #: start the write-back of what was written after this many bytes (and drop it from
        #: the page cache), so that dirty pages stay few: the fsync that finishes the file
        #: then takes milliseconds, not seconds, and a long recording does not fill memory
        self._sync_every = sync_every_bytes
        self._unsynced = 0
        self._syncs = 0
        self._closed = False
        self._error: BaseException | None = None
        self._queue: queue.Queue[object] = queue.Queue(maxsize=MAX_PENDING_WRITES)
        self._thread = threading.Thread(target=self._run, name="comgrasp-recorder-io", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is _STOP:
                    return
                if isinstance(item, threading.Event):
                    item.set()
                    continue
                assert isinstance(item, _Parts)
                try:
                    if self._error is None:
                        views = [memoryview(p).cast("B") for p in item.parts]
                        size = sum(v.nbytes for v in views)
                        self._write_all(views)  # consumes ``views``
                        self._maybe_sync(size)
                finally:
                    if item.on_written is not None:
                        item.on_written()
            except BaseException as err:  # re-raised in the writer thread
                self._error = err
            finally:
                self._queue.task_done()

    def _write_all(self, views: list[memoryview]) -> None:
        """One ``writev`` for the buffers of one record; short writes continue where they end."""
        while views:
            written = os.writev(self._fd, views) if len(views) > 1 else os.write(self._fd, views[0])
            while views and written >= views[0].nbytes:
                written -= views[0].nbytes
                views.pop(0)
            if views and written:
                views[0] = views[0][written:]

    def _maybe_sync(self, written: int) -> None:
        if self._sync_every is None:
            return
        self._unsynced += written
        if self._unsynced < self._sync_every:
            return
        self._unsynced = 0
        self._syncs += 1
        # every other time wait for the disk (what was written before is mostly on it by
        # then), otherwise only start the write-back: the disk stays busy, the dirty data
        # stays under two intervals, and the final fsync is short
        if self._syncs % 2 == 0 or not hasattr(os, "posix_fadvise"):
            os.fdatasync(self._fd)
        else:  # Linux: write-back starts now, clean pages leave the page cache
            os.posix_fadvise(self._fd, 0, 0, os.POSIX_FADV_DONTNEED)

    def _check(self) -> None:
        if self._error is not None:
            raise OSError(f"write failed: {self._error}") from self._error

    def write(self, data: bytes | bytearray | memoryview) -> int:
        """Queue ``data`` (kept by reference) for writing; returns its length."""
        return self.write_parts((data,))

    def write_parts(
        self,
        parts: tuple[bytes | bytearray | memoryview, ...],
        on_written: Callable[[], None] | None = None,
    ) -> int:
        """Queue buffers written with one ``writev``; ``on_written`` runs after; returns size."""
        self._check()
        if self._closed:
            msg = "write to a closed stream"
            raise ValueError(msg)
        size = sum(memoryview(p).nbytes for p in parts)
        if size or on_written is not None:
            self._queue.put(_Parts(parts, on_written))
            self._position += size
        return size

    def tell(self) -> int:
        """Bytes written so far, including those still queued."""
        return self._position

    def flush(self) -> None:
        """Wait until every queued buffer is in the file (not fsync'd)."""
        if self._closed:
            return
        done = threading.Event()
        self._queue.put(done)
        while not done.wait(0.05):
            if not self._thread.is_alive():
                break
        self._check()

    def fileno(self) -> int:
        """The file descriptor (for fsync after flush)."""
        return self._fd

    def close(self) -> None:
        """Write what is queued, stop the I/O thread, close the file."""
        if self._closed:
            return
        self._closed = True
        self._queue.put(_STOP)
        self._thread.join()
        os.close(self._fd)
        self._check()
