"""Tabular Q-learning of eq. 4.1 (seed file 000_9de0d789c8269500.txt, section 4.2).

One :class:`QTable` serves the twin's online loop and the offline replay, so an unchanged
replay reproduces the logged Q values bit for bit. The update is evaluated as
``(1.0 - alpha) * q + alpha * (r + gamma * max_next)`` in exactly this order.

Bootstrap modes: ``same_state`` (s' = s, max over the state's whole Q vector read before the
update; this gives the seed's Q ~ 30 after five stable trials) and ``terminal``
(max_next = 0, each trial a one-step episode).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from comgrasp.protocol.policy_params import BOOTSTRAP_MODES, Bootstrap, QLearningParams


def td_update(q: float, reward: float, max_next: float, *, alpha: float, gamma: float) -> float:
    """Eq. 4.1 for one (state, action): the single definition every path uses."""
    return (1.0 - alpha) * q + alpha * (reward + gamma * max_next)


class QTable:
    """Map state key -> Q vector of ``n_actions`` values, plus visit counts.

    Unseen states read as ``q_init`` everywhere. Used online by the twin and by the replay.
    """

    def __init__(self, params: QLearningParams | None = None) -> None:
        self.params = params if params is not None else QLearningParams()
        self._q: dict[str, list[float]] = {}
        self._visits: dict[str, list[int]] = {}

    def _row(self, state: str) -> list[float]:
        row = self._q.get(state)
        if row is None:
            row = [self.params.q_init] * self.params.n_actions
            self._q[state] = row
            self._visits[state] = [0] * self.params.n_actions
        return row

    def q_values(self, state: str) -> npt.NDArray[np.float64]:
        """Copy of the Q vector of ``state`` (q_init for an unseen state)."""
        row = self._q.get(state)
        if row is None:
            return np.full(self.params.n_actions, self.params.q_init)
        return np.array(row, dtype=np.float64)

    def q(self, state: str, slot: int) -> float:
        """Q(state, slot)."""
        self._check_slot(slot)
        row = self._q.get(state)
        return self.params.q_init if row is None else row[slot]

    def visits(self, state: str, slot: int) -> int:
        """How many updates Q(state, slot) received."""
        self._check_slot(slot)
        v = self._visits.get(state)
        return 0 if v is None else v[slot]

    def _check_slot(self, slot: int) -> None:
        if not (0 <= slot < self.params.n_actions):
            msg = f"action slot {slot} outside 0..{self.params.n_actions - 1}"
            raise ValueError(msg)

    def max_next(self, state: str, next_state: str | None = None) -> float:
        """The bootstrap term max_a' Q(s', a') of the configured mode.

        ``next_state`` overrides s' (same-state mode only); terminal mode returns 0.
        """
        if self.params.bootstrap == "terminal":
            return 0.0
        target = state if next_state is None else next_state
        row = self._q.get(target)
        return self.params.q_init if row is None else max(row)

    def update(
        self, state: str, slot: int, reward: float, *, next_state: str | None = None
    ) -> tuple[float, float]:
        """Apply eq. 4.1 to (state, slot) with ``reward``; returns (q_before, q_after)."""
        self._check_slot(slot)
        if not math.isfinite(reward):
            msg = f"reward must be finite, got {reward!r} (state {state!r}, slot {slot})"
            raise ValueError(msg)
        max_next = self.max_next(state, next_state)
        row = self._row(state)
        before = row[slot]
        after = td_update(
            before, float(reward), max_next, alpha=self.params.alpha, gamma=self.params.gamma
        )
        row[slot] = after
        self._visits[state][slot] += 1
        return before, after

    def states(self) -> list[str]:
        """State keys in first-seen order."""
        return list(self._q)

    def rows(self) -> list[dict[str, object]]:
        """One dict per (state, slot) that was updated: state, action, q, visits."""
        out: list[dict[str, object]] = []
        for state, row in self._q.items():
            visits = self._visits[state]
            for slot, value in enumerate(row):
                if visits[slot] > 0:
                    out.append({"state": state, "action": slot, "q": value, "visits": visits[slot]})
        return out

    def copy(self) -> QTable:
        """Independent copy."""
        other = QTable(self.params)
        other._q = {k: list(v) for k, v in self._q.items()}
        other._visits = {k: list(v) for k, v in self._visits.items()}
        return other


@dataclass(frozen=True, slots=True)
class ReplayResult:
    """Q history of a replay: one entry per replayed trial, in replay order."""

    q_before: npt.NDArray[np.float64]
    q_after: npt.NDArray[np.float64]
    rewards: npt.NDArray[np.float64]
    table: QTable


def replay(
    states: Sequence[str],
    slots: Sequence[int] | npt.NDArray[np.integer],
    rewards: Sequence[float] | npt.NDArray[np.floating],
    *,
    params: QLearningParams | None = None,
) -> ReplayResult:
    """Replay a fixed trial sequence through a fresh :class:`QTable` (off-policy re-evaluation)."""
    slot_arr = np.asarray(slots, dtype=np.int64)
    reward_arr = np.asarray(rewards, dtype=np.float64)
    if not (len(states) == slot_arr.shape[0] == reward_arr.shape[0]):
        msg = (
            f"states, slots and rewards differ in length: "
            f"{len(states)}, {slot_arr.shape[0]}, {reward_arr.shape[0]}"
        )
        raise ValueError(msg)
    table = QTable(params)
    n = len(states)
    before = np.empty(n)
    after = np.empty(n)
    for t in range(n):
        before[t], after[t] = table.update(states[t], int(slot_arr[t]), float(reward_arr[t]))
    return ReplayResult(before, after, reward_arr.copy(), table)


__all__ = [
    "BOOTSTRAP_MODES",
    "Bootstrap",
    "QLearningParams",
    "QTable",
    "ReplayResult",
    "replay",
    "td_update",
]
