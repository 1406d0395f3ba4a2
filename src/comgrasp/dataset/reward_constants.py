"""The constants of the reward of eq. 4.2 (seed section 4.3), apart from its numpy formula.

The CLI names these constants in its help; kept free of numpy so that ``comgrasp --help``
does not pay for importing it. :mod:`comgrasp.dataset.reward` computes with them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Final

#: Default absolute tolerance on |logged - recomputed| reward (reward units) of the audit.
REWARD_ATOL: Final = 1e-6
#: Default relative tolerance on the reward.
REWARD_RTOL: Final = 1e-9


@dataclass(frozen=True, slots=True)
class RewardConstants:
    """Constants of eq. 4.2; defaults are the seed's (stable reward 35 + 50 + 35 = 120)."""

    theta_stab_deg: float = 5.0
    z_stab_m: float = 0.005
    z_drop_m: float = 0.075
    r_base: float = 35.0
    r_stable_bonus: float = 50.0
    r_align_bonus: float = 35.0
    r_drop: float = -1000.0
    k_theta: float = 50.0
    k_z: float = 200.0
    r_invalid: float = -5000.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                msg = f"{f.name} must be a number, got {value!r}"
                raise ValueError(msg)
            if not math.isfinite(value):
                msg = f"{f.name} must be finite, got {value!r}"
                raise ValueError(msg)
            object.__setattr__(self, f.name, float(value))
        for name in ("theta_stab_deg", "z_stab_m", "z_drop_m"):
            if getattr(self, name) <= 0.0:
                msg = f"{name} must be positive, got {getattr(self, name)!r}"
                raise ValueError(msg)
        for name in ("k_theta", "k_z"):
            if getattr(self, name) < 0.0:
                msg = f"{name} must be non-negative, got {getattr(self, name)!r}"
                raise ValueError(msg)
        if self.z_stab_m >= self.z_drop_m:
            msg = f"z_stab_m ({self.z_stab_m}) must be below z_drop_m ({self.z_drop_m})"
            raise ValueError(msg)

    @property
    def r_stable(self) -> float:
        """Reward of a stable grasp: base + stable bonus + align bonus."""
        return self.r_base + self.r_stable_bonus + self.r_align_bonus

    def to_dict(self) -> dict[str, float]:
        """Plain dict of every field (what the session config stores under ``reward``)."""
        return asdict(self)

    def with_values(self, **values: float) -> RewardConstants:
        """A copy with some fields replaced; unknown names raise ValueError."""
        unknown = sorted(set(values) - set(field_names()))
        if unknown:
            msg = f"unknown reward constant(s) {unknown}; known: {list(field_names())}"
            raise ValueError(msg)
        return replace(self, **values)

    @classmethod
    def from_mapping(cls, values: dict[str, Any] | None) -> RewardConstants:
        """Build from a config mapping (e.g. ``config["reward"]``); unknown keys raise."""
        return cls().with_values(**dict(values or {}))


def field_names() -> tuple[str, ...]:
    """Names of the reward constants, in declaration order."""
    return tuple(f.name for f in fields(RewardConstants))


__all__ = ["REWARD_ATOL", "REWARD_RTOL", "RewardConstants", "field_names"]
