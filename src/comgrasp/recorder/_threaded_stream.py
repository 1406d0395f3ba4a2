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
from pathlib import Path

#: Buffers in flight between the writer thread and the I/O thread.
MAX_PENDING_WRITES = 4

_STOP = object()


class ThreadedFileStream:
    """Exclusive-create a file and write to it from a background I/O thread."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._position = 0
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
                if self._error is None:
                    view = memoryview(item).cast("B")  # type: ignore[arg-type]
                    while view:
                        written = os.write(self._fd, view)
                        view = view[written:]
            except BaseException as err:  # re-raised in the writer thread
                self._error = err
            finally:
                self._queue.task_done()

    def _check(self) -> None:
        if self._error is not None:
            raise OSError(f"write failed: {self._error}") from self._error

    def write(self, data: bytes | bytearray | memoryview) -> int:
        """Queue ``data`` (kept by reference) for writing; returns its length."""
        self._check()
        if self._closed:
            msg = "write to a closed stream"
            raise ValueError(msg)
        size = memoryview(data).nbytes
        if size:
            self._queue.put(data)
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
