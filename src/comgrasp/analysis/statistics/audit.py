"""Audit of logged trials: does each logged reward and success flag follow from its metrics?

A real lab's logs drift from their code (a constant changed mid-study, a hand-edited row, a
reward computed before a bug fix). For every executed trial the reward of eq. 4.2 (seed file
000_9de0d789c8269500.txt, section 4.3) is recomputed from the logged metrics (Theta, Z,
n_lift, validity) under the session's logged constants (config ``reward`` and the stability
``min_lift_points``; the seed's when absent, as for legacy CSV logs), and the success flag
from the recomputed regime. Pure: polars in, polars out.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

import numpy as np
import polars as pl

from comgrasp.dataset.reward import (
    CODE_STABLE,
    REGIMES,
    compute_rewards,
)
from comgrasp.dataset.reward_constants import REWARD_ATOL, REWARD_RTOL, RewardConstants
from comgrasp.dataset.schema import SCHEMA
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.trialset import has_outcome

REASON_REWARD: Final = "reward"
REASON_SUCCESS: Final = "success"

#: Columns of :attr:`AuditResult.trials`.
#: Trials-table columns an audit row repeats: typed as the trials schema types them.
_TRIAL_COLUMNS: Final = (
    "session", "episode", "trial", "phase", "action", "cell_i", "cell_j", "theta_deg", "z_m",
    "n_lift", "is_valid",
)  # fmt: skip
AUDIT_SCHEMA: Final[dict[str, pl.DataType]] = {
    **{name: SCHEMA[name]() for name in _TRIAL_COLUMNS},
    "logged_reward": pl.Float64(),
    "recomputed_reward": pl.Float64(),
    "reward_diff": pl.Float64(),
    "logged_success": pl.Boolean(),
    "recomputed_success": pl.Boolean(),
    "recomputed_regime": pl.String(),
    "flagged": pl.Boolean(),
    "reasons": pl.String(),
    "file": SCHEMA["file"](),
}


@dataclass(frozen=True)
class AuditResult:
    """Every audited trial (``trials``, AUDIT_SCHEMA) and the constants used per session."""

    trials: pl.DataFrame
    constants: dict[str, RewardConstants]
    reward_atol: float
    reward_rtol: float

    def __post_init__(self) -> None:
        if self.reward_atol < 0 or self.reward_rtol < 0:
            msg = f"tolerances must be non-negative, got {self.reward_atol}, {self.reward_rtol}"
            raise ValueError(msg)

    @property
    def flagged(self) -> pl.DataFrame:
        """The trials whose logged reward or success flag disagrees with the recomputation."""
        return self.trials.filter(pl.col("flagged"))

    @property
    def n_flagged(self) -> int:
        """How many trials were flagged."""
        return int(self.trials["flagged"].sum()) if self.trials.height else 0

    def n_flagged_in(self, phase: str) -> int:
        """How many trials of ``phase`` (``train`` / ``validate``) were flagged."""
        return int(self.flagged.filter(pl.col("phase") == phase).height)

    @property
    def clean(self) -> bool:
        """True when no trial was flagged."""
        return self.n_flagged == 0

    def to_json(self) -> dict[str, Any]:
        """The object ``comgrasp audit --json`` prints."""
        return {
            "audited": self.trials.height,
            "flagged": self.n_flagged,
            "reward_atol": self.reward_atol,
            "reward_rtol": self.reward_rtol,
            "constants": {k: v.to_dict() for k, v in sorted(self.constants.items())},
            "trials": self.flagged.to_dicts(),
        }


def _config(config: Mapping[str, Any] | None, session: str) -> SessionConfig:
    return SessionConfig.from_mapping(config, source=f"session {session}")


def _col(df: pl.DataFrame, name: str, dtype: pl.DataType) -> pl.Series:
    if name in df.columns:
        return df.get_column(name).cast(dtype)
    return pl.Series(name, [None] * df.height, dtype=dtype)


def audit_trials(
    trials: pl.DataFrame,
    *,
    configs: Mapping[str, Mapping[str, Any]] | None = None,
    reward_atol: float = REWARD_ATOL,
    reward_rtol: float = REWARD_RTOL,
) -> AuditResult:
    """Recompute reward and success of every executed trial; flag disagreements.

    ``trials``: a checked trials table (``load_trials(...).trials``). ``configs``: session
    name -> session config (its ``reward`` constants are used). A logged reward that is null
    or NaN is not compared (e.g. an invalid legacy row with an empty reward); neither is a
    null success flag.
    """
    if reward_atol < 0 or reward_rtol < 0:
        msg = f"tolerances must be non-negative, got {reward_atol}, {reward_rtol}"
        raise ValueError(msg)
    frames: list[pl.DataFrame] = []
    used: dict[str, RewardConstants] = {}
    executed = trials.filter(has_outcome()) if trials.height else trials
    for name in executed.get_column("session").unique(maintain_order=True).to_list():
        df = executed.filter(pl.col("session") == name)
        cfg = _config((configs or {}).get(str(name)), str(name))
        constants = cfg.reward
        used[str(name)] = constants
        theta = _col(df, "theta_deg", pl.Float64()).fill_null(np.nan).to_numpy()
        z = _col(df, "z_m", pl.Float64()).fill_null(np.nan).to_numpy()
        n_lift = _col(df, "n_lift", pl.Float64()).fill_null(np.nan).to_numpy()
        valid = _col(df, "is_valid", pl.Boolean()).fill_null(True).to_numpy()
        rewards, codes = compute_rewards(
            theta,
            z,
            n_lift=n_lift,
            is_valid=valid,
            constants=constants,
            min_lift_points=cfg.min_lift_points,
        )
        logged = _col(df, "reward", pl.Float64()).fill_null(np.nan).to_numpy()
        diff = logged - rewards
        tol = reward_atol + reward_rtol * np.abs(rewards)
        with np.errstate(invalid="ignore"):
            bad_reward = ~np.isnan(logged) & ~(np.abs(diff) <= tol)
        success = codes == CODE_STABLE
        logged_success = _col(df, "stable", pl.Boolean())
        known = logged_success.is_not_null().to_numpy()
        bad_success = known & (logged_success.fill_null(False).to_numpy() != success)
        reasons = [
            ",".join(r for r, b in ((REASON_REWARD, br), (REASON_SUCCESS, bs)) if b)
            for br, bs in zip(bad_reward, bad_success, strict=True)
        ]
        frames.append(
            pl.DataFrame(
                {
                    "session": df.get_column("session"),
                    "episode": _col(df, "episode", pl.Int64()),
                    "trial": _col(df, "trial", pl.Int64()),
                    "phase": _col(df, "phase", pl.String()),
                    "action": _col(df, "action", pl.Int64()),
                    "cell_i": _col(df, "cell_i", pl.Int64()),
                    "cell_j": _col(df, "cell_j", pl.Int64()),
                    "theta_deg": theta,
                    "z_m": z,
                    "n_lift": _col(df, "n_lift", pl.Int64()),
                    "is_valid": valid,
                    "logged_reward": logged,
                    "recomputed_reward": rewards,
                    "reward_diff": diff,
                    "logged_success": logged_success,
                    "recomputed_success": success,
                    "recomputed_regime": [REGIMES[int(c)] for c in codes],
                    "flagged": bad_reward | bad_success,
                    "reasons": reasons,
                    "file": _col(df, "file", pl.String()),
                },
                schema=AUDIT_SCHEMA,
            )
        )
    table = pl.concat(frames) if frames else pl.DataFrame(schema=AUDIT_SCHEMA)
    return AuditResult(table, used, float(reward_atol), float(reward_rtol))


__all__ = [
    "AUDIT_SCHEMA",
    "REASON_REWARD",
    "REASON_SUCCESS",
    "REWARD_ATOL",
    "REWARD_RTOL",
    "AuditResult",
    "audit_trials",
]
