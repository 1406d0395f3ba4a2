"""Reward shaping of eq. 4.2 (seed file 000_9de0d789c8269500.txt, section 4.3), vectorized.

The same elementwise formula serves one trial (the twin's online loop), a trial table
(the replay) and a (configurations x trials) grid (the ablation): numpy broadcasting of the
constants against the metrics, with the operations in one fixed order, so every path gives
the same float64 bits. The constants themselves (:class:`RewardConstants`) live in the
numpy-free :mod:`comgrasp.dataset.reward_constants` and are re-exported here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Final, TypeAlias

import numpy as np
import numpy.typing as npt

from comgrasp.dataset.reward_constants import RewardConstants
from comgrasp.dataset.stability_params import MIN_LIFT_POINTS

FloatArray = npt.NDArray[np.float64]

#: The constants of eq. 4.2 as the formula takes them: a :class:`RewardConstants`, or every
#: constant by its field name, each a number or an array broadcast against the metrics (one
#: value per configuration of a sweep).
RewardTerms: TypeAlias = RewardConstants | Mapping[str, npt.ArrayLike]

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


def _as_float(x: npt.ArrayLike) -> FloatArray:
    return np.asarray(x, dtype=np.float64)


def _by_name(constants: RewardTerms) -> dict[str, FloatArray]:
    """Each constant as a float64 array, by name."""
    terms = constants.to_dict() if isinstance(constants, RewardConstants) else constants
    return {name: _as_float(value) for name, value in terms.items()}


def classify_arrays(
    theta_deg: npt.ArrayLike,
    z_m: npt.ArrayLike,
    n_lift: npt.ArrayLike,
    is_valid: npt.ArrayLike,
    constants: RewardTerms,
    *,
    min_lift_points: int = MIN_LIFT_POINTS,
) -> npt.NDArray[np.int8]:
    """Regime codes (``CODE_*``) with broadcasting of thresholds against metrics.

    ``theta_deg`` = Theta = |dtheta| (deg), ``z_m`` = Z = |dz| (m). NaN in either means the
    metric could not be measured and counts as a drop (seed eq. 4.2). NaN ``n_lift`` means
    "not recorded" and skips the point-count test. Of ``constants`` the thresholds
    ``theta_stab_deg``, ``z_stab_m`` and ``z_drop_m`` are read.
    """
    k = _by_name(constants)
    theta = _as_float(theta_deg)
    z = _as_float(z_m)
    n = _as_float(n_lift)
    valid = np.asarray(is_valid, dtype=bool)
    with np.errstate(invalid="ignore"):
        drop = np.isnan(theta) | np.isnan(z) | (z > k["z_drop_m"]) | (n < min_lift_points)
        stable = (z < k["z_stab_m"]) & (theta < k["theta_stab_deg"])
    code = np.where(stable, CODE_STABLE, CODE_UNSTABLE)
    code = np.where(drop, CODE_DROP, code)
    code = np.where(valid, code, CODE_INVALID)
    return code.astype(np.int8)


def reward_arrays(
    theta_deg: npt.ArrayLike,
    z_m: npt.ArrayLike,
    codes: npt.ArrayLike,
    constants: RewardTerms,
) -> FloatArray:
    """Reward of each regime code, eq. 4.2, with broadcasting of constants against metrics
    (every constant of ``constants`` but ``z_drop_m``, which only the regime reads)."""
    k = _by_name(constants)
    theta = _as_float(theta_deg)
    z = _as_float(z_m)
    c = np.asarray(codes)
    r_stable = k["r_base"] + k["r_stable_bonus"] + k["r_align_bonus"]
    with np.errstate(invalid="ignore"):
        unstable = (
            k["r_base"]
            - k["k_theta"] * np.maximum(0.0, theta - k["theta_stab_deg"])
            - k["k_z"] * np.maximum(0.0, z - k["z_stab_m"])
        )
    out = np.where(c == CODE_UNSTABLE, unstable, 0.0)
    out = np.where(c == CODE_STABLE, r_stable, out)
    out = np.where(c == CODE_DROP, k["r_drop"], out)
    out = np.where(c == CODE_INVALID, k["r_invalid"], out)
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
    codes = classify_arrays(theta, z, n, valid, c, min_lift_points=min_lift_points)
    return reward_arrays(theta, z, codes, c), codes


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
    "REGIMES",
    "REGIME_DROP",
    "REGIME_INVALID",
    "REGIME_STABLE",
    "REGIME_UNSTABLE",
    "RewardTerms",
    "classify_arrays",
    "compute_reward",
    "compute_rewards",
    "regime_labels",
    "reward_arrays",
]
