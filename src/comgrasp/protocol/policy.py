"""Epsilon-greedy grasp choice with decay (seed file 000_9de0d789c8269500.txt, 4.2 and 4.4.4).

Randomness only through the caller's ``numpy.random.Generator``: one ``random()`` draw per
choice, plus one ``integers()`` draw when exploring, so a replay can rebuild the sequence.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from comgrasp.protocol.policy_params import EpsilonSchedule


@dataclass(frozen=True, slots=True)
class Choice:
    """One decision: chosen index, the epsilon it was made with, whether it explored."""

    index: int
    epsilon: float
    explored: bool


def greedy_index(q_values: npt.ArrayLike, allowed: Sequence[int] | None = None) -> int:
    """Argmax of ``q_values`` over ``allowed`` indices; ties go to the lowest index."""
    q = np.asarray(q_values, dtype=np.float64)
    if q.ndim != 1 or q.size == 0:
        msg = f"q_values must be a non-empty 1-D array, got shape {q.shape}"
        raise ValueError(msg)
    idx = list(range(q.size)) if allowed is None else sorted(int(i) for i in allowed)
    if not idx:
        msg = "no allowed action to choose from"
        raise ValueError(msg)
    if idx[0] < 0 or idx[-1] >= q.size:
        msg = f"allowed indices {idx} outside 0..{q.size - 1}"
        raise ValueError(msg)
    best = idx[0]
    for i in idx[1:]:
        if q[i] > q[best]:
            best = i
    return best


class EpsilonGreedyPolicy:
    """Epsilon-greedy over allowed indices; epsilon decays after every choice.

    Major-axis: ``allowed`` = the valid actions; grid: every cell (the Q vector passed is the
    slot-0 Q of each cell's state; invalid cells are chosen too and get R_invalid).
    """

    def __init__(self, schedule: EpsilonSchedule | None = None, *, rng: np.random.Generator):
        if not isinstance(rng, np.random.Generator):
            msg = f"rng must be a numpy.random.Generator, got {type(rng).__name__}"
            raise TypeError(msg)
        self.schedule = schedule if schedule is not None else EpsilonSchedule()
        self._rng = rng
        self._epsilon = self.schedule.epsilon

    @property
    def epsilon(self) -> float:
        """The epsilon the next choice will use."""
        return self._epsilon

    def choose(self, q_values: npt.ArrayLike, allowed: Sequence[int] | None = None) -> Choice:
        """Pick an index: explore with probability epsilon, else greedy; then decay epsilon."""
        q = np.asarray(q_values, dtype=np.float64)
        idx = list(range(q.size)) if allowed is None else sorted(int(i) for i in allowed)
        greedy = greedy_index(q, idx)
        eps = self._epsilon
        explored = bool(self._rng.random() < eps)
        index = idx[int(self._rng.integers(len(idx)))] if explored else greedy
        self._epsilon = max(self.schedule.epsilon_min, eps * self.schedule.epsilon_decay)
        return Choice(index=index, epsilon=eps, explored=explored)


__all__ = ["Choice", "EpsilonGreedyPolicy", "EpsilonSchedule", "greedy_index"]
