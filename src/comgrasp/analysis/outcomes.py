"""Outcome columns of a trials table from its metrics: regime, stable, drop, reward (eq. 4.2).

One rule for every table that carries metrics (a replayed table, a table read under other
reward constants): the session config's reward constants and its own ``min_lift_points``.
Rows that never had an outcome (aborted, or unmeasured and valid) keep theirs (null).
"""

from __future__ import annotations

import numpy as np
import polars as pl

from comgrasp.dataset.reward import CODE_DROP, CODE_STABLE, compute_rewards, regime_labels
from comgrasp.dataset.session_config import SessionConfig


def derive_outcomes(trials: pl.DataFrame, config: SessionConfig) -> pl.DataFrame:
    """``trials`` (one session) with regime, stable, drop and reward recomputed."""
    if trials.height == 0:
        return trials

    def floats(name: str) -> np.ndarray:
        return np.asarray(
            trials.get_column(name).cast(pl.Float64).fill_null(np.nan).to_numpy(), dtype=float
        )

    valid = np.asarray(trials.get_column("is_valid").fill_null(True).to_numpy(), dtype=bool)
    rewards, codes = compute_rewards(
        floats("theta_deg"),
        floats("z_m"),
        n_lift=floats("n_lift"),
        is_valid=valid,
        constants=config.reward,
        min_lift_points=config.min_lift_points,
    )
    status = trials.get_column("status").fill_null("complete")
    had = (
        trials.get_column("theta_deg").is_not_null()
        | trials.get_column("z_m").is_not_null()
        | ~pl.Series(valid)
    ) & (status != "aborted")
    keep = ~had.to_numpy()
    new = pl.DataFrame(
        {
            "regime": regime_labels(codes),
            "stable": codes == CODE_STABLE,
            "drop": codes == CODE_DROP,
            "reward": rewards,
        }
    )
    out = []
    for name in ("regime", "stable", "drop", "reward"):
        old = trials.get_column(name)
        fresh = new.get_column(name).cast(old.dtype)
        out.append(fresh.zip_with(pl.Series(~keep), old).alias(name))
    return trials.with_columns(out)


__all__ = ["derive_outcomes"]
