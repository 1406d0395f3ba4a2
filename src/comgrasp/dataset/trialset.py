"""The TrialSet: a checked trials table with what its sessions carry beside it, and its one
reader and one writer.

A trials table file is what ``comgrasp trials`` and ``comgrasp replay stability --out`` write
(.parquet or .csv, one row per trial, the columns of :mod:`comgrasp.dataset.schema`); a
parquet file always carries the configs, objects and candidates too. Every source ends in
the same polars schema (:mod:`comgrasp.dataset.loader` reads them all), so the learning
replay, statistics and CoM estimates also serve imported logs.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl

from comgrasp.dataset.flags import FLAG_UNREADABLE
from comgrasp.dataset.schema import (
    DEFAULTS,
    MEASURED,
    REQUIRED,
    SCHEMA,
    UNIT_RENAMES,
    build_row,
    frame,
    validate,
)
from comgrasp.errors import (
    DamagedSessionError,
    DamagedTrial,
    ImportDataError,
)
from comgrasp.wellknown import TABLE_SUFFIXES

#: Columns every trial table must have, with their polars types (see trials_schema).
REQUIRED_COLUMNS: dict[str, pl.DataType] = {n: SCHEMA[n]() for n in REQUIRED}

#: Other columns of the schema, added as null (or their default) when a source lacks them.
OPTIONAL_COLUMNS: dict[str, tuple[pl.DataType, Any]] = {
    n: (t(), DEFAULTS.get(n)) for n, t in SCHEMA.items() if n not in REQUIRED
}

#: Status of a written table's row standing for a trial whose file is missing or damaged
#: (left out at the user's request): ``detail`` says why, ``flag`` is ``unreadable``.
STATUS_DAMAGED = "damaged"

#: Trial statuses that took no (or no whole) part in learning: left out of every analysis.
#: ``incomplete``: the lab ended the trial but a part (action, outcome) never arrived.
SKIPPED_STATUSES = ("aborted", "incomplete", STATUS_DAMAGED)

_log = logging.getLogger("comgrasp.analysis")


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
    #: Trials left out because their file is missing or damaged (only where the caller
    #: allowed it, ``allow_damaged=True``): file, trial and reason of each.
    missing: tuple[DamagedTrial, ...] = ()
    #: The paths the trials were read from (a stability sweep re-opens them for the clouds).
    sources: tuple[Path, ...] = ()

    def __repr__(self) -> str:
        """One line: how many trials of how many sessions, and what is missing."""
        names = (
            self.trials.get_column("session").unique(maintain_order=True).to_list()
            if "session" in self.trials.columns
            else []
        )
        shown = ", ".join(str(n) for n in names[:3]) + (", ..." if len(names) > 3 else "")
        lost = f"; {len(self.missing)} trial(s) missing (damaged files)" if self.missing else ""
        return (
            f"<TrialSet: {self.trials.height} trials of {len(names)} session(s)"
            f"{f' ({shown})' if shown else ''}{lost}>"
        )


def as_paths(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> list[Path]:
    """One path (str or Path) or several as a list of Paths: ``load_trials("sessions/x")``
    must not read the string as a sequence of one-letter paths."""
    if isinstance(paths, str | os.PathLike):
        return [Path(paths)]
    return [Path(p) for p in paths]


def refuse_damaged(missing: Sequence[DamagedTrial], *, allow_damaged: bool) -> None:
    """The one rule: trials with a missing or damaged file stop an analysis (a
    :class:`~comgrasp.errors.DamagedSessionError` naming each) unless the caller allowed
    leaving them out; then each is logged as a warning and the result lists them."""
    if not missing:
        return
    if not allow_damaged:
        raise DamagedSessionError(missing)
    for item in missing:
        _log.warning("left out: %s", item.line())


def missing_item(m: DamagedTrial) -> str:
    """``SESSION trial N (FILE)``: one missing trial as every output names it."""
    return f"{m.session} trial {'?' if m.trial is None else m.trial} ({m.file.name})"


def missing_note(missing: Sequence[DamagedTrial] | Sequence[str]) -> str:
    """The sentence every output carries when trials were left out ("" when none): how
    many, and which (session, trial, file; or the items as :func:`missing_item` gives
    them), so no one takes the numbers for all trials."""
    if not missing:
        return ""
    items = [m if isinstance(m, str) else missing_item(m) for m in missing]
    n = len(items)
    which = (
        f"{n} trials left out because their files are"
        if n > 1
        else "1 trial left out because its file is"
    )
    return f"missing trials: {which} missing or damaged: {'; '.join(items)}"


def without_trials(trials: pl.DataFrame, missing: Sequence[DamagedTrial]) -> pl.DataFrame:
    """``trials`` without the rows of the ``missing`` trials (matched by session and file)."""
    if not missing or trials.height == 0 or "file" not in trials.columns:
        return trials
    drop = pl.DataFrame(
        {"session": [m.session for m in missing], "file": [m.file.name for m in missing]},
        schema={"session": pl.String, "file": pl.String},
    )
    return trials.join(drop, on=["session", "file"], how="anti", nulls_equal=False)


def damaged_rows(missing: Sequence[DamagedTrial]) -> pl.DataFrame:
    """One trials-table row per missing trial, as a written table carries them: status
    ``damaged``, the reason in ``detail``, flag ``unreadable`` and every metric NaN (not
    measured), so pandas and polars users see what is missing and why."""
    rows = []
    for m in missing:
        row = build_row(
            {
                "session": m.session,
                "trial": m.trial,
                "status": STATUS_DAMAGED,
                "detail": m.reason,
                "flag": FLAG_UNREADABLE,
                "file": m.file.name,
            }
        )
        row.update({n: math.nan for n in MEASURED if SCHEMA[n] is pl.Float64})
        rows.append(row)
    return frame(rows)


def _split_damaged(df: pl.DataFrame, path: Path) -> tuple[pl.DataFrame, tuple[DamagedTrial, ...]]:
    """A read table's rows of missing trials (status ``damaged``) apart from the others."""
    if "status" not in df.columns or df.get_column("status").dtype != pl.String:
        return df, ()
    hit = pl.col("status") == STATUS_DAMAGED
    bad = df.filter(hit)
    if bad.height == 0:
        return df, ()
    out = []
    for row in bad.iter_rows(named=True):
        trial = row.get("trial")
        session = str(row.get("session") or path.stem)
        out.append(
            DamagedTrial(
                session,
                Path(session) / str(row.get("file") or "?"),  # the session's file, as named
                None if trial is None else int(trial),
                str(row.get("detail") or "file missing or damaged"),
            )
        )
    return df.filter(~hit.fill_null(False)), tuple(out)


