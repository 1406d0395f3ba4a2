"""The Q-learning constants a session records (seed eq. 4.1: alpha, gamma, initial Q).

Here, below the recorder and the analysis, so that the session config can hold them;
:mod:`comgrasp.analysis.learning.qlearning` learns with them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

from comgrasp.grasping.state_keys import NUM_GRASP_ACTIONS

Bootstrap = Literal["same_state", "terminal"]
BOOTSTRAP_MODES: tuple[Bootstrap, ...] = ("same_state", "terminal")


@dataclass(frozen=True, slots=True)
class QLearningParams:
    """Learning rate, discount, initial Q and bootstrap mode (seed: 0.05, 0.95, 0, same)."""

    alpha: float = 0.05
    gamma: float = 0.95
    q_init: float = 0.0
    bootstrap: Bootstrap = "same_state"
    n_actions: int = NUM_GRASP_ACTIONS

    def __post_init__(self) -> None:
        if not (0.0 < self.alpha <= 1.0):
            msg = f"alpha must lie in (0, 1], got {self.alpha!r}"
            raise ValueError(msg)
        if not (0.0 <= self.gamma <= 1.0):
            msg = f"gamma must lie in [0, 1], got {self.gamma!r}"
            raise ValueError(msg)
        if not math.isfinite(self.q_init):
            msg = f"q_init must be finite, got {self.q_init!r}"
            raise ValueError(msg)
        if self.bootstrap not in BOOTSTRAP_MODES:
            msg = f"bootstrap must be one of {BOOTSTRAP_MODES}, got {self.bootstrap!r}"
            raise ValueError(msg)
        if self.n_actions < 1:
            msg = f"n_actions must be >= 1, got {self.n_actions!r}"
            raise ValueError(msg)
        object.__setattr__(self, "alpha", float(self.alpha))
        object.__setattr__(self, "gamma", float(self.gamma))
        object.__setattr__(self, "q_init", float(self.q_init))

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every setting (what the session config stores under ``qlearning``)."""
        return asdict(self)

    @classmethod
    def from_mapping(cls, values: dict[str, object] | None) -> QLearningParams:
        """Build from the session config's ``qlearning`` dict; unknown keys raise."""
        data = dict(values or {})
        known = {"alpha", "gamma", "q_init", "bootstrap", "n_actions"}
        unknown = sorted(set(data) - known)
        if unknown:
            msg = f"unknown Q-learning setting(s) {unknown}; known: {sorted(known)}"
            raise ValueError(msg)
        return cls(**data)  # type: ignore[arg-type]


__all__ = ["BOOTSTRAP_MODES", "Bootstrap", "QLearningParams"]
