"""Opt-in process tuning for recording processes that log camera-sized clouds.

Each D415 cloud passes through several 6.5 MB buffers (the mcap writer's record builders).
glibc serves allocations that large with fresh ``mmap`` pages and returns them on free, so
every cloud pays page faults while holding the GIL: that halves throughput and stalls the
caller. Raising glibc's mmap and trim thresholds keeps such buffers in the heap for reuse.
It is process-wide (resident memory stays near its peak), so the recorder never does it
implicitly; a recording process calls :func:`tune_allocator` once at start-up.
"""

from __future__ import annotations

import ctypes
import ctypes.util

#: glibc ``mallopt`` parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD_BYTES = 64 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 512 * 1024 * 1024


def tune_allocator(
    *,
    mmap_threshold_bytes: int = MMAP_THRESHOLD_BYTES,
    trim_threshold_bytes: int = TRIM_THRESHOLD_BYTES,
) -> bool:
    """Raise glibc's mmap/trim thresholds; returns False where glibc's mallopt is absent."""
    if mmap_threshold_bytes <= 0 or trim_threshold_bytes <= 0:
        msg = "thresholds must be positive"
        raise ValueError(msg)
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok_mmap = mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold_bytes)) == 1
    ok_trim = mallopt(_M_TRIM_THRESHOLD, int(trim_threshold_bytes)) == 1
    return bool(ok_mmap and ok_trim)