def incomplete_notes(df: pl.DataFrame, name: str) -> list[str]:
    """One note per incomplete trial of a session (the analysis skips it)."""
    if "status" not in df.columns or df.height == 0:
        return []
    bad = df.filter(pl.col("status") == "incomplete")
    detail = bad["detail"] if "detail" in bad.columns else pl.Series([""] * bad.height)
    return [
        f"{name}: trial {trial} skipped: incomplete ({why or 'parts missing'})"
        for trial, why in zip(bad["trial"].to_list(), detail.to_list(), strict=True)
    ]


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


#: Key of a parquet trials table's file metadata holding what the sessions carry beside
#: their trials (configs, objects, candidates), so a table file reads back as its sessions.
PARQUET_TRIALSET_KEY = "comgrasp.trialset"


def _metadata_json(ts: TrialSet) -> str:
    cands = None if ts.candidates is None else ts.candidates.to_dicts()
    payload = {"configs": ts.configs, "objects": ts.objects, "candidates": cands}
    return json.dumps(payload, sort_keys=True, allow_nan=True, default=str)


def _from_metadata(text: str | None, path: Path) -> tuple[Any, dict[str, Any], dict[str, Any]]:
    if not text:
        return None, {}, {}
    try:
        payload = json.loads(text)
        configs = {str(k): dict(v) for k, v in dict(payload.get("configs") or {}).items()}
        objects = {str(k): dict(v) for k, v in dict(payload.get("objects") or {}).items()}
        rows = payload.get("candidates")
        cands = pl.DataFrame(rows, infer_schema_length=None) if rows else None
    except (ValueError, TypeError, AttributeError) as err:
        msg = f"unreadable {PARQUET_TRIALSET_KEY} metadata ({type(err).__name__})"
        raise ImportDataError(msg, path=path) from None
    return cands, configs, objects


