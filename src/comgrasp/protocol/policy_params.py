"""The learner's constants apart from its numpy code: eq. 4.1's :class:`QLearningParams`, the
epsilon-greedy :class:`EpsilonSchedule` and the exploration policies' names.

Kept free of numpy (as :mod:`comgrasp.dataset.reward_constants`) so that the CLI takes its
defaults from them and checks its options before any heavy import; ``qlearning``, ``policy``
and ``policy_identify`` compute with them (and re-export them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from comgrasp.grasping.state_keys import NUM_GRASP_ACTIONS

Bootstrap = Literal["same_state", "terminal"]
BOOTSTRAP_MODES: tuple[Bootstrap, ...] = ("same_state", "terminal")

#: The policy names a session config's ``policy.name`` can hold.
POLICY_EPSILON_GREEDY = "epsilon_greedy"
POLICY_IDENTIFY = "identify"
POLICIES = (POLICY_EPSILON_GREEDY, POLICY_IDENTIFY)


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


@dataclass(frozen=True, slots=True)
class EpsilonSchedule:
    """Initial epsilon, multiplicative decay per choice, floor (config ``policy``)."""

    epsilon: float = 0.3
    epsilon_decay: float = 0.9
    epsilon_min: float = 0.05

    def __post_init__(self) -> None:
        for name in ("epsilon", "epsilon_decay", "epsilon_min"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                msg = f"{name} must lie in [0, 1], got {value!r}"
                raise ValueError(msg)
        if self.epsilon_min > self.epsilon:
            msg = f"epsilon_min ({self.epsilon_min}) exceeds epsilon ({self.epsilon})"
            raise ValueError(msg)


__all__ = [
    "BOOTSTRAP_MODES",
    "POLICIES",
    "POLICY_EPSILON_GREEDY",
    "POLICY_IDENTIFY",
    "Bootstrap",
    "EpsilonSchedule",
    "QLearningParams",
]
