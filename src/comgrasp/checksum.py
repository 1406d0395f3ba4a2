"""CRC32 as MCAP uses it (zlib's polynomial), from ISA-L when installed: same values, ~10x faster.

A 6.5 MB cloud takes 1.5 ms with zlib and 0.1 ms with ISA-L's carry-less multiply kernel,
on both the recording and the reading side of every chunk.
"""

from __future__ import annotations

import json
import json.encoder
from collections.abc import Callable, Mapping
from typing import Any

_combine: Callable[[int, int, int], int] | None
try:
    from isal.isal_zlib import crc32
    from isal.isal_zlib import crc32_combine as _isal_combine

    _combine = _isal_combine
except ImportError:  # pragma: no cover - isal is a dependency; zlib gives the same values
    from zlib import crc32

    _combine = None

#: ``crc32_combine(crc(a), crc(b), len(b)) == crc(a + b)`` without reading ``b`` again (the
#: recorder's data-section CRC reuses its chunk's CRC of a cloud); None without ISA-L.
crc32_combine = _combine

#: Key of the CRC that seals a metadata value map or a trial-index line.
CRC_KEY = "crc32"
#: The canonical JSON the CRC covers (one encoder, made once: listing seals every line).
_CANONICAL = json.JSONEncoder(sort_keys=True, separators=(",", ":"), allow_nan=True)
#: How that encoder spells a string (ASCII, escaped).
_string = json.encoder.encode_basestring_ascii


def _canonical(body: Mapping[str, Any]) -> str:
    """``body`` as canonical JSON (sorted keys, no spaces); a flat map of strings and integers
    (every metadata map, every index line) is spelled directly, as the encoder would."""
    parts = []
    for key in sorted(body):
        value = body[key]
        if type(key) is not str:
            return _CANONICAL.encode(body)
        if type(value) is str:
            parts.append(f"{_string(key)}:{_string(value)}")
        elif type(value) is int:
            parts.append(f"{_string(key)}:{value}")
        else:
            return _CANONICAL.encode(body)
    return "{" + ",".join(parts) + "}"


def seal_crc(entries: Mapping[str, Any]) -> str:
    """CRC-32 (8 hex digits) of the canonical JSON of ``entries`` without their CRC key."""
    body = {k: v for k, v in entries.items() if k != CRC_KEY}
    return f"{crc32(_canonical(body).encode('utf-8')):08x}"


def sealed(entries: Mapping[str, Any]) -> dict[str, Any]:
    """``entries`` with their CRC added last (the fast ``json`` lookup stays first)."""
    out = {k: v for k, v in entries.items() if k != CRC_KEY}
    out[CRC_KEY] = seal_crc(out)
    return out


def crc_problem(entries: Mapping[str, Any]) -> str | None:
    """Why a sealed map fails its CRC, or None when it holds (or carries none: older files).

    A single changed byte either changes a covered value (the CRC fails) or the CRC key's
    name (the values are then intact), so a map without the key is read as it is.
    """
    stored = entries.get(CRC_KEY)
    if stored is None:
        return None
    computed = seal_crc(entries)
    if stored != computed:
        return f"CRC mismatch (stored {stored}, computed {computed})"
    return None


__all__ = ["CRC_KEY", "crc32", "crc32_combine", "crc_problem", "seal_crc", "sealed"]
