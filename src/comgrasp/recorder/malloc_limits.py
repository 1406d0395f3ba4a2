"""glibc's allocator set up for a process that receives messages of several MB (the live recorder).

Why: measured under ``bench/ros2_load.py --contention`` (one D415 at 30 Hz, a third camera),
the allocator held 460 MB of freed memory beside 550 MB in use at the peak: glibc raises its
mmap threshold after the first large ``free`` (dynamic threshold, up to 32 MiB), so every
later 6.5 MB cloud lands in a heap arena, one per thread that allocates (the middleware's,
the recorder's), and the holes they leave between small allocations stay resident. With a
fixed threshold, buffers of 1 MiB and more are mapped and unmapped one by one: resident
memory follows what is really held (the receive cache), and ``max_cache_mb`` bounds the
process. The cost is a page fault per 4 KiB of each new buffer (well under 1 ms per cloud).
Fewer arenas keep the small allocations of the middleware's threads from spreading too.

``mallopt`` is process-wide and applies to later allocations; on a C library other than
glibc nothing is changed (:func:`limit_malloc` says so).
"""

from __future__ import annotations

import ctypes
import ctypes.util
from dataclasses import dataclass
from typing import Final

#: mallopt parameters (glibc's malloc.h).
_M_TRIM_THRESHOLD: Final = -1
_M_MMAP_THRESHOLD: Final = -3
_M_ARENA_MAX: Final = -8
#: Allocations of at least this many bytes get their own mapping, returned on free.
MMAP_THRESHOLD_BYTES: Final = 1024 * 1024
#: Heap arenas at most (glibc's default is 8 per core).
ARENA_MAX: Final = 2


@dataclass(frozen=True, slots=True)
class MallocLimits:
    """What :func:`limit_malloc` set (``applied`` False: not glibc, nothing changed)."""

    applied: bool
    mmap_threshold_bytes: int = 0
    arena_max: int = 0

    def describe(self) -> str:
        """One line for the recorder's start-up output."""
        if not self.applied:
            return "allocator: not glibc, left as it is"
        return (
            f"allocator: buffers of {self.mmap_threshold_bytes >> 20} MiB and more mapped one "
            f"by one, {self.arena_max} arenas (memory follows the receive cache)"
        )


def _glibc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        libc = ctypes.CDLL(name)
    except OSError:
        return None
    if not hasattr(libc, "mallopt") or not hasattr(libc, "gnu_get_libc_version"):
        return None
    return libc


def limit_malloc(
    mmap_threshold_bytes: int = MMAP_THRESHOLD_BYTES, arena_max: int = ARENA_MAX
) -> MallocLimits:
    """Fix glibc's mmap threshold (no dynamic raise) and cap its arenas; call early, before
    the middleware starts its threads."""
    libc = _glibc()
    if libc is None:
        return MallocLimits(applied=False)
    ok = (
        libc.mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold_bytes)) == 1
        # freed memory at the top of a heap goes back at the same size
        and libc.mallopt(_M_TRIM_THRESHOLD, int(mmap_threshold_bytes)) == 1
        and libc.mallopt(_M_ARENA_MAX, int(arena_max)) == 1
    )
    if not ok:
        return MallocLimits(applied=False)
    return MallocLimits(True, int(mmap_threshold_bytes), int(arena_max))


__all__ = ["ARENA_MAX", "MMAP_THRESHOLD_BYTES", "MallocLimits", "limit_malloc"]
