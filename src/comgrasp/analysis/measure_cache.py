"""On-disk cache of stability measurements, keyed by what determines them.

A measurement is a pure function of the trial file's bytes, the stability parameters, the
trial's generator (seed, episode, trial) and the code that measures; the key hashes all of
them (the code by the software version), so a sweep over reward constants or learning rates
re-measures nothing and a changed file, parameter or version is measured afresh. One small
JSON file per entry, written atomically (temp file + rename): concurrent writers are safe and
a crash leaves no torn entry. The cache only ever deletes nothing: clearing it is
``rm -r`` of its folder.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from comgrasp import __version__
from comgrasp.analysis.stability.measure import StabilityResult
from comgrasp.dataset.stability_params import StabilityParams

#: Fields of a StabilityResult the cache stores (what a trials table needs).
_FIELDS: Final = ("delta_theta_deg", "delta_z_m", "theta_deg", "z_m", "n_lift", "flag")
_CHUNK: Final = 1 << 20


def default_cache_dir() -> Path:
    """``$COMGRASP_CACHE``, else ``$XDG_CACHE_HOME/comgrasp/stability``, else ``~/.cache/...``."""
    env = os.environ.get("COMGRASP_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "comgrasp" / "stability"


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        while block := f.read(_CHUNK):
            h.update(block)
    return h.hexdigest()


def entry_key(
    digest: str, params: StabilityParams, seed: int, episode: int | None, trial: int
) -> str:
    """The key of one measurement (hex SHA-256 of its canonical description)."""
    text = json.dumps(
        {
            "file_sha256": digest,
            "params": params.to_dict(),
            "seed": seed,
            "episode": episode,
            "trial": trial,
            "version": __version__,
        },
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()


def _encode(result: StabilityResult) -> str:
    values = {}
    for name in _FIELDS:
        v = getattr(result, name)
        values[name] = None if isinstance(v, float) and math.isnan(v) else v
    return json.dumps(values, sort_keys=True)


def _decode(text: str) -> StabilityResult | None:
    try:
        values: dict[str, Any] = json.loads(text)
        f = [
            math.nan if values[n] is None else float(values[n])
            for n in ("delta_theta_deg", "delta_z_m", "theta_deg", "z_m")
        ]
        return StabilityResult(f[0], f[1], f[2], f[3], int(values["n_lift"]), str(values["flag"]))
    except (ValueError, KeyError, TypeError):
        return None  # an unreadable entry is a miss, measured again


@dataclass
class MeasureCache:
    """A folder of cached measurements, with hit/miss counts of this process."""

    root: Path
    hits: int = 0
    misses: int = 0
    _digests: dict[tuple[str, int, int], str] = field(default_factory=dict)

    def digest(self, path: str | Path) -> str:
        """The file's content hash (memoized per path, size and mtime in this process)."""
        st = Path(path).stat()
        memo = (str(path), st.st_size, st.st_mtime_ns)
        found = self._digests.get(memo)
        if found is None:
            found = self._digests[memo] = file_digest(path)
        return found

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.json"

    def get(self, key: str) -> StabilityResult | None:
        """The cached measurement, or None (counted as a miss)."""
        try:
            text = self._path(key).read_text(encoding="utf-8")
        except OSError:
            self.misses += 1
            return None
        result = _decode(text)
        if result is None:
            self.misses += 1
        else:
            self.hits += 1
        return result

    def put(self, key: str, result: StabilityResult) -> None:
        """Store a measurement (atomic; a failing disk only costs the cache)."""
        target = self._path(key)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(_encode(result), encoding="utf-8")
            tmp.replace(target)
        except OSError:
            return

    def stats(self) -> Mapping[str, int]:
        """Hits and misses so far."""
        return {"hits": self.hits, "misses": self.misses}


__all__ = ["MeasureCache", "default_cache_dir", "entry_key", "file_digest"]
