"""Read legacy CSV logs from disk: tell them from trials tables, and hand their bytes to the
parser (:mod:`comgrasp.dataset.legacy_log`, which touches no file).
"""

from __future__ import annotations

import csv
from pathlib import Path

from comgrasp.dataset.legacy_log import (
    BASE_COLUMNS,
    LegacyLog,
    parse_legacy_csv,
    parse_qtable_csv,
)
from comgrasp.errors import ImportDataError


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as err:
        raise ImportDataError(f"cannot read: {err.strerror}", path=path) from None


def header_columns(path: str | Path) -> list[str]:
    """Normalized column names of a CSV file's first non-empty line ([] when unreadable)."""
    try:
        with Path(path).open("r", encoding="utf-8-sig", newline="") as f:
            for cells in csv.reader(f):
                if any(c.strip() for c in cells):
                    return [c.strip().lower() for c in cells]
    except (OSError, UnicodeDecodeError, csv.Error):
        return []
    return []


def is_legacy_csv(path: str | Path) -> bool:
    """True for a CSV in the seed's per-episode layout (not a comgrasp trials table)."""
    p = Path(path)
    if p.suffix.lower() != ".csv" or not p.is_file():
        return False
    cols = set(header_columns(p))
    return set(BASE_COLUMNS) <= cols and "state_key" not in cols


def read_qtable_csv(path: str | Path) -> tuple[dict[str, tuple[float, ...]], bytes]:
    """State key -> (Q0..Q4) of a legacy Q-table CSV, and the file's bytes."""
    p = Path(path)
    data = _read(p)
    return parse_qtable_csv(data, path=p), data


def read_legacy_csv(
    path: str | Path,
    *,
    strategy: str | None = None,
    qtable: str | Path | None = None,
) -> LegacyLog:
    """Read, parse and check a legacy per-episode CSV (and Q-table CSV); nothing is written.

    ``strategy`` None picks grid when the grid columns are present. Raises ImportDataError
    naming file, line and column for the first bad value.
    """
    p = Path(path)
    data = _read(p)
    q_path = Path(qtable) if qtable is not None else None
    if q_path is None:
        return parse_legacy_csv(data, path=p, strategy=strategy)
    return parse_legacy_csv(data, path=p, strategy=strategy, qtable=(q_path, _read(q_path)))


__all__ = ["header_columns", "is_legacy_csv", "read_legacy_csv", "read_qtable_csv"]
