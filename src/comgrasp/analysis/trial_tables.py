"""Load PATH... arguments (trial tables and session directories) into one checked trials table.

A trial table is what ``comgrasp trials`` writes (.parquet or .csv, one row per trial, the
columns of ``Session.trials``); a session directory is read through
:mod:`comgrasp.analysis.session`. Every source ends in the same polars schema, so the
learning replay, statistics and CoM estimates also serve imported logs.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from comgrasp.errors import ImportDataError, SessionError

#: Columns every trial table must have, with their polars types.
REQUIRED_COLUMNS: dict[str, pl.DataType] = {
    "trial": pl.Int64(),
    "action": pl.Int64(),
    "state_key": pl.String(),
    "is_valid": pl.Boolean(),
    "theta_deg": pl.Float64(),
    "z_m": pl.Float64(),
    "delta_theta_deg": pl.Float64(),
    "delta_z_m": pl.Float64(),
}

#: Optional columns, added as null (or the given default) when a source lacks them.
OPTIONAL_COLUMNS: dict[str, tuple[pl.DataType, Any]] = {
    "session": (pl.String(), None),
    "episode": (pl.Int64(), 0),
    "object_id": (pl.String(), ""),
    "strategy": (pl.String(), None),
    "phase": (pl.String(), "train"),
    "grasp_offset": (pl.Float64(), None),
    "cell_i": (pl.Int64(), None),
    "cell_j": (pl.Int64(), None),
    "nx": (pl.Int64(), None),
    "ny": (pl.Int64(), None),
    "invalid_reason": (pl.String(), ""),
    "n_lift": (pl.Float64(), None),
    "drop": (pl.Boolean(), None),
    "stable": (pl.Boolean(), None),
    "regime": (pl.String(), None),
    "reward": (pl.Float64(), None),
    "q_before": (pl.Float64(), None),
    "q_after": (pl.Float64(), None),
    "epsilon": (pl.Float64(), None),
    "explored": (pl.Boolean(), None),
    "status": (pl.String(), "complete"),
    "grasp_x_obj_m": (pl.Float64(), None),
    "grasp_y_obj_m": (pl.Float64(), None),
    "grasp_yaw_obj_rad": (pl.Float64(), None),
}

TABLE_SUFFIXES = (".parquet", ".csv")

#: Trial statuses that took no (or no whole) part in learning: left out of every analysis.
#: ``incomplete``: the lab ended the trial but a part (action, outcome) never arrived.
SKIPPED_STATUSES = ("aborted", "incomplete")

_log = logging.getLogger("comgrasp.analysis")

#: Trial columns whose names lack their unit, and the tidy name ``comgrasp trials --units``
#: exports them under (read back under either name).
UNIT_RENAMES: dict[str, str] = {"grasp_offset": "grasp_offset_m"}


@dataclass(frozen=True)
class TrialSet:
    """Trials of every PATH plus what the sessions carry beside them.

    ``candidates``: one row per (session, episode, candidate) with ``action``, ``cell_i``,
    ``cell_j``, ``is_valid``, ``invalid_reason`` (None when no source had candidates).
    ``configs`` / ``objects``: the ``comgrasp.config`` / ``comgrasp.object`` dict per session.
    """

    trials: pl.DataFrame
    candidates: pl.DataFrame | None = None
    configs: dict[str, dict[str, Any]] = field(default_factory=dict)
    objects: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: Trials left out and why (also logged as warnings, which the CLI prints).
    notes: tuple[str, ...] = ()


def _incomplete_notes(df: pl.DataFrame, name: str) -> list[str]:
    """One note per incomplete trial of a session (the analysis skips it)."""
    if "status" not in df.columns or df.height == 0:
        return []
    bad = df.filter(pl.col("status") == "incomplete")
    detail = bad["detail"] if "detail" in bad.columns else pl.Series([""] * bad.height)
    return [
        f"{name}: trial {trial} skipped: incomplete ({why or 'parts missing'})"
        for trial, why in zip(bad["trial"].to_list(), detail.to_list(), strict=True)
    ]


def check_columns(
    df: pl.DataFrame, *, source: str | Path, session: str | None = None
) -> pl.DataFrame:
    """Validate and normalize a trials table: required columns present and castable.

    Raises ImportDataError naming the file and every missing or wrongly typed column.
    Adds absent optional columns, fills ``session`` (from ``session`` or the file stem) and
    ``strategy`` (grid when a cell index is present), fills a null ``is_valid`` from ``valid``
    (else True: an executed trial), drops non-complete trials that lack trial/action/state
    (aborted before the choice), and sorts by (session, trial).
    """
    path = Path(source)
    renames = {u: c for c, u in UNIT_RENAMES.items() if u in df.columns and c not in df.columns}
    if renames:  # a tidy export (``comgrasp trials --units``) reads back as it was written
        df = df.rename(renames)
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        msg = f"missing column(s) {missing} (has {df.columns})"
        raise ImportDataError(msg, path=path)
    wanted = {**REQUIRED_COLUMNS, **{k: v[0] for k, v in OPTIONAL_COLUMNS.items()}}
    casts: list[pl.Expr] = []
    wrong: list[str] = []
    for name, dtype in wanted.items():
        if name not in df.columns:
            continue
        col = df.get_column(name)
        if col.dtype == dtype:
            continue
        try:
            col.cast(dtype, strict=True)
        except Exception as err:  # polars raises several types; we name the column
            wrong.append(f"{name} ({col.dtype}, expected {dtype}: {type(err).__name__})")
            continue
        casts.append(pl.col(name).cast(dtype, strict=True))
    if wrong:
        msg = f"wrongly typed column(s): {'; '.join(wrong)}"
        raise ImportDataError(msg, path=path)
    out = df.with_columns(casts) if casts else df
    adds = [
        pl.lit(default, dtype=dtype).alias(name)
        for name, (dtype, default) in OPTIONAL_COLUMNS.items()
        if name not in out.columns
    ]
    if adds:
        out = out.with_columns(adds)
    default_session = session if session is not None else path.stem
    out = out.with_columns(
        pl.col("session").fill_null(default_session),
        pl.col("phase").fill_null("train"),
        pl.col("status").fill_null("complete"),
        pl.col("invalid_reason").fill_null(""),
    )
    out = out.with_columns(
        pl.when(pl.col("strategy").is_not_null())
        .then(pl.col("strategy"))
        .when(pl.col("cell_i").is_not_null() & (pl.col("cell_i") >= 0))
        .then(pl.lit("grid"))
        .otherwise(pl.lit("major-axis"))
        .alias("strategy")
    )
    fill_valid = pl.col("valid") if "valid" in out.columns else pl.lit(None, dtype=pl.Boolean)
    out = out.with_columns(pl.col("is_valid").fill_null(fill_valid).fill_null(True))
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


def has_outcome() -> pl.Expr:
    """Rows that count as executed: not aborted, and with an outcome (or penalized as invalid).

    A trial without any of reward, theta_deg, z_m (null, not NaN: NaN is a measured failure,
    a drop) never finished its measurement and took no part in learning.
    """
    measured = (
        pl.col("reward").is_not_null()
        | pl.col("theta_deg").is_not_null()
        | pl.col("z_m").is_not_null()
        | ~pl.col("is_valid")
    )
    return ~pl.col("status").fill_null("complete").is_in(list(SKIPPED_STATUSES)) & measured


def read_table(path: str | Path) -> pl.DataFrame:
    """Read one .parquet/.csv trials table and check it (ImportDataError names the file)."""
    p = Path(path)
    try:
        if p.suffix == ".parquet":
            df = pl.read_parquet(p)
        elif p.suffix == ".csv":
            df = pl.read_csv(p, infer_schema_length=None)
        else:
            msg = f"not a trials table (expected {TABLE_SUFFIXES})"
            raise ImportDataError(msg, path=p)
    except ImportDataError:
        raise
    except OSError as err:
        raise ImportDataError(f"cannot read: {err}", path=p) from None
    except Exception as err:  # polars' parse errors share no base
        raise ImportDataError(f"cannot parse: {err}", path=p) from None
    return check_columns(df, source=p)


def _candidate_rows(session: Any) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    trials: pl.DataFrame = session.trials
    if trials.height == 0:
        return rows
    firsts = trials.group_by("episode", maintain_order=True).agg(pl.col("trial").min())
    for episode, trial in firsts.iter_rows():
        try:
            cands = session.candidates(int(trial))
        except SessionError:
            continue
        for c in cands:
            rows.append(
                {
                    "session": session.name,
                    "episode": int(episode),
                    "action": int(c.index),
                    "cell_i": int(c.cell_i),
                    "cell_j": int(c.cell_j),
                    "is_valid": bool(c.is_valid),
                    "invalid_reason": str(c.invalid_reason),
                }
            )
    return rows


def _load_sessions(
    paths: Sequence[Path],
) -> tuple[list[pl.DataFrame], list[dict[str, Any]], TrialSet]:
    try:
        from comgrasp.analysis.session import open_sessions  # type: ignore[attr-defined,unused-ignore]
    except ImportError as err:
        msg = f"session directories need comgrasp.analysis.session ({err})"
        raise SessionError(msg, path=paths[0]) from None
    tables: list[pl.DataFrame] = []
    cand_rows: list[dict[str, Any]] = []
    configs: dict[str, dict[str, Any]] = {}
    objects: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    for session in open_sessions(paths):
        notes.extend(_incomplete_notes(session.trials, session.name))
        tables.append(check_columns(session.trials, source=session.path, session=session.name))
        cand_rows.extend(_candidate_rows(session))
        configs[session.name] = dict(session.config)
        objects[session.name] = dict(session.metadata.get("comgrasp.object", {}))
    return tables, cand_rows, TrialSet(pl.DataFrame(), None, configs, objects, tuple(notes))


def _is_legacy_csv(path: Path) -> bool:
    from comgrasp.importers.legacy_csv import is_legacy_csv

    return is_legacy_csv(path)


def _read_legacy(path: Path) -> TrialSet:
    """A legacy per-episode CSV (seed 4.2) mapped in memory, as its import would record it."""
    from comgrasp.importers.legacy_csv import (
        legacy_candidates_table,
        legacy_trials_table,
        read_legacy_csv,
    )

    log = read_legacy_csv(path)
    trials = check_columns(legacy_trials_table(log), source=path, session=log.session)
    return TrialSet(trials, legacy_candidates_table(log), {log.session: dict(log.config)}, {})


def load_trials(paths: Iterable[str | Path]) -> TrialSet:
    """Load every PATH (trial table file, session directory, folder of sessions, .mcap file).

    A ``.csv`` in the legacy per-episode layout (comgrasp.importers.legacy_csv) is mapped
    in memory exactly as ``comgrasp import csv`` would record it.
    """
    path_list = [Path(p) for p in paths]
    if not path_list:
        raise ImportDataError("no input path given")
    tables: list[pl.DataFrame] = []
    cand_rows: list[dict[str, Any]] = []
    configs: dict[str, dict[str, Any]] = {}
    objects: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    for p in path_list:
        if not p.exists():
            raise ImportDataError("no such file or directory", path=p)
        if p.is_file() and p.suffix.lower() == ".csv" and _is_legacy_csv(p):
            legacy = _read_legacy(p)
            tables.append(legacy.trials)
            if legacy.candidates is not None:
                cand_rows.extend(legacy.candidates.to_dicts())
            configs.update(legacy.configs)
            continue
        if p.is_file() and p.suffix in TABLE_SUFFIXES:
            table = read_table(p)
            notes.extend(_incomplete_notes(table, p.stem))
            tables.append(table)
            continue
        t, c, extra = _load_sessions([p])
        tables.extend(t)
        cand_rows.extend(c)
        configs.update(extra.configs)
        objects.update(extra.objects)
        notes.extend(extra.notes)
    if not tables:
        raise ImportDataError("no trials found", path=path_list[0])
    trials = pl.concat(tables, how="diagonal_relaxed")
    candidates = pl.DataFrame(cand_rows) if cand_rows else None
    for note in notes:
        _log.warning("note: %s", note)
    return TrialSet(trials, candidates, configs, objects, tuple(notes))


def synthetic_trials(
    rng: np.random.Generator,
    *,
    n_trials: int = 25,
    strategy: str = "major-axis",
    session: str = "synthetic",
    com_m: tuple[float, float] = (0.01, 0.0),
    offsets_m: tuple[float, ...] = (-0.04, -0.02, 0.0, 0.02, 0.04),
    valid_actions: tuple[int, ...] = (0, 1, 2, 3, 4),
    grid_shape: tuple[int, int] = (4, 3),
    cell_m: float = 0.025,
    invalid_cells: tuple[tuple[int, int], ...] = (),
    k_deg_per_m: float = 400.0,
    noise_deg: float = 0.5,
    n_validate: int = 0,
) -> pl.DataFrame:
    """A trials table with the reader's schema from a simple gravity-torque model.

    Signed pitch = k (c - p) . x_g + noise; the logged reward, regime and Q come from this
    package's reward and Q-learning code (seed constants, alpha 0.05, gamma 0.95), so the
    table looks like a twin session. For tests, benchmarks and examples.
    """
    from comgrasp.analysis.qlearning import QTable
    from comgrasp.analysis.reward import compute_reward
    from comgrasp.grasping.state_keys import GRID_ACTION_SLOT, grid_key, major_axis_key

    rows: list[dict[str, Any]] = []
    table = QTable()
    nx, ny = grid_shape
    cells = [(i, j) for i in range(nx) for j in range(ny)]
    for t in range(n_trials + n_validate):
        phase = "train" if t < n_trials else "validate"
        row: dict[str, Any] = {"session": session, "episode": 0, "trial": t, "phase": phase}
        row.update(object_id="synthetic_object", strategy=strategy, status="complete")
        if strategy == "grid":
            i, j = cells[t % len(cells)] if phase == "train" else cells[0]
            yaw = 0.0 if (t // len(cells)) % 2 == 0 else math.pi / 2
            px = (i - (nx - 1) / 2) * cell_m + rng.uniform(-0.4, 0.4) * cell_m
            py = (j - (ny - 1) / 2) * cell_m + rng.uniform(-0.4, 0.4) * cell_m
            state = grid_key("synthetic_object", 0.0, i, j, nx, ny)
            slot = GRID_ACTION_SLOT
            valid = (i, j) not in invalid_cells
            lever = (com_m[0] - px) * math.cos(yaw) + (com_m[1] - py) * math.sin(yaw)
            row.update(cell_i=i, cell_j=j, nx=nx, ny=ny, grasp_offset=None)
            row.update(grasp_x_obj_m=px, grasp_y_obj_m=py, grasp_yaw_obj_rad=yaw)
        else:
            slot = valid_actions[t % len(valid_actions)] if phase == "train" else valid_actions[0]
            state = major_axis_key("synthetic_object", 0.0)
            valid = True
            lever = com_m[0] - offsets_m[slot]
            row.update(cell_i=None, cell_j=None, nx=None, ny=None, grasp_offset=offsets_m[slot])
        pitch = float(np.clip(k_deg_per_m * lever + rng.normal(0.0, noise_deg), -90.0, 90.0))
        dz = float(abs(pitch) * 2e-4 * rng.uniform(0.5, 1.5) + rng.normal(0.0, 2e-4))
        n_lift = 5000
        if not valid:
            pitch, dz, n_lift = math.nan, math.nan, 0
        elif abs(pitch) > 60.0 and rng.random() < 0.5:
            pitch, dz, n_lift = math.nan, math.nan, 100
        reward, regime = compute_reward(abs(pitch), abs(dz), n_lift=n_lift, is_valid=valid)
        before, after = table.update(state, slot, reward)
        row.update(
            action=slot, state_key=state, is_valid=valid, invalid_reason="" if valid else "ik"
        )
        row.update(theta_deg=abs(pitch), z_m=abs(dz), delta_theta_deg=pitch, delta_z_m=dz)
        row.update(
            n_lift=float(n_lift), regime=regime, reward=reward, q_before=before, q_after=after
        )
        row.update(drop=regime == "drop", stable=regime == "stable")
        rows.append(row)
    return check_columns(pl.DataFrame(rows, infer_schema_length=None), source=f"<{session}>")


__all__ = [
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "SKIPPED_STATUSES",
    "TABLE_SUFFIXES",
    "UNIT_RENAMES",
    "TrialSet",
    "check_columns",
    "has_outcome",
    "load_trials",
    "read_table",
    "synthetic_trials",
]
