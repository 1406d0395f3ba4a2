"""The one loader: PATH arguments (sessions, folders of sessions, trial files, trials tables,
legacy CSV logs) into one checked :class:`~comgrasp.dataset.trialset.TrialSet`.

Every reader of trials goes through :func:`load` (paths) or :func:`load_sessions` (sessions
already open), so a session directory, a written table and a legacy log are read alike, and
a ``reward`` override recomputes the outcomes the same way everywhere.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import polars as pl

from comgrasp.dataset.legacy_files import is_legacy_csv, read_legacy_csv
from comgrasp.dataset.legacy_log import legacy_candidates_table, legacy_trials_table
from comgrasp.dataset.outcomes import derive_outcomes
from comgrasp.dataset.schema import validate
from comgrasp.dataset.session import Session, empty_trials, open_sessions
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.trialset import (
    TrialSet,
    as_paths,
    incomplete_notes,
    read_trialset,
    refuse_damaged,
    without_trials,
)
from comgrasp.errors import NO_SUCH_PATH, ImportDataError, SessionError
from comgrasp.wellknown import TABLE_SUFFIXES

_log = logging.getLogger("comgrasp.analysis")


def _candidate_rows(session: Any) -> list[dict[str, Any]]:
    """The candidate set of each episode, from the first of its trial files (in trial order)
    that is not damaged and carries one: the set is latched, so every file of an episode
    holds a copy. A file found damaged on the way is named in ``session.damaged``."""
    rows: list[dict[str, Any]] = []
    trials: pl.DataFrame = session.trials
    if trials.height == 0:
        return rows
    known = trials.filter(pl.col("episode").is_not_null() & pl.col("trial").is_not_null())
    by_episode = known.sort("trial").group_by("episode", maintain_order=True).agg(pl.col("trial"))
    for episode, episode_trials in by_episode.iter_rows():
        cands = None
        for trial in episode_trials:
            if _is_damaged(session, int(trial)):
                continue
            try:
                cands = session.candidates(int(trial))
            except SessionError:  # damaged (the session names it from now on), or none
                continue  # logged in this file: the next file of the episode holds a copy
            break
        for c in cands or ():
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


def _is_damaged(session: Any, trial: int) -> bool:
    """Whether the file of ``trial`` is one of the session's damaged ones (read last, never
    for what the intact files hold)."""
    damaged = {d.file for d in getattr(session, "damaged", ())}
    if not damaged:
        return False
    try:
        return bool(session.trial_file(trial).path in damaged)
    except SessionError:
        return True


def _session_extras(sessions: Sequence[Session]) -> TrialSet:
    """What opened sessions carry beside their trials (candidates, configs, objects); the
    ``trials`` of the result is empty."""
    cand_rows: list[dict[str, Any]] = []
    configs: dict[str, dict[str, Any]] = {}
    objects: dict[str, dict[str, Any]] = {}
    for session in sessions:
        cand_rows.extend(_candidate_rows(session))
        configs[session.name] = dict(session.config)
        objects[session.name] = dict(session.metadata.get("comgrasp.object", {}))
    candidates = pl.DataFrame(cand_rows) if cand_rows else None
    return TrialSet(pl.DataFrame(), candidates, configs, objects)


def load_sessions(sessions: Sequence[Session]) -> TrialSet:
    """Opened sessions as one checked TrialSet (trials, candidates, configs, objects).

    The trials of damaged files (``Session.damaged``) are left out and listed in
    ``missing``; whether that is allowed is the caller's to decide
    (:func:`refuse_damaged`)."""
    extras = _session_extras(sessions)  # reading the candidates may find damage: first
    missing = tuple(d for s in sessions for d in getattr(s, "damaged", ()))
    tables = [
        validate(without_trials(s.trials, getattr(s, "damaged", ())), source=s.path, session=s.name)
        for s in sessions
    ]
    trials = pl.concat(tables, how="diagonal_relaxed") if tables else pl.DataFrame()
    notes = tuple(n for s in sessions for n in incomplete_notes(s.trials, s.name))
    return replace(extras, trials=trials, notes=notes, missing=missing)


def _read_legacy(path: Path, *, checked: bool) -> TrialSet:
    """A legacy per-episode CSV (seed 4.2) mapped in memory, as its import would record it."""
    log = read_legacy_csv(path)
    trials = legacy_trials_table(log)
    if checked:
        trials = validate(trials, source=path, session=log.session)
    return TrialSet(trials, legacy_candidates_table(log), {log.session: dict(log.config)}, {})


def _read_one(path: Path, *, checked: bool) -> TrialSet:
    """The trials of one PATH: a legacy log, a trials table or sessions (a folder of them)."""
    if not path.exists():
        raise ImportDataError(NO_SUCH_PATH, path=path)
    if path.is_file() and path.suffix.lower() == ".csv" and is_legacy_csv(path):
        return _read_legacy(path, checked=checked)
    if path.is_file() and path.suffix in TABLE_SUFFIXES:
        table = read_trialset(path)
        return replace(table, notes=tuple(incomplete_notes(table.trials, path.stem)))
    if checked:
        return load_sessions(open_sessions([path]))
    return recorded_trialset(open_sessions([path]), allow_damaged=True)


def load(
    paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    *,
    reward: Sequence[str] = (),
    allow_damaged: bool = False,
    checked: bool = True,
) -> TrialSet:
    """Load every PATH (trial table file, session directory, folder of sessions, .mcap file);
    one path may be given alone.

    A ``.csv`` in the legacy per-episode layout (:mod:`comgrasp.dataset.legacy_log`) is mapped
    in memory exactly as ``comgrasp import csv`` would record it. A trial whose file is
    missing or damaged (or that a table says was left out) raises
    :class:`~comgrasp.errors.DamagedSessionError` naming each, unless ``allow_damaged``:
    then those trials are left out and listed in ``missing``. ``reward`` (``name=value``
    assignments) recomputes every session's outcomes under its reward constants so updated.
    ``checked=False``: every trial as recorded, aborted ones included and the columns as
    their source wrote them (what ``comgrasp trials`` exports).
    """
    path_list = as_paths(paths)
    if not path_list:
        raise ImportDataError("no input path given")
    parts = [_read_one(p, checked=checked) for p in path_list]
    missing = tuple(m for part in parts for m in part.missing)
    refuse_damaged(missing, allow_damaged=allow_damaged)
    tables = [part.trials for part in parts]
    if not tables:
        raise ImportDataError("no trials found", path=path_list[0])
    cand_rows = [
        r for part in parts if part.candidates is not None for r in part.candidates.to_dicts()
    ]
    notes = tuple(n for part in parts for n in part.notes) if checked else ()
    for note in notes:
        _log.warning("note: %s", note)
    loaded = TrialSet(
        pl.concat(tables, how="diagonal_relaxed"),
        pl.DataFrame(cand_rows) if cand_rows else None,
        {k: v for part in parts for k, v in part.configs.items()},
        {k: v for part in parts for k, v in part.objects.items()},
        notes,
        missing,
        tuple(path_list),
    )
    return with_reward(loaded, reward)


def recorded_trialset(sessions: Sequence[Session], *, allow_damaged: bool = False) -> TrialSet:
    """Every trial of opened sessions (aborted ones too, unchecked) with what the sessions
    carry beside them: the TrialSet ``comgrasp trials`` writes. Trials of damaged files
    raise :class:`~comgrasp.errors.DamagedSessionError` unless ``allow_damaged``; then
    they are left out and listed in ``missing``."""
    extras = _session_extras(sessions)  # reading the candidates may find damage: first
    missing = [d for s in sessions for d in s.damaged]
    refuse_damaged(missing, allow_damaged=allow_damaged)
    kept = [without_trials(s.trials, s.damaged) for s in sessions]
    trials = pl.concat(kept, how="diagonal_relaxed") if kept else empty_trials()
    return replace(extras, trials=trials, missing=tuple(missing))


def with_reward(ts: TrialSet, reward: Sequence[str]) -> TrialSet:
    """Outcomes of every session recomputed under its reward constants updated by ``reward``."""
    if not reward:
        return ts
    frames: list[pl.DataFrame] = []
    configs = dict(ts.configs)
    for name in ts.trials.get_column("session").unique(maintain_order=True).to_list():
        source = f"session {name}"
        cfg = SessionConfig.from_mapping(ts.configs.get(str(name)), source=source)
        cfg = cfg.with_overrides(reward=reward, source=source)
        part = ts.trials.filter(pl.col("session") == name)
        frames.append(derive_outcomes(part, cfg))
        configs[str(name)] = cfg.to_dict()
    trials = pl.concat(frames, how="diagonal_relaxed") if frames else ts.trials
    return replace(ts, trials=trials, configs=configs)


__all__ = ["load", "load_sessions", "recorded_trialset", "with_reward"]
