"""Tidy export of trials: one row per trial, one column per variable, units in the names.

Sources are what ``summary`` reads (sessions, folders of sessions, .mcap files, trial tables,
legacy CSV logs); the table keeps every trial (aborted ones included) and the extra columns
of legacy logs. Column meanings are listed in docs/importing.md.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from comgrasp.dataset.legacy_files import is_legacy_csv, read_legacy_csv
from comgrasp.dataset.legacy_log import legacy_trials_table
from comgrasp.dataset.trialset import (
    STATUS_DAMAGED,
    TABLE_SUFFIXES,
    UNIT_RENAMES,
    damaged_rows,
    read_trialset,
    refuse_damaged,
)
from comgrasp.errors import NO_SUCH_PATH, DamagedTrial, ImportDataError


def tidy_trials(table: pl.DataFrame) -> pl.DataFrame:
    """Rename the columns whose names lack their unit (``grasp_offset`` -> ``grasp_offset_m``)."""
    renames = {old: new for old, new in UNIT_RENAMES.items() if old in table.columns and new != old}
    return table.rename(renames) if renames else table


def collect_trials(paths: Iterable[str | Path], *, allow_damaged: bool = False) -> pl.DataFrame:
    """Every trial of every PATH in one table (sessions keep aborted trials).

    Trials whose file is missing or damaged raise
    :class:`~comgrasp.errors.DamagedSessionError` unless ``allow_damaged``; then each is one
    row with status ``damaged`` and the reason in ``detail`` (no metric: NaN)."""
    from comgrasp.dataset.session import open_sessions, sessions_trialset

    frames: list[pl.DataFrame] = []
    missing: list[DamagedTrial] = []
    for item in paths:
        p = Path(item)
        if not p.exists():
            raise ImportDataError(NO_SUCH_PATH, path=p)
        if is_legacy_csv(p):
            frames.append(legacy_trials_table(read_legacy_csv(p)))
        elif p.is_file() and p.suffix.lower() in TABLE_SUFFIXES:
            table = read_trialset(p)
            frames.append(table.trials)
            missing.extend(table.missing)
        else:
            ts = sessions_trialset(open_sessions([p]), allow_damaged=True)
            frames.append(ts.trials)
            missing.extend(ts.missing)
    if not frames:
        raise ImportDataError("no input path given")
    refuse_damaged(missing, allow_damaged=allow_damaged)
    if missing:
        frames.append(damaged_rows(missing))
    return pl.concat(frames, how="diagonal_relaxed")


def write_tidy_trials(
    paths: Iterable[str | Path],
    out: str | Path,
    *,
    units: bool = True,
    allow_damaged: bool = False,
) -> pl.DataFrame:
    """Write the trials of PATHs to ``out`` (.parquet or .csv by suffix); returns the table."""
    target = Path(out)
    suffix = target.suffix.lower()
    if suffix not in TABLE_SUFFIXES:
        raise ImportDataError("output must end in .parquet or .csv", path=target)
    table = collect_trials(paths, allow_damaged=allow_damaged)
    if units:
        table = tidy_trials(table)
    target.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".parquet":
        table.write_parquet(target, compression="zstd", statistics=True)
    else:
        table.write_csv(target)
    return table


@dataclass(frozen=True)
class WrittenTrials:
    """What a written trials table holds: ``trials`` written (the damaged rows apart), from
    ``sessions``; ``missing``: the damaged trials, each as ``session trial N (file)``."""

    trials: int
    sessions: int
    missing: list[str]


def written_trials(table: pl.DataFrame) -> WrittenTrials:
    """Count what :func:`write_tidy_trials` wrote (its rows with status ``damaged`` apart)."""
    if not table.height:
        return WrittenTrials(0, 0, [])
    lost = table.filter(table["status"] == STATUS_DAMAGED)
    items = [f"{r['session']} trial {r['trial']} ({r['file']})" for r in lost.iter_rows(named=True)]
    return WrittenTrials(table.height - lost.height, table["session"].n_unique(), items)


__all__ = ["WrittenTrials", "collect_trials", "tidy_trials", "write_tidy_trials", "written_trials"]
