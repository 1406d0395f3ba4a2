"""The exploration's constants apart from its numpy code: the epsilon-greedy
:class:`EpsilonSchedule` and the exploration policies' names (eq. 4.1's constants are
:class:`comgrasp.dataset.qlearning_params.QLearningParams`).

Kept free of numpy (as :mod:`comgrasp.dataset.reward_constants`) so that the CLI takes its
defaults from them and checks its options before any heavy import; ``policy`` and
``policy_identify`` compute with them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: The policy names a session config's ``policy.name`` can hold.
POLICY_EPSILON_GREEDY = "epsilon_greedy"
POLICY_IDENTIFY = "identify"
POLICIES = (POLICY_EPSILON_GREEDY, POLICY_IDENTIFY)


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
    "POLICIES",
    "POLICY_EPSILON_GREEDY",
    "POLICY_IDENTIFY",
    "EpsilonSchedule",
]
