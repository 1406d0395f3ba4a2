"""The trials table: one row per trial, its columns (type, unit, meaning), one row builder and
one validator.

Every producer of trials (the session reader, the legacy-CSV and bag importers, the stability
replay, synthetic tables) builds its rows with :func:`build_row` and every consumer (summary,
learning replay, ablation, audit, CoM, report) reads tables through :func:`validate`, so a
column has one type everywhere. A replayed table (``comgrasp replay stability --out``) is a
trials table plus the :data:`REPLAY_COLUMNS`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import polars as pl

from comgrasp.errors import ImportDataError


@dataclass(frozen=True)
class Column:
    """One column of the trials table: polars type, unit ("" when none) and meaning."""

    name: str
    dtype: type[pl.DataType]
    unit: str
    meaning: str
    required: bool = False


#: The columns of ``Session.trials`` / ``comgrasp trials``, in order.
COLUMNS: Final[tuple[Column, ...]] = (
    Column("session", pl.String, "", "session name (its directory name)"),
    Column("episode", pl.Int64, "", "object placement index (one scene cloud, one candidate set)"),
    Column("trial", pl.Int64, "", "session-wide running trial index from 0", required=True),
    Column("object_id", pl.String, "", "object identifier"),
    Column("strategy", pl.String, "", "'major-axis' or 'grid'"),
    Column("phase", pl.String, "", "'train' or 'validate'"),
    Column("action", pl.Int64, "", "Q-table action slot taken", required=True),
    Column("state_key", pl.String, "", "Q-table state key", required=True),
    Column("grasp_offset", pl.Float64, "m", "major-axis offset of the grasp from the centroid"),
    Column("cell_i", pl.Int64, "", "grid cell index along the object's x axis"),
    Column("cell_j", pl.Int64, "", "grid cell index along the object's y axis"),
    Column("nx", pl.Int64, "", "grid cells along x"),
    Column("ny", pl.Int64, "", "grid cells along y"),
    Column("is_valid", pl.Boolean, "", "candidate passed validation (else penalized)", True),
    Column("invalid_reason", pl.String, "", "why the candidate was invalid"),
    Column("theta_deg", pl.Float64, "deg", "Theta = |dtheta|, absolute pitch change", True),
    Column("z_m", pl.Float64, "m", "Z = |dz|, absolute slip along the gripper axis", True),
    Column("delta_theta_deg", pl.Float64, "deg", "signed pitch change grasp -> lift", True),
    Column("delta_z_m", pl.Float64, "m", "signed slip grasp -> lift", True),
    Column("n_lift", pl.Int64, "points", "in-hand points of the lift cloud (ROI)"),
    Column("drop", pl.Boolean, "", "regime is drop (eq. 4.2)"),
    Column("stable", pl.Boolean, "", "regime is stable (success)"),
    Column("reward", pl.Float64, "reward", "reward of eq. 4.2"),
    Column("q_before", pl.Float64, "reward", "Q(s, a) before the update"),
    Column("q_after", pl.Float64, "reward", "Q(s, a) after the update"),
    Column("start_ns", pl.Int64, "ns", "trial start stamp"),
    Column("end_ns", pl.Int64, "ns", "trial end stamp"),
    Column("epsilon", pl.Float64, "", "exploration rate when the action was chosen"),
    Column("explored", pl.Boolean, "", "the action was a random (exploring) choice"),
    Column("regime", pl.String, "", "'stable', 'unstable', 'drop' or 'invalid'"),
    Column("flag", pl.String, "", "why a metric could not be measured ('' when measured)"),
    Column("valid", pl.Boolean, "", "outcome record: the candidate was valid and executed"),
    Column(
        "status",
        pl.String,
        "",
        "'complete', 'aborted', 'incomplete', 'salvaged'; 'damaged': a written table's row "
        "for a trial left out because its file is missing or damaged (why: detail)",
    ),
    Column("detail", pl.String, "", "free text of the trial's end event"),
    Column("file", pl.String, "", "trial file (or source line) the row comes from"),
)

#: Column name -> polars type (the schema of ``Session.trials``).
SCHEMA: Final[dict[str, type[pl.DataType]]] = {c.name: c.dtype for c in COLUMNS}
#: Columns a table must have to be a trials table.
REQUIRED: Final[tuple[str, ...]] = tuple(c.name for c in COLUMNS if c.required)
#: Values filled into an absent or null column of a table read from a file.
DEFAULTS: Final[dict[str, Any]] = {
    "episode": 0,
    "object_id": "",
    "phase": "train",
    "invalid_reason": "",
    "status": "complete",
}

#: Columns whose nulls :func:`validate` fills with their default.
_FILLED: Final = ("phase", "status", "invalid_reason")
#: Extra columns :func:`validate` adds (null) when absent: the CoM estimate reads them.
_ADDED_EXTRAS: Final = ("grasp_x_obj_m", "grasp_y_obj_m", "grasp_yaw_obj_rad")

#: Well-known extra columns (source-specific, kept when present) and their types.
EXTRA_COLUMNS: Final[tuple[Column, ...]] = (
    Column("grasp_x_obj_m", pl.Float64, "m", "grasp point x in the object frame"),
    Column("grasp_y_obj_m", pl.Float64, "m", "grasp point y in the object frame"),
    Column("grasp_yaw_obj_rad", pl.Float64, "rad", "gripper yaw in the object frame"),
    Column("pitch_true_deg", pl.Float64, "deg", "twin only: physics ground-truth pitch"),
    Column("dz_true_m", pl.Float64, "m", "twin only: ground-truth dz of the held object"),
    Column("com_x_obj_true_m", pl.Float64, "m", "twin only: true CoM x in the perceived frame"),
    Column("com_y_obj_true_m", pl.Float64, "m", "twin only: true CoM y in the perceived frame"),
)

#: Metrics a stability replay recomputes from the clouds.
MEASURED: Final = ("theta_deg", "z_m", "delta_theta_deg", "delta_z_m", "n_lift")
#: Columns a replay derives from the metrics (regime rule and reward, eq. 4.2).
DERIVED: Final = ("drop", "stable", "regime", "reward")
#: What a replayed table adds: the online (logged) value of every replayed column, and
#: replay - online of each numeric one.
REPLAY_COLUMNS: Final[tuple[Column, ...]] = (
    *(
        Column(f"online_{c.name}", c.dtype, c.unit, f"logged online: {c.meaning}")
        for c in COLUMNS
        if c.name in (*MEASURED, *DERIVED, "flag")
    ),
    *(
        Column(f"diff_{c.name}", c.dtype, c.unit, f"replay - online: {c.name}")
        for c in COLUMNS
        if c.name in (*MEASURED, "reward")
    ),
)

_PY: Final[dict[type[pl.DataType], type]] = {
    pl.Int64: int,
    pl.Float64: float,
    pl.Boolean: bool,
    pl.String: str,
}


def describe() -> pl.DataFrame:
    """The schema as a table (name, type, unit, meaning): what the docs and ``help`` show."""
    cols = (*COLUMNS, *EXTRA_COLUMNS, *REPLAY_COLUMNS)
    return pl.DataFrame(
        {
            "name": [c.name for c in cols],
            "type": [c.dtype.__name__ for c in cols],
            "unit": [c.unit for c in cols],
            "meaning": [c.meaning for c in cols],
        }
    )


def coerce(value: Any, dtype: type[pl.DataType]) -> Any:
    """A value in the column's Python type; None when it cannot be (or is a float NaN count)."""
    if value is None or type(value) is _PY[dtype]:
        return value
    try:
        if dtype is pl.Int64:
            if isinstance(value, float) and not math.isfinite(value):
                return None  # an unmeasured count is null, never 0
            return int(value)
        if dtype is pl.Float64:
            return float(value)
        if dtype is pl.Boolean:
            if isinstance(value, str):
                return value.strip().lower() in ("1", "true", "yes")
            return bool(value)
        return str(value)
    except (TypeError, ValueError):
        return None


