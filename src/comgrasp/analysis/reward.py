"""Reward shaping of eq. 4.2 (seed file 000_9de0d789c8269500.txt, section 4.3), vectorized.

The same elementwise formula serves one trial (the twin's online loop), a trial table
(the replay) and a (configurations x trials) grid (the ablation): numpy broadcasting of the
constants against the metrics, with the operations in one fixed order, so every path gives
the same float64 bits. The constants themselves (:class:`RewardConstants`) live in the
numpy-free :mod:`comgrasp.dataset.reward_constants` and are re-exported here.
"""

from __future__ import annotations

from typing import Final

import numpy as np
import numpy.typing as npt

from comgrasp.dataset.reward_constants import RewardConstants, field_names

FloatArray = npt.NDArray[np.float64]

#: Regime labels, indexed by the integer codes that :func:`classify` returns.
REGIME_INVALID: Final = "invalid"
REGIME_DROP: Final = "drop"
REGIME_STABLE: Final = "stable"
REGIME_UNSTABLE: Final = "unstable"
REGIMES: Final = (REGIME_INVALID, REGIME_DROP, REGIME_STABLE, REGIME_UNSTABLE)
CODE_INVALID: Final = 0
CODE_DROP: Final = 1
CODE_STABLE: Final = 2
CODE_UNSTABLE: Final = 3

#: Fewer lift-cloud points than this means "object not in the gripper" (seed 4.3).
MIN_LIFT_POINTS: Final = 1800


def _as_float(x: npt.ArrayLike) -> FloatArray:
    return np.asarray(x, dtype=np.float64)


def classify_arrays(
    theta_deg: npt.ArrayLike,
    z_m: npt.ArrayLike,
    n_lift: npt.ArrayLike,
    is_valid: npt.ArrayLike,
    *,
    theta_stab_deg: npt.ArrayLike,
    z_stab_m: npt.ArrayLike,
    z_drop_m: npt.ArrayLike,
    min_lift_points: int = MIN_LIFT_POINTS,
) -> npt.NDArray[np.int8]:
    """Regime codes (``CODE_*``) with broadcasting of thresholds against metrics.

    ``theta_deg`` = Theta = |dtheta| (deg), ``z_m`` = Z = |dz| (m). NaN in either means the
    metric could not be measured and counts as a drop (seed eq. 4.2). NaN ``n_lift`` means
    "not recorded" and skips the point-count test.
    """
    theta = _as_float(theta_deg)
    z = _as_float(z_m)
    n = _as_float(n_lift)
    valid = np.asarray(is_valid, dtype=bool)
    with np.errstate(invalid="ignore"):
        drop = np.isnan(theta) | np.isnan(z) | (z > _as_float(z_drop_m)) | (n < min_lift_points)
        stable = (z < _as_float(z_stab_m)) & (theta < _as_float(theta_stab_deg))
    code = np.where(stable, CODE_STABLE, CODE_UNSTABLE)
    code = np.where(drop, CODE_DROP, code)
    code = np.where(valid, code, CODE_INVALID)
    return code.astype(np.int8)


def reward_arrays(
    theta_deg: npt.ArrayLike,
    z_m: npt.ArrayLike,
    codes: npt.ArrayLike,
    *,
    theta_stab_deg: npt.ArrayLike,
    z_stab_m: npt.ArrayLike,
    r_base: npt.ArrayLike,
    r_stable_bonus: npt.ArrayLike,
    r_align_bonus: npt.ArrayLike,
    r_drop: npt.ArrayLike,
    k_theta: npt.ArrayLike,
    k_z: npt.ArrayLike,
    r_invalid: npt.ArrayLike,
) -> FloatArray:
    """Reward of each regime code, eq. 4.2, with broadcasting of constants against metrics."""
    theta = _as_float(theta_deg)
    z = _as_float(z_m)
    c = np.asarray(codes)
    r_stable = _as_float(r_base) + _as_float(r_stable_bonus) + _as_float(r_align_bonus)
    with np.errstate(invalid="ignore"):
        unstable = (
            _as_float(r_base)
            - _as_float(k_theta) * np.maximum(0.0, theta - _as_float(theta_stab_deg))
            - _as_float(k_z) * np.maximum(0.0, z - _as_float(z_stab_m))
        )
    out = np.where(c == CODE_UNSTABLE, unstable, 0.0)
    out = np.where(c == CODE_STABLE, r_stable, out)
    out = np.where(c == CODE_DROP, r_drop, out)
    out = np.where(c == CODE_INVALID, r_invalid, out)
    return np.asarray(out, dtype=np.float64)