def table_target(out: str | Path) -> Path:
    """``out`` as a table file's path, refused (one line naming it) unless .parquet or .csv:
    checked before any work, so a wrong name costs nothing."""
    target = Path(out)
    if target.suffix.lower() not in TABLE_SUFFIXES:
        raise ImportDataError(f"output must end in {' or '.join(TABLE_SUFFIXES)}", path=target)
    return target


def write_frame(
    table: pl.DataFrame, out: str | Path, *, metadata: Mapping[str, str] | None = None
) -> Path:
    """The one table writer: .parquet (zstd, statistics, ``metadata`` as file metadata) or
    .csv (full float precision) by suffix, with deterministic bytes."""
    target = table_target(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    if target.suffix.lower() == ".parquet":
        table.write_parquet(
            target, compression="zstd", statistics=True, metadata=dict(metadata or {}) or None
        )
    else:
        table.write_csv(target, float_precision=None)
    return target


def write_trialset(ts: TrialSet, out: str | Path) -> Path:
    """Write a trials table by suffix with deterministic bytes; a parquet file also carries
    the configs, objects and candidates (a .csv holds the rows only: its readers fall back
    on the seed's constants)."""
    return write_frame(with_missing_rows(ts), out, metadata=trialset_metadata(ts))


def with_missing_rows(ts: TrialSet) -> pl.DataFrame:
    """The trials with one row per trial left out (status ``damaged``): what a table file
    holds, so the trials left out travel with it."""
    if not ts.missing:
        return ts.trials
    trials = pl.concat([ts.trials, damaged_rows(ts.missing)], how="diagonal_relaxed")
    return trials.sort(["session", "trial"], nulls_last=True, maintain_order=True)


def trialset_metadata(ts: TrialSet) -> dict[str, str]:
    """The parquet file metadata of a trials table: configs, objects and candidates."""
    return {PARQUET_TRIALSET_KEY: _metadata_json(ts)}


def read_trialset(path: str | Path) -> TrialSet:
    """Read one .parquet/.csv trials table, checked, with what its file metadata carries.

    Rows of trials the table's writer left out (status ``damaged``) come back as
    ``missing``, not as trials."""
    p = Path(path)
    meta: str | None = None
    try:
        if p.suffix == ".parquet":
            df = pl.read_parquet(p)
            meta = pl.read_parquet_metadata(p).get(PARQUET_TRIALSET_KEY)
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
    cands, configs, objects = _from_metadata(meta, p)
    df, missing = _split_damaged(df, p)
    return TrialSet(validate(df, source=p), cands, configs, objects, missing=missing)


__all__ = [
    "OPTIONAL_COLUMNS",
    "PARQUET_TRIALSET_KEY",
    "REQUIRED_COLUMNS",
    "SKIPPED_STATUSES",
    "STATUS_DAMAGED",
    "TABLE_SUFFIXES",
    "UNIT_RENAMES",
    "TrialSet",
    "as_paths",
    "damaged_rows",
    "has_outcome",
    "incomplete_notes",
    "missing_item",
    "missing_note",
    "read_trialset",
    "refuse_damaged",
    "table_target",
    "trialset_metadata",
    "with_missing_rows",
    "without_trials",
    "write_frame",
    "write_trialset",
]