#: (column, polars type, Python type) in schema order: what :func:`build_row` walks.
_TYPED: Final = tuple((name, dtype, _PY[dtype]) for name, dtype in SCHEMA.items())


def build_row(values: Mapping[str, Any]) -> dict[str, Any]:
    """One trials-table row: every schema column (None when absent) in its Python type."""
    get = values.get
    out = {}
    for name, dtype, py in _TYPED:
        value = get(name)
        if value is not None and type(value) is not py:  # most are typed already
            value = coerce(value, dtype)
        out[name] = value
    return out


def frame(rows: list[dict[str, Any]]) -> pl.DataFrame:
    """Rows built by :func:`build_row` as a table with the schema (empty rows allowed)."""
    if not rows:
        return pl.DataFrame(schema=SCHEMA)
    if all(r.keys() == SCHEMA.keys() for r in rows):  # build_row's rows: taken as they are
        return pl.DataFrame(rows, schema=SCHEMA, orient="row")
    return pl.DataFrame([{c: r.get(c) for c in SCHEMA} for r in rows], schema=SCHEMA, orient="row")


def _known_types() -> dict[str, pl.DataType]:
    cols = (*COLUMNS, *EXTRA_COLUMNS, *REPLAY_COLUMNS)
    return {c.name: c.dtype() for c in cols}