def compute_rewards(
    theta_deg: npt.ArrayLike,
    z_m: npt.ArrayLike,
    *,
    n_lift: npt.ArrayLike | None = None,
    is_valid: npt.ArrayLike | None = None,
    constants: RewardConstants | None = None,
    min_lift_points: int = MIN_LIFT_POINTS,
) -> tuple[FloatArray, npt.NDArray[np.int8]]:
    """Rewards and regime codes of trials (scalars or 1-D arrays of equal length).

    ``n_lift`` None skips the point-count test; ``is_valid`` None means every trial valid.
    Invalid trials get ``r_invalid`` (the grid's penalty; major-axis never executes them).
    """
    if min_lift_points < 0:
        msg = f"min_lift_points must be non-negative, got {min_lift_points}"
        raise ValueError(msg)
    c = constants if constants is not None else RewardConstants()
    theta = _as_float(theta_deg)
    z = _as_float(z_m)
    if theta.shape != z.shape:
        msg = f"theta_deg and z_m differ in shape: {theta.shape} vs {z.shape}"
        raise ValueError(msg)
    n = np.full(theta.shape, np.nan) if n_lift is None else _as_float(n_lift)
    valid = np.ones(theta.shape, bool) if is_valid is None else np.asarray(is_valid, bool)
    for name, arr in (("n_lift", n), ("is_valid", valid)):
        if arr.shape != theta.shape:
            msg = f"{name} has shape {arr.shape}, expected {theta.shape}"
            raise ValueError(msg)
    codes = classify_arrays(
        theta,
        z,
        n,
        valid,
        theta_stab_deg=c.theta_stab_deg,
        z_stab_m=c.z_stab_m,
        z_drop_m=c.z_drop_m,
        min_lift_points=min_lift_points,
    )
    rewards = reward_arrays(
        theta,
        z,
        codes,
        theta_stab_deg=c.theta_stab_deg,
        z_stab_m=c.z_stab_m,
        r_base=c.r_base,
        r_stable_bonus=c.r_stable_bonus,
        r_align_bonus=c.r_align_bonus,
        r_drop=c.r_drop,
        k_theta=c.k_theta,
        k_z=c.k_z,
        r_invalid=c.r_invalid,
    )
    return rewards, codes


def compute_reward(
    theta_deg: float,
    z_m: float,
    *,
    n_lift: int | None = None,
    is_valid: bool = True,
    constants: RewardConstants | None = None,
    min_lift_points: int = MIN_LIFT_POINTS,
) -> tuple[float, str]:
    """Reward and regime label of one trial (the online loop's call)."""
    rewards, codes = compute_rewards(
        np.array([theta_deg]),
        np.array([z_m]),
        n_lift=np.array([np.nan if n_lift is None else float(n_lift)]),
        is_valid=np.array([is_valid]),
        constants=constants,
        min_lift_points=min_lift_points,
    )
    return float(rewards[0]), REGIMES[int(codes[0])]


def regime_labels(codes: npt.ArrayLike) -> list[str]:
    """Regime codes to labels."""
    return [REGIMES[int(c)] for c in np.asarray(codes).ravel()]


__all__ = [
    "CODE_DROP",
    "CODE_INVALID",
    "CODE_STABLE",
    "CODE_UNSTABLE",
    "MIN_LIFT_POINTS",
    "REGIMES",
    "REGIME_DROP",
    "REGIME_INVALID",
    "REGIME_STABLE",
    "REGIME_UNSTABLE",
    "RewardConstants",
    "classify_arrays",
    "compute_reward",
    "compute_rewards",
    "field_names",
    "regime_labels",
    "reward_arrays",
]
