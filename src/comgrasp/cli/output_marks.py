"""Is an existing file one comgrasp wrote? The marks of every single-file output.

``--overwrite`` replaces only our own files. Each format is recognised by what our writers
put in it, without adding bytes to what they write (the committed reports stay as they are):

- trials, replay and ablation tables (``.parquet``/``.csv``): the exact leading (and, for an
  ablation, trailing) columns our writers emit, or a ``comgrasp.*`` key in the parquet
  key-value metadata (``comgrasp.trialset``). A CSV cannot carry a marker line without
  breaking other readers, so its header is its mark.
- grasps files (``.json``): the top-level ``format`` key.
- rerun recordings (``.rrd``): the application id ``comgrasp`` in the recording's first
  message (its store info), which rerun writes uncompressed after the file header.
"""

from __future__ import annotations

import csv
import io
import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Final

#: How much of a CSV is read for its header, and how large a grasps file may be to be read.
_HEADER_BYTES: Final = 1 << 20
_JSON_BYTES: Final = 256 << 20
#: Rerun's ``.rrd`` magic and the application id our views are recorded under.
_RRD_MAGIC: Final = b"RRF"
_RRD_APP: Final = b"comgrasp"


@dataclass(frozen=True)
class TableMark:
    """The columns one of our table writers emits: a leading run, then a trailing one."""

    name: str
    head: tuple[str, ...]
    tail: tuple[str, ...] = ()
    exact: bool = False

    def matches(self, columns: tuple[str, ...]) -> bool:
        """True when ``columns`` are what this writer writes."""
        if self.exact:
            return columns == self.head
        n, m = len(self.head), len(self.tail)
        return (
            len(columns) >= n + m
            and columns[:n] == self.head
            and (m == 0 or columns[-m:] == self.tail)
        )


def table_marks() -> tuple[TableMark, ...]:
    """The tables comgrasp writes (``trials``, ``replay stability/learning/perception``,
    ``ablate``), by their columns."""
    from comgrasp.analysis.trials_schema import COLUMNS, UNIT_RENAMES

    trials = tuple(c.name for c in COLUMNS)
    tidy = tuple(UNIT_RENAMES.get(name, name) for name in trials)
    return (
        TableMark("trials table", trials),
        TableMark("trials table with units", tidy),
        TableMark("ablation table", ("session", "strategy", "stability_config"), TAIL_ABLATION),
        TableMark("Q history", HISTORY_COLUMNS, exact=True),
        TableMark("perception table", DETECTION_COLUMNS, exact=True),
    )


#: ``comgrasp ablate``: the results that close every row.
TAIL_ABLATION: Final = ("differs", "kendall_tau")
#: ``comgrasp replay learning --out``: the Q history, one row per replayed trial.
HISTORY_COLUMNS: Final = (
    "session",
    "trial",
    "state",
    "action",
    "reward",
    "q_before",
    "q_after",
    "logged_q_after",
)
#: ``comgrasp replay perception --out``: one row per detection.
DETECTION_COLUMNS: Final = (
    "session",
    "episode",
    "trial",
    "cluster",
    "status",
    "stage",
    "object_id",
    "true_object_id",
    "fitness",
    "rmse_m",
    "coverage",
    "visible_fraction",
    "symmetric",
    "translation_error_m",
    "rotation_error_deg",
    "selected",
    "recorded_status",
    "bit_exact",
    "reason",
)


def _table_reason(columns: tuple[str, ...], what: str) -> str | None:
    if any(mark.matches(columns) for mark in table_marks()):
        return None
    return f"its {what} is none that comgrasp writes"


def _parquet_reason(path: Path) -> str | None:
    import polars as pl

    try:
        meta = pl.read_parquet_metadata(path)
        columns = tuple(pl.read_parquet_schema(path))
    except Exception:  # polars' read errors share no base; any failure means "not ours"
        return "it is not a readable parquet file"
    if any(key.startswith("comgrasp.") for key in meta):
        return None
    return _table_reason(columns, "parquet schema")


def _csv_reason(path: Path) -> str | None:
    with path.open("rb") as f:
        head = f.read(_HEADER_BYTES)
    line = head.split(b"\n", 1)[0].rstrip(b"\r")
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        return "its header is not UTF-8 text"
    columns = tuple(next(csv.reader(io.StringIO(text)), []))
    return _table_reason(columns, "header")


def _json_reason(path: Path) -> str | None:
    from comgrasp.grasping.knowledge import GRASPS_FORMAT

    if path.stat().st_size > _JSON_BYTES:
        return "it is larger than any grasps file comgrasp writes"
    try:
        values = json.loads(path.read_bytes())
    except ValueError:
        return "it is not JSON"
    if isinstance(values, dict) and values.get("format") == GRASPS_FORMAT:
        return None
    return f"it has no top-level format {GRASPS_FORMAT!r}"


def _rrd_reason(path: Path) -> str | None:
    with path.open("rb") as f:
        head = f.read(4096)
    # file header: magic (4), version (4), options (4); then messages: kind u64, length u64
    if not head.startswith(_RRD_MAGIC) or len(head) < 28:
        return "it is not a rerun recording"
    (length,) = struct.unpack_from("<Q", head, 20)
    store_info = head[28 : 28 + min(length, len(head) - 28)]
    # protobuf: field 1 (string) of the application id, length-prefixed
    if b"\n" + bytes([len(_RRD_APP)]) + _RRD_APP in store_info:
        return None
    return "it is a rerun recording of another application"


_READERS: Final = {
    ".parquet": _parquet_reason,
    ".csv": _csv_reason,
    ".json": _json_reason,
    ".rrd": _rrd_reason,
}


def not_ours(path: Path) -> str | None:
    """Why the existing file ``path`` was not written by comgrasp, or None when it was."""
    if path.is_symlink():
        return "it is a symbolic link"
    if not path.is_file():
        return "it is not a regular file"
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        return f"comgrasp writes no {path.suffix or 'suffix-less'} file"
    try:
        return reader(path)
    except OSError as err:
        return f"it cannot be read ({err.strerror or err})"


__all__ = ["DETECTION_COLUMNS", "HISTORY_COLUMNS", "TableMark", "not_ours", "table_marks"]
