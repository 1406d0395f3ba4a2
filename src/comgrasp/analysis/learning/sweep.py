"""The full ablation: stability configurations x reward constants x learning parameters.

Answers "had SOR used k = 16 and RANSAC a 5 mm threshold, which grasp would the robot have
learned?": the clouds are measured once per distinct stability configuration (on local
processes or a Dask cluster, through the on-disk cache of
:mod:`comgrasp.analysis.stability.measure_cache`), each configuration's re-measured trials
then run the vectorized reward / Q-learning sweep of
:mod:`comgrasp.analysis.learning.ablation`, and every row is
compared with the recorded baseline (recorded metrics, constants, alpha and gamma): a*
changed, Kendall tau of the ranking.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Unpack

import polars as pl

from comgrasp.analysis.learning.ablation import AblationGrid, ablate_trialset
from comgrasp.analysis.stability.replay_options import MEASURE_KEYS, MeasureOptions, check_options
from comgrasp.assignments import split_assignments
from comgrasp.dataset.loader import load
from comgrasp.dataset.schema import validate
from comgrasp.dataset.session import open_sessions
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.stability_params import StabilityParams, field_names
from comgrasp.dataset.trialset import (
    TABLE_SUFFIXES,
    TrialSet,
    as_paths,
    missing_item,
    refuse_damaged,
    without_trials,
)
from comgrasp.errors import DamagedTrial, ReplayError
from comgrasp.progress_types import LabelDoneTotalProgress


@dataclass(frozen=True)
class StabilityGrid:
    """Stability parameters to sweep, ``{name: (raw values...)}``; empty: the recorded ones."""

    values: Mapping[str, tuple[str, ...]]

    @classmethod
    def parse(cls, items: Sequence[str]) -> StabilityGrid:
        """``NAME=V1,V2`` items; ValueError naming an unknown name or a bad value."""
        raw = split_assignments(items, known=field_names(), what="stability")
        values = {
            n: tuple(dict.fromkeys(v.strip() for v in t.split(",") if v.strip()))
            for n, t in raw.items()
        }
        for name, vals in values.items():
            if not vals:
                msg = f"stability parameter {name} needs at least one value"
                raise ValueError(msg)
        grid = cls(values)
        grid.configurations(StabilityParams())  # domain check of every value
        return grid

    @property
    def size(self) -> int:
        """Number of stability configurations."""
        n = 1
        for vals in self.values.values():
            n *= len(vals)
        return n

    def configurations(self, base: StabilityParams) -> list[StabilityParams]:
        """Every combination applied to ``base``, in sweep order (ValueError names the value)."""
        names = list(self.values)
        out: list[StabilityParams] = []
        for combo in itertools.product(*(self.values[n] for n in names)):
            pairs = [f"{n}={v}" for n, v in zip(names, combo, strict=True)]
            out.append(base.replace_from_strings(pairs))
        return out


def _same_stability(configs: Mapping[str, SessionConfig]) -> StabilityParams:
    """The one recorded stability configuration; ReplayError naming what differs."""
    items = sorted(configs.items())
    first_name, first = items[0]
    for name, cfg in items[1:]:
        a, b = first.stability.to_dict(), cfg.stability.to_dict()
        differ = [k for k in a if a[k] != b[k]]
        if differ:
            shown = ", ".join(f"{k} ({first_name}: {a[k]}, {name}: {b[k]})" for k in differ)
            msg = f"sessions recorded with different stability parameters: {shown}"
            raise ReplayError(msg)
    return first.stability


def _stability_columns(frame: pl.DataFrame, index: int, params: StabilityParams) -> pl.DataFrame:
    cols = [pl.lit(index, dtype=pl.Int64).alias("stability_config")]
    cols += [pl.lit(v).alias(k) for k, v in params.to_dict().items()]
    return frame.with_columns(cols)


def _sweep_grids(
    grid: AblationGrid | None,
    stability: StabilityGrid | Sequence[str] | str | None,
    alpha: str | Sequence[float] | None,
    gamma: str | Sequence[float] | None,
    reward: Sequence[str] | str,
) -> tuple[AblationGrid, StabilityGrid | None]:
    """The two grids from either objects or the CLI's strings (one grammar for both)."""
    try:
        if grid is None:
            grid = AblationGrid.parse(alpha=alpha, gamma=gamma, reward=reward or None)
        elif alpha is not None or gamma is not None or reward:
            msg = "give either grid= or alpha/gamma/reward strings, not both"
            raise ReplayError(msg)
        if isinstance(stability, str):
            stability = [stability]
        if stability is not None and not isinstance(stability, StabilityGrid):
            stability = StabilityGrid.parse(list(stability))
    except ValueError as err:
        raise ReplayError(str(err)) from None
    return grid, stability


