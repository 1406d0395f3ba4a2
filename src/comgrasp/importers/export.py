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

from comgrasp.dataset.loader import load
from comgrasp.dataset.trialset import (
    STATUS_DAMAGED,
    UNIT_RENAMES,
    table_target,
    trialset_metadata,
    with_missing_rows,
    write_frame,
)


def tidy_trials(table: pl.DataFrame) -> pl.DataFrame:
    """Rename the columns whose names lack their unit (``grasp_offset`` -> ``grasp_offset_m``)."""
    renames = {old: new for old, new in UNIT_RENAMES.items() if old in table.columns and new != old}
    return table.rename(renames) if renames else table


def write_tidy_trials(
    paths: Iterable[str | Path],
    out: str | Path,
    *,
    units: bool = True,
    allow_damaged: bool = False,
) -> pl.DataFrame:
    """Write the trials of PATHs to ``out`` (.parquet or .csv by suffix; a parquet file carries
    the configs, objects and candidates as every trials table does); returns the table.

    Trials whose file is missing or damaged raise
    :class:`~comgrasp.errors.DamagedSessionError` unless ``allow_damaged``; then each is one
    row with status ``damaged`` and the reason in ``detail`` (no metric: NaN)."""
    target = table_target(out)
    ts = load(paths, allow_damaged=allow_damaged, checked=False)
    table = with_missing_rows(ts)
    if units:
        table = tidy_trials(table)
    write_frame(table, target, metadata=trialset_metadata(ts))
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


__all__ = ["WrittenTrials", "tidy_trials", "write_tidy_trials", "written_trials"]
