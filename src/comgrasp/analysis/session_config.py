"""The session config (the ``comgrasp.config`` record) as the one object every replay reads.

It holds what shaped a session's numbers: the seed, the stability parameters (among them
``min_lift_points``, the drop threshold of the regime rule), the reward constants and the
Q-learning settings. One rule for every section: a missing key takes the seed's default, an
unknown key is refused with the list of known ones (a config written by another version of
the measurement is not silently re-read under this one). Overrides (``--stability
NAME=VALUE``, ``--reward NAME=VALUE``) are applied here and nowhere else.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any, Final

from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.dataset.reward import RewardConstants
from comgrasp.dataset.reward import field_names as reward_names
from comgrasp.dataset.stability_params import StabilityParams
from comgrasp.dataset.stability_params import field_names as stability_names
from comgrasp.assignments import split_assignments
from comgrasp.errors import ReplayError

#: Key of a parquet trials table's file metadata that holds {session: config}.
PARQUET_CONFIGS_KEY: Final = "comgrasp.configs"


def qlearning_names() -> tuple[str, ...]:
    """Names of the Q-learning settings."""
    return tuple(f.name for f in fields(QLearningParams))


def _section(
    config: Mapping[str, Any], name: str, known: Sequence[str], source: str
) -> dict[str, Any]:
    value = config.get(name)
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        msg = f"{source}: config '{name}' is not a mapping (got {type(value).__name__})"
        raise ReplayError(msg)
    unknown = sorted(set(value) - set(known))
    if unknown:
        msg = f"{source}: unknown {name} parameter(s) {unknown} in the config; known: {list(known)}"
        raise ReplayError(msg)
    return dict(value)


def parse_reward(assignments: Sequence[str]) -> dict[str, float]:
    """``NAME=VALUE`` reward assignments to {name: value}; ValueError naming a bad one."""
    raw = split_assignments(assignments, known=reward_names(), what="reward")
    out: dict[str, float] = {}
    for name, text in raw.items():
        try:
            out[name] = float(text)
        except ValueError:
            msg = f"reward constant {name} must be a number, got {text!r}"
            raise ValueError(msg) from None
    return out


@dataclass(frozen=True)
class SessionConfig:
    """What a replay needs of a session's config; ``raw`` is the whole record."""

    seed: int | None = None
    stability: StabilityParams = field(default_factory=StabilityParams)
    reward: RewardConstants = field(default_factory=RewardConstants)
    qlearning: QLearningParams = field(default_factory=QLearningParams)
    raw: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_mapping(
        cls, config: Mapping[str, Any] | None, *, source: str = "session"
    ) -> SessionConfig:
        """Read a ``comgrasp.config`` dict (None: a table without one, e.g. a legacy CSV: the
        seed's defaults). ReplayError names the source, the section and the key."""
        cfg = dict(config or {})
        seed = cfg.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            msg = f"{source}: config 'seed' must be a non-negative integer, got {seed!r}"
            raise ReplayError(msg)
        try:
            stability = StabilityParams(**_section(cfg, "stability", stability_names(), source))
            reward = RewardConstants(**_section(cfg, "reward", reward_names(), source))
            qlearning = QLearningParams(**_section(cfg, "qlearning", qlearning_names(), source))
        except (TypeError, ValueError) as err:
            msg = f"{source}: config rejected: {err}"
            raise ReplayError(msg) from None
        return cls(seed, stability, reward, qlearning, cfg)

    @property
    def min_lift_points(self) -> int:
        """Fewer lift points than this is a drop (the session's own threshold)."""
        return self.stability.min_lift_points

    def with_overrides(
        self, *, stability: Sequence[str] = (), reward: Sequence[str] = (), source: str = ""
    ) -> SessionConfig:
        """A copy with ``NAME=VALUE`` stability and reward overrides applied."""
        try:
            params = self.stability.replace_from_strings(stability) if stability else self.stability
            constants = self.reward.with_values(**parse_reward(reward)) if reward else self.reward
        except ValueError as err:
            msg = f"{source}: {err}" if source else str(err)
            raise ReplayError(msg) from None
        return self.replace(stability=params, reward=constants)

    def replace(self, **changes: Any) -> SessionConfig:
        """A copy with fields replaced; ``raw`` follows the stability and reward in force."""
        new = replace(self, **changes)
        raw = dict(new.raw)
        raw["stability"] = new.stability.to_dict()
        raw["reward"] = new.reward.to_dict()
        raw["qlearning"] = {
            "alpha": new.qlearning.alpha,
            "gamma": new.qlearning.gamma,
            "q_init": new.qlearning.q_init,
            "bootstrap": new.qlearning.bootstrap,
            "n_actions": new.qlearning.n_actions,
        }
        return replace(new, raw=raw)

    def to_dict(self) -> dict[str, Any]:
        """The config record with the parameters in force (what a replayed table carries)."""
        return dict(self.replace().raw)


def configs_to_json(configs: Mapping[str, Mapping[str, Any]]) -> str:
    """{session: config} as canonical JSON (parquet file metadata of a trials table)."""
    return json.dumps({str(k): dict(v) for k, v in configs.items()}, sort_keys=True)


def configs_from_json(text: str | bytes | None) -> dict[str, dict[str, Any]]:
    """The {session: config} a trials table carries; {} when absent or unreadable."""
    if not text:
        return {}
    try:
        value = json.loads(text)
    except ValueError:
        return {}
    if not isinstance(value, dict):
        return {}
    return {str(k): dict(v) for k, v in value.items() if isinstance(v, dict)}


__all__ = [
    "PARQUET_CONFIGS_KEY",
    "SessionConfig",
    "configs_from_json",
    "configs_to_json",
    "parse_reward",
    "qlearning_names",
]