def _with_missing(frame: pl.DataFrame, missing: Sequence[DamagedTrial]) -> pl.DataFrame:
    """A ``missing_trials`` column (the trials left out of each session, as
    ``SESSION trial N (FILE)`` joined by "; ", "" for none) when any trial was left out; the
    column is absent otherwise."""
    if not missing or not frame.height:
        return frame
    by_session: dict[str, list[str]] = {}
    for m in missing:
        by_session.setdefault(m.session, []).append(missing_item(m))
    text = {k: "; ".join(v) for k, v in by_session.items()}
    col = pl.col("session").replace_strict(text, default="", return_dtype=pl.String)
    return frame.with_columns(col.alias("missing_trials"))


def ablate(
    source: TrialSet | str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    grid: AblationGrid | None = None,
    stability: StabilityGrid | Sequence[str] | str | None = None,
    *,
    alpha: str | Sequence[float] | None = None,
    gamma: str | Sequence[float] | None = None,
    reward: Sequence[str] | str = (),
    progress: LabelDoneTotalProgress | None = None,
    timings: dict[str, float] | None = None,
    allow_damaged: bool = False,
    **measure: Unpack[MeasureOptions],
) -> pl.DataFrame:
    """One row per (session, stability configuration, reward/learning configuration).

    ``source``: a TrialSet (``load``), one path or several. The sweep is ``grid`` and
    ``stability``, or the strings of ``comgrasp ablate``: ``alpha="0.01,0.05"``,
    ``reward=["r_drop=-500,-1000"]``, ``stability=["sor_k=8,16"]``.

    Columns: every swept parameter (alpha, gamma, each reward constant, each stability
    parameter), ``stability_config``, the best action (or cell) and its Q, the recorded
    baseline's, ``differs`` (a* changed) and ``kendall_tau`` (ranking vs recorded). Without
    stability values the recorded metrics are used (tables accepted); with them the clouds
    of every session are re-measured (session directories only, all recorded with the same
    stability parameters), where ``measure`` says
    (:class:`~comgrasp.analysis.stability.replay_options.MeasureOptions`: ``workers``,
    ``scheduler``, ``cache``; the scheduler also runs the learning sweep of recorded metrics).
    ``timings`` (if given) accumulates seconds per phase: ``load``,
    ``measure`` (cache look-ups included), ``sweep``. Trials whose file is missing or
    damaged raise :class:`~comgrasp.errors.DamagedSessionError` unless ``allow_damaged``
    (or the TrialSet already left them out); then a ``missing_trials`` column names them.
    """
    check_options("ablate", measure, MEASURE_KEYS)
    grid, stability = _sweep_grids(grid, stability, alpha, gamma, reward)
    clock = timings if timings is not None else {}
    t0 = time.perf_counter()
    if isinstance(source, TrialSet):
        recorded = source
        allow_damaged = allow_damaged or bool(source.missing)
        paths: list[Path] = list(source.sources)
    else:
        paths = as_paths(source)
        recorded = load(paths, allow_damaged=allow_damaged)
    names = recorded.trials.get_column("session").unique(maintain_order=True).to_list()
    configs = {
        str(n): SessionConfig.from_mapping(recorded.configs.get(str(n)), source=f"session {n}")
        for n in names
    }
    _tick(clock, "load", t0)
    if stability is None or not stability.values:
        t0 = time.perf_counter()
        frame = ablate_trialset(recorded, grid, scheduler=measure.get("scheduler"))
        _tick(clock, "sweep", t0)
        if not frame.height:
            return frame
        parts = [
            _stability_columns(frame.filter(pl.col("session") == n), 0, configs[str(n)].stability)
            for n in names
        ]
        return _with_missing(_ordered(pl.concat(parts, how="diagonal_relaxed")), recorded.missing)
    if not paths:
        msg = "a stability sweep re-measures clouds: give session directories (this TrialSet "
        msg += "does not say where it was read from)"
        raise ReplayError(msg)
    for p in paths:
        path = Path(p)
        if path.is_file() and path.suffix.lower() in TABLE_SUFFIXES:
            msg = f"{path}: a trials table holds no clouds; --stability needs session directories"
            raise ReplayError(msg)
    base = _same_stability(configs)
    try:
        variants = stability.configurations(base)
    except ValueError as err:
        raise ReplayError(f"--stability: {err}") from None
    # the measuring code brings numba and scipy: imported only by the calls that measure
    from comgrasp.analysis.stability.replay import replay_sessions

    t0 = time.perf_counter()
    sessions = open_sessions(paths)
    _tick(clock, "load", t0)
    opened = [d for s in sessions for d in s.damaged]
    refuse_damaged(opened, allow_damaged=allow_damaged)
    skip = [str(d.file) for d in opened]
    missing: dict[tuple[str, str], DamagedTrial] = {(d.session, str(d.file)): d for d in opened}
    missing.update({(d.session, str(d.file)): d for d in recorded.missing})
    frames: list[pl.DataFrame] = []
    done_tables: dict[StabilityParams, pl.DataFrame] = {}  # "0.003" and "3e-3": one pass
    for index, params in enumerate(variants):
        cfgs = [configs[s.name].replace(stability=params) for s in sessions]

        def measured(done: int, total: int, i: int = index) -> None:
            if progress is not None:
                progress(f"measuring stability configuration {i + 1}/{len(variants)}", done, total)

        t0 = time.perf_counter()
        table = done_tables.get(params)
        if table is None:
            found: list[DamagedTrial] = []
            table = replay_sessions(
                sessions,
                configs=cfgs,
                skip=skip,
                damaged=found.append,
                progress=measured,
                **measure,
            )
            refuse_damaged(found, allow_damaged=allow_damaged)
            missing.update({(d.session, str(d.file)): d for d in found})
            skip.extend(str(d.file) for d in found)  # read once, named once
            table = done_tables[params] = without_trials(table, list(missing.values()))
        _tick(clock, "measure", t0)
        t0 = time.perf_counter()
        trials = validate(table, source=Path(paths[0]))
        remeasured = TrialSet(
            trials,
            recorded.candidates,
            {s.name: c.to_dict() for s, c in zip(sessions, cfgs, strict=True)},
            recorded.objects,
        )
        # the baseline without exactly the trials the re-measurement lacks
        baseline = replace(recorded, trials=without_trials(recorded.trials, list(missing.values())))
        frame = ablate_trialset(remeasured, grid, baseline=baseline)
        frames.append(_stability_columns(frame, index, params))
        _tick(clock, "sweep", t0)
        if progress is not None:
            progress("sweeping", index + 1, len(variants))
    lost = sorted(missing.values(), key=lambda d: (d.session, d.trial or -1, str(d.file)))
    return _with_missing(_ordered(pl.concat(frames, how="diagonal_relaxed")), lost)


def _tick(clock: dict[str, float], phase: str, start: float) -> None:
    clock[phase] = clock.get(phase, 0.0) + time.perf_counter() - start


def _ordered(frame: pl.DataFrame) -> pl.DataFrame:
    """Parameters first (session, stability, learning, reward), then the results."""
    lead = ["session", "strategy", "stability_config", *field_names(), "config"]
    lead = [c for c in lead if c in frame.columns]
    return frame.select([*lead, *(c for c in frame.columns if c not in lead)])


def ablation_summary(frame: pl.DataFrame) -> dict[str, Any]:
    """What the CLI prints: rows, configurations, how often a* changed and, when the table has
    a ``missing_trials`` column, the trials left out (one item per trial, in order; else None).
    """
    changed = int(frame["differs"].sum()) if frame.height else 0
    missing: list[str] | None = None
    if "missing_trials" in frame.columns:
        texts = frame.get_column("missing_trials").unique(maintain_order=True).to_list()
        missing = [item for text in texts if text for item in str(text).split("; ")]
    return {"rows": frame.height, "changed": changed, "missing": missing}


__all__ = ["StabilityGrid", "ablate", "ablation_summary"]
