"""The one replay pipeline: sources -> (re-measured) trials -> outcomes -> learning -> tables.

Every consumer (``summary``, ``replay learning``, ``ablate``, ``report``, ``com``, ``audit``)
loads its input through :func:`load_trials`, so a session directory, a trials table and a replayed
table (``comgrasp replay stability --out``) are read alike, and ``--stability`` /
``--reward`` overrides mean the same everywhere: ``--stability`` re-measures the clouds
(session directories only: a table holds no clouds), ``--reward`` recomputes the outcomes
(regime, stable, drop, reward) from the metrics under the session's config.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Unpack

import polars as pl

from comgrasp.analysis.com.options import COM_DEFAULTS
from comgrasp.analysis.stability.replay_options import REPLAY_KEYS, ReplayOptions, check_options
from comgrasp.dataset.loader import load, load_sessions, with_reward
from comgrasp.dataset.schema import validate
from comgrasp.dataset.session import Session, open_sessions
from comgrasp.dataset.trialset import (
    TABLE_SUFFIXES,
    TrialSet,
    as_paths,
    refuse_damaged,
    without_trials,
)
from comgrasp.errors import DamagedTrial, ReplayError

if TYPE_CHECKING:  # the measuring code brings numba and scipy: imported only when used
    from comgrasp.analysis.com.estimate import AxisComEstimate, GridComEstimate
    from comgrasp.analysis.learning.ablation import LearningReplay
    from comgrasp.analysis.statistics.stats import Summary


def _is_table(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() in TABLE_SUFFIXES


def replay_stability(
    sources: str | os.PathLike[str] | Any | Iterable[str | os.PathLike[str] | Any],
    *,
    warn: Callable[[str], None] | None = None,
    allow_damaged: bool = False,
    **options: Unpack[ReplayOptions],
) -> TrialSet:
    """Re-measure every trial's clouds and recompute its outcomes: a whole trials table.

    ``sources``: session directories, folders of sessions, trial ``.mcap`` files or opened
    sessions (one alone, or several). ``options``
    (:class:`~comgrasp.analysis.stability.replay_options.ReplayOptions`): each session is
    measured with its recorded stability parameters updated by ``stability`` (``NAME=VALUE``)
    and scored with its reward constants updated by ``reward``, on ``workers`` local
    processes or a Dask ``scheduler``, through ``cache``. The result's configs hold the
    parameters in force, so writing it (:func:`comgrasp.dataset.trialset.write_trialset`)
    and reading it back gives the same table to every consumer. ``warn`` gets one line per
    trial that could not be measured from an intact file (no lift cloud, say); that trial is
    flagged, the others kept.

    A trial whose file is missing or damaged (found on opening, or while its clouds are
    read) raises :class:`~comgrasp.errors.DamagedSessionError` naming each, unless
    ``allow_damaged``: then those trials are left out and listed in ``missing``.
    """
    check_options("replay_stability", options, REPLAY_KEYS)
    # the measuring code brings numba and scipy: imported only by the calls that measure
    from comgrasp.analysis.stability.replay import replay_configs, replay_sessions

    items: list[Any] = (
        [sources] if isinstance(sources, str | os.PathLike | Session) else list(sources)
    )
    if not items:
        raise ReplayError("no session given")
    sessions: list[Any] = [s for s in items if isinstance(s, Session)]
    paths = [Path(p) for p in items if not isinstance(p, Session)]
    for p in paths:
        if _is_table(p):
            msg = f"{p}: a trials table holds no clouds; --stability needs session directories"
            raise ReplayError(msg)
    sessions.extend(open_sessions(paths))
    base = load_sessions(sessions)  # candidates, objects; reading them may find damage
    opened: list[DamagedTrial] = list(base.missing)
    refuse_damaged(opened, allow_damaged=allow_damaged)  # before hours of measuring
    configs = replay_configs(sessions, options)
    found: list[DamagedTrial] = []
    table = replay_sessions(
        sessions,
        configs=configs,
        warn=warn,
        skip=[str(d.file) for d in opened],
        damaged=found.append,
        **options,
    )
    refuse_damaged(found, allow_damaged=allow_damaged)
    checked = validate(without_trials(table, found), source=paths[0] if paths else sessions[0].path)
    by_name = {s.name: cfg.to_dict() for s, cfg in zip(sessions, configs, strict=True)}
    missing = sorted([*opened, *found], key=lambda d: (d.session, d.trial or -1, str(d.file)))
    return TrialSet(
        checked,
        base.candidates,
        by_name,
        base.objects,
        missing=tuple(missing),
        sources=(*paths, *(Path(s.path) for s in items if isinstance(s, Session))),
    )


def load_trials(
    paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    *,
    allow_damaged: bool = False,
    **options: Unpack[ReplayOptions],
) -> TrialSet:
    """What every consumer reads: the trials of ``paths`` (one path, or several) under the
    given overrides (:class:`~comgrasp.analysis.stability.replay_options.ReplayOptions`): with
    ``stability`` the clouds are re-measured (:func:`replay_stability`), else the recorded
    metrics are read and only ``reward`` applies.

    A trial whose file is missing or damaged raises
    :class:`~comgrasp.errors.DamagedSessionError` naming each, unless ``allow_damaged``:
    then those trials are left out and listed in the result's ``missing``.
    """
    check_options("load_trials", options, REPLAY_KEYS)
    path_list = as_paths(paths)
    if options.get("stability"):
        return replay_stability(path_list, allow_damaged=allow_damaged, **options)
    return load(path_list, reward=options.get("reward", ()), allow_damaged=allow_damaged)


def replay_learning(
    trials: TrialSet,
    *,
    alpha: float | None = None,
    gamma: float | None = None,
    reward: Sequence[str] = (),
) -> list[LearningReplay]:
    """Re-run Q-learning over each session's logged action sequence (off-policy).

    Rewards are the table's ``reward`` column (recomputed when ``trials`` came from
    :func:`replay_stability` or with ``reward`` overrides); alpha and gamma default to the
    session's. One :class:`~comgrasp.analysis.learning.ablation.LearningReplay` per session:
    ``best``
    (a*: action index, or (cell_i, cell_j)), ``best_q`` (reward units) and ``result``
    (Q before/after each trial, the final Q table).
    """
    # loaded on first use, so that importing the notebook face stays cheap
    from comgrasp.analysis.learning.ablation import replay_trialset

    try:
        return replay_trialset(with_reward(trials, reward), alpha=alpha, gamma=gamma)
    except ValueError as err:
        raise ReplayError(str(err)) from None


def grouping(trials: pl.DataFrame, by: str | None = None) -> Literal["action", "cell"]:
    """``by`` checked against the sessions' strategies; None follows the strategy (grid
    sessions by cell, major-axis ones by action), since a grid session's actions are all
    slot 0 and grouping it by action would pool every cell into one row."""
    if by not in (None, "action", "cell"):
        raise ReplayError(f"by must be 'action' or 'cell', got {by!r}")
    strategies = (
        set(trials["strategy"].drop_nulls().unique().to_list())
        if "strategy" in trials.columns
        else set()
    )
    if by is None:
        if len(strategies) > 1:
            raise ReplayError(
                f"sessions of several strategies ({', '.join(sorted(strategies))}): "
                "summarize them separately or choose the grouping (by=, --by)"
            )
        return "cell" if strategies == {"grid"} else "action"
    if by == "cell" and strategies and "grid" not in strategies:
        raise ReplayError(
            "grouping by cell (--by cell) needs a grid session; these are "
            f"{', '.join(sorted(strategies))} sessions (group them by action)"
        )
    return "cell" if by == "cell" else "action"


def summarize(
    trials: TrialSet | pl.DataFrame,
    *,
    by: str | None = None,
    phase: str = "train",
) -> Summary:
    """The seed's Table 5.1 / 5.2 numbers per action (``by="action"``) or cell (``"cell"``);
    by default grid sessions by cell and major-axis sessions by action.

    Each row: N trials, successes and rate with a Wilson 95% interval, mean reward with SE
    and a 95% interval (reward units), mean dz (m) and mean Theta (deg); ``best`` is a* and
    ``indistinguishable`` the keys whose interval overlaps it. A TrialSet also brings the
    candidates (never-executed actions show with N = 0) and its ``missing`` trials (left
    out, damaged files). The statistics are of the trials as given: logged, or re-measured
    by :func:`replay_stability`. ``Summary.to_polars()`` gives the rows as a table.
    """
    # loaded on first use, so that importing the notebook face stays cheap
    from comgrasp.analysis.statistics.stats import summarize_table as table_summary

    table = trials.trials if isinstance(trials, TrialSet) else trials
    group = grouping(table, by)
    if isinstance(trials, TrialSet):
        out = table_summary(
            table, by=group, phase=phase, candidates=trials.candidates, configs=trials.configs
        )
        return replace(out, missing=trials.missing)
    return table_summary(table, by=group, phase=phase)


def estimate_com(
    trials: TrialSet,
    *,
    seed: int = COM_DEFAULTS.seed,
    n_boot: int = COM_DEFAULTS.n_boot,
    held_rule: str | None = None,
    height_rule: str | None = None,
) -> list[tuple[str, AxisComEstimate | GridComEstimate]]:
    """Centre-of-mass estimate per session with a bootstrap interval (``seed`` seeds it).

    Major axis: the zero crossing of signed pitch against the grasp offset (m along the
    axis); grid: the gravity-torque fit (x, y in m, object frame). Against the twin's truth
    when the session recorded it. ``held_rule`` / ``height_rule``: the pivot model's rules
    (:data:`comgrasp.analysis.com.model.HELD_RULES`, ``HEIGHT_RULES``; None: the model's own).
    """
    import numpy as np

    # loaded on first use, so that importing the notebook face stays cheap
    from comgrasp.analysis.com.estimate import com_from_trials

    try:
        return com_from_trials(
            trials.trials,
            objects=trials.objects,
            configs=trials.configs,
            rng=np.random.default_rng(seed),
            n_boot=n_boot,
            held_rule=held_rule,
            height_rule=height_rule,
        )
    except ValueError as err:
        raise ReplayError(str(err)) from None


__all__ = [
    "estimate_com",
    "grouping",
    "load_trials",
    "replay_learning",
    "replay_stability",
    "summarize",
    "with_reward",
]
