"""Canonical JSON, MCAP metadata value maps and the session fingerprint checked on resume.

The fingerprint is the sha256 of the canonical JSON of ``{"object", "calibration",
"config"}`` where the config lacks its top-level ``seed``: trials appended to a session must
see the same object, robot/camera calibration and constants, but may use another seed (each
trial file records the config, seed included, that it was recorded with).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from typing import Any

from comgrasp.checksum import CRC_KEY, sealed

#: Config keys left out of the fingerprint.
FINGERPRINT_EXCLUDED_CONFIG_KEYS: tuple[str, ...] = ("seed",)
#: Parts of the fingerprint, each hashed on its own too so a mismatch can say what differs.
FINGERPRINT_PARTS: tuple[str, ...] = ("object", "calibration", "config")


def _plain(value: Any) -> Any:
    """Turn tuples, numpy scalars and mappings into JSON-ready Python values."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    item = getattr(value, "item", None)  # numpy scalars
    if callable(item):
        return _plain(item())
    tolist = getattr(value, "tolist", None)  # numpy arrays
    if callable(tolist):
        return _plain(tolist())
    msg = f"value of type {type(value).__name__} cannot be stored as JSON: {value!r}"
    raise TypeError(msg)


def canonical_json(value: Any) -> str:
    """Canonical JSON: sorted keys, no spaces, NaN/Infinity allowed (Python's json spelling)."""
    return json.dumps(_plain(value), sort_keys=True, separators=(",", ":"), allow_nan=True)


def scalar_text(value: Any) -> str:
    """A scalar as text for the flattened keys of a metadata record (strings stay as they are)."""
    if isinstance(value, str):
        return value
    if isinstance(value, float) and not math.isfinite(value):
        return json.dumps(value, allow_nan=True)
    return json.dumps(_plain(value), allow_nan=True)


def metadata_map(record: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata value map: ``json`` = canonical JSON, each top-level scalar as text, and
    a CRC over all of them (MCAP itself checks no byte of a metadata record)."""
    plain = _plain(record)
    out = {"json": canonical_json(plain)}
    for key in sorted(plain):
        value = plain[key]
        if key in ("json", CRC_KEY) or isinstance(value, dict | list):
            continue
        out[key] = scalar_text(value)
    return sealed(out)


def fingerprint_parts(
    *,
    object_info: Mapping[str, Any],
    calibration: Mapping[str, Any],
    config: Mapping[str, Any],
) -> dict[str, str]:
    """sha256 of each part (object, calibration, config without its seed) and of the whole."""
    cfg = {k: v for k, v in config.items() if k not in FINGERPRINT_EXCLUDED_CONFIG_KEYS}
    parts = {"object": object_info, "calibration": calibration, "config": cfg}
    digests = {
        name: hashlib.sha256(canonical_json(parts[name]).encode("utf-8")).hexdigest()
        for name in FINGERPRINT_PARTS
    }
    digests["session"] = hashlib.sha256(canonical_json(parts).encode("utf-8")).hexdigest()
    return digests
