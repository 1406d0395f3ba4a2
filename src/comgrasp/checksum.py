"""CRC32 as MCAP uses it (zlib's polynomial), from ISA-L when installed: same values, ~10x faster.

A 6.5 MB cloud takes 1.5 ms with zlib and 0.1 ms with ISA-L's carry-less multiply kernel,
on both the recording and the reading side of every chunk.
"""

from __future__ import annotations

try:
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal is a dependency; zlib gives the same values
    from zlib import crc32

__all__ = ["crc32"]