def _cast(col: pl.Series, dtype: pl.DataType) -> pl.Series:
    """Strict cast; a float column cast to an integer one keeps NaN as null (not measured)."""
    if dtype == pl.Int64() and col.dtype in (pl.Float32(), pl.Float64()):
        col = col.fill_nan(None)
    return col.cast(dtype, strict=True)


#: Trial columns whose names lack their unit, and the tidy name ``comgrasp trials --units``
#: exports them under (read back under either name).
UNIT_RENAMES: Final[dict[str, str]] = {"grasp_offset": "grasp_offset_m"}


def validate(df: pl.DataFrame, *, source: str | Path, session: str | None = None) -> pl.DataFrame:
    """Check and normalize a trials table; ImportDataError names the file and the columns.

    Required columns must be present; every known column must cast to its type. Absent
    columns are added (null or :data:`DEFAULTS`), ``session`` is filled from ``session`` or
    the file stem, ``strategy`` from the cell index, a null ``is_valid`` from ``valid`` (else
    True: an executed trial). Non-complete trials without trial/action/state (aborted before
    the choice) are dropped. Sorted by (session, trial).
    """
    path = Path(source)
    renames = {u: c for c, u in UNIT_RENAMES.items() if u in df.columns and c not in df.columns}
    if renames:  # a tidy export reads back as it was written
        df = df.rename(renames)
    missing = [c for c in REQUIRED if c not in df.columns]
    if missing:
        msg = f"not a trials table: missing column(s) {missing} (has {df.columns})"
        raise ImportDataError(msg, path=path)
    casts: list[pl.Series] = []
    wrong: list[str] = []
    for name, dtype in _known_types().items():
        if name not in df.columns:
            continue
        col = df.get_column(name)
        if col.dtype == dtype:
            continue
        try:
            casts.append(_cast(col, dtype))
        except Exception as err:  # polars raises several types; we name the column
            wrong.append(f"{name} ({col.dtype}, expected {dtype}: {type(err).__name__})")
    if wrong:
        msg = f"not a trials table: wrongly typed column(s): {'; '.join(wrong)}"
        raise ImportDataError(msg, path=path)
    out = df.with_columns(casts) if casts else df
    addable = {**SCHEMA, **{c.name: c.dtype for c in EXTRA_COLUMNS if c.name in _ADDED_EXTRAS}}
    adds = [
        pl.lit(DEFAULTS.get(name), dtype=dtype).alias(name)
        for name, dtype in addable.items()
        if name not in out.columns
    ]
    if adds:
        out = out.with_columns(adds)
    default_session = session if session is not None else path.stem
    out = out.with_columns(
        pl.col("session").fill_null(default_session),
        *(pl.col(name).fill_null(DEFAULTS[name]) for name in _FILLED),
    )
    out = out.with_columns(
        pl.when(pl.col("strategy").is_not_null())
        .then(pl.col("strategy"))
        .when(pl.col("cell_i").is_not_null() & (pl.col("cell_i") >= 0))
        .then(pl.lit("grid"))
        .otherwise(pl.lit("major-axis"))
        .alias("strategy")
    )
    out = out.with_columns(pl.col("is_valid").fill_null(pl.col("valid")).fill_null(True))
    key_cols = ("trial", "action", "state_key")
    incomplete = pl.any_horizontal([pl.col(c).is_null() for c in key_cols])
    # aborted or salvaged trials without an action took no part in learning: dropped
    out = out.filter(~(incomplete & (pl.col("status") != "complete")))
    bad = out.filter(incomplete)
    if bad.height:
        nulls = [c for c in key_cols if bad[c].null_count()]
        trials = bad["trial"].drop_nulls().to_list()[:5]
        msg = f"null values in column(s) {nulls} of complete trial(s) {trials or '?'}"
        raise ImportDataError(msg, path=path)
    return out.sort(["session", "trial"], maintain_order=True)


__all__ = [
    "COLUMNS",
    "DEFAULTS",
    "DERIVED",
    "EXTRA_COLUMNS",
    "MEASURED",
    "REPLAY_COLUMNS",
    "REQUIRED",
    "SCHEMA",
    "UNIT_RENAMES",
    "Column",
    "build_row",
    "coerce",
    "describe",
    "frame",
    "validate",
]
