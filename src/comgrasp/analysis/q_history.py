"""Q over a replayed trial sequence: per trial, per choice, and against the logged Q.

One home for what ``comgrasp replay learning`` prints and writes (``--out``: one row per
replayed trial) and for the report's learning curves (Q of each action or cell after every
trial), both read off :class:`comgrasp.analysis.learning.ablation.LearningReplay`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import polars as pl
from numpy.typing import NDArray

from comgrasp.analysis.learning.ablation import LearningReplay
from comgrasp.analysis.statistics.stats import Key

FloatArray = NDArray[np.float64]


def choice_label(key: Key) -> str:
    """``a2`` for an action, ``(i,j)`` for a grid cell."""
    return f"({key[0]},{key[1]})" if isinstance(key, tuple) else f"a{key}"


def q_curves(rep: LearningReplay) -> dict[str, FloatArray]:
    """Q of each choice (action or cell) after every replayed trial (step function)."""
    seq, res = rep.sequence, rep.result
    n = seq.slots.shape[0]
    q_init = res.table.params.q_init
    out: dict[str, FloatArray] = {}
    for key, s, a in zip(seq.choices, seq.choice_state, seq.choice_slot, strict=True):
        hit = (seq.state_index == s) & (seq.slots == a)
        curve = np.full(n, q_init)
        current = q_init
        for t in range(n):
            if hit[t]:
                current = float(res.q_after[t])
            curve[t] = current
        out[choice_label(key)] = curve
    return out


def logged_q_after(rep: LearningReplay, trials: pl.DataFrame) -> list[Any]:
    """The logged ``q_after`` of each replayed trial (None where the trial has none)."""
    part = trials.filter(pl.col("session") == rep.sequence.session)
    logged = dict(zip(part["trial"].to_list(), part["q_after"].to_list(), strict=True))
    return [logged.get(int(t)) for t in rep.sequence.trials.tolist()]


def max_logged_q_difference(rep: LearningReplay, trials: pl.DataFrame) -> float | None:
    """max |replayed - logged Q| over the trials with a logged Q (None: nothing to compare;
    NaN is no logged Q, as in legacy CSV logs)."""
    diffs = [
        abs(float(lq) - float(q))
        for lq, q in zip(logged_q_after(rep, trials), rep.result.q_after, strict=True)
        if lq is not None and not math.isnan(float(lq))
    ]
    diffs = [d for d in diffs if not math.isnan(d)]  # a trial the replay could not value
    return max(diffs) if diffs else None


@dataclass(frozen=True)
class LearningHistory:
    """A learning replay as rows: per trial (``history``), the final Q table, per session."""

    history: tuple[dict[str, Any], ...]
    q_table: tuple[dict[str, Any], ...]
    sessions: tuple[dict[str, Any], ...]

    def frame(self) -> pl.DataFrame:
        """The per-trial history as a table (what ``--out`` writes)."""
        return pl.DataFrame(list(self.history), infer_schema_length=None)


def learning_history(replays: Sequence[LearningReplay], trials: pl.DataFrame) -> LearningHistory:
    """Rows of the replays of ``trials`` (the logged trials table they were replayed from)."""
    history: list[dict[str, Any]] = []
    q_rows: list[dict[str, Any]] = []
    sessions: list[dict[str, Any]] = []
    for rep in replays:
        seq, res = rep.sequence, rep.result
        logged = logged_q_after(rep, trials)
        for k, trial in enumerate(seq.trials.tolist()):
            history.append(
                {
                    "session": seq.session,
                    "trial": trial,
                    "state": seq.states[int(seq.state_index[k])],
                    "action": int(seq.slots[k]),
                    "reward": float(res.rewards[k]),
                    "q_before": float(res.q_before[k]),
                    "q_after": float(res.q_after[k]),
                    "logged_q_after": logged[k],
                }
            )
        q_rows.extend({"session": seq.session, **r} for r in res.table.rows())
        best: Any = list(rep.best) if isinstance(rep.best, tuple) else rep.best
        sessions.append(
            {
                "session": seq.session,
                "strategy": seq.strategy,
                "best": best,
                "best_q": rep.best_q,
                "alpha": res.table.params.alpha,
                "gamma": res.table.params.gamma,
                "bootstrap": res.table.params.bootstrap,
                "trials": len(seq.trials),
                "max_abs_diff_logged_q": max_logged_q_difference(rep, trials),
            }
        )
    return LearningHistory(tuple(history), tuple(q_rows), tuple(sessions))


__all__ = [
    "LearningHistory",
    "choice_label",
    "learning_history",
    "logged_q_after",
    "max_logged_q_difference",
    "q_curves",
]
