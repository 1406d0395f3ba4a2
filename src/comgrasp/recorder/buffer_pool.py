"""Recycled byte buffers for the recorder's cloud copies and encoded clouds.

Every D415 cloud needs two 6 MB buffers on its way to disk: the caller's private copy and
the encoded PointCloud2. Fresh buffers cost page faults on first touch (about 1 ms each on
this class of machine, paid on the caller's thread for the copy), more than copying the
data itself. The pool hands back buffers of the same size once the writer is done with
them, so a steady recording touches the same memory again and again. Buffers are flat
``uint8`` arrays (``np.empty``: no zero-filling pass, unlike ``bytearray``) that callers
view with the dtype and shape they need; a buffer is only given back by the code that
knows nothing refers to it any more.
"""

from __future__ import annotations

import threading
from typing import Final

import numpy as np
from numpy.typing import NDArray

Buffer = NDArray[np.uint8]

#: Free bytes the pool keeps at most (about ten D415 clouds); the rest go to the allocator.
DEFAULT_MAX_FREE_BYTES: Final = 64 * 1024 * 1024


class BufferPool:
    """Thread-safe free lists of flat ``uint8`` buffers keyed by exact size."""

    def __init__(self, max_free_bytes: int = DEFAULT_MAX_FREE_BYTES) -> None:
        if max_free_bytes < 0:
            msg = f"max_free_bytes must be >= 0, got {max_free_bytes}"
            raise ValueError(msg)
        self._max_free = max_free_bytes
        self._free: dict[int, list[Buffer]] = {}
        self._free_bytes = 0
        self._lock = threading.Lock()
        self.reused = 0
        self.allocated = 0

    @property
    def free_bytes(self) -> int:
        """Bytes held in the free lists."""
        return self._free_bytes

    def take(self, nbytes: int) -> Buffer:
        """A buffer of exactly ``nbytes`` (contents undefined), recycled when one is free."""
        with self._lock:
            free = self._free.get(nbytes)
            if free:
                self._free_bytes -= nbytes
                self.reused += 1
                return free.pop()
            self.allocated += 1
        return np.empty(nbytes, dtype=np.uint8)

    def give(self, buffer: Buffer) -> None:
        """Return a buffer nothing refers to any more; dropped when the pool is full."""
        size = int(buffer.nbytes)
        with self._lock:
            if self._free_bytes + size > self._max_free:
                return
            self._free.setdefault(size, []).append(buffer)
            self._free_bytes += size

    def give_view(self, view: object) -> None:
        """Return the buffer under ``memoryview(buffer)`` (anything else is left alone)."""
        base = view.obj if isinstance(view, memoryview) else view
        if isinstance(base, np.ndarray) and base.dtype == np.uint8 and base.ndim == 1:
            self.give(base)


__all__ = ["DEFAULT_MAX_FREE_BYTES", "BufferPool"]
