"""Reward shaping of eq. 4.2: regimes, values, NaN handling, vectorization."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comgrasp.dataset.reward import (
    CODE_DROP,
    CODE_INVALID,
    CODE_STABLE,
    CODE_UNSTABLE,
    classify_arrays,
    compute_reward,
    compute_rewards,
    reward_arrays,
)
from comgrasp.dataset.reward_constants import (
    RewardConstants,
    field_names,
)


def test_defaults_are_the_seeds() -> None:
    c = RewardConstants()
    assert (c.theta_stab_deg, c.z_stab_m, c.z_drop_m) == (5.0, 0.005, 0.075)
    assert (c.r_base, c.r_stable_bonus, c.r_align_bonus) == (35.0, 50.0, 35.0)
    assert (c.r_drop, c.k_theta, c.k_z, c.r_invalid) == (-1000.0, 50.0, 200.0, -5000.0)
    assert c.r_stable == 120.0
    assert field_names() == (
        "theta_stab_deg",
        "z_stab_m",
        "z_drop_m",
        "r_base",
        "r_stable_bonus",
        "r_align_bonus",
        "r_drop",
        "k_theta",
        "k_z",
        "r_invalid",
    )


@pytest.mark.parametrize(
    ("theta", "z", "n_lift", "valid", "reward", "regime"),
    [
        (1.0, 0.001, 5000, True, 120.0, "stable"),
        (10.0, 0.01, 5000, True, 35.0 - 50.0 * 5.0 - 200.0 * 0.005, "unstable"),
        (5.0, 0.001, 5000, True, 35.0, "unstable"),  # Theta == Theta_stab is not stable
        (1.0, 0.005, 5000, True, 35.0, "unstable"),  # Z == Z_stab is not stable
        (80.0, 0.02, 5000, True, 35.0 - 50.0 * 75.0 - 200.0 * 0.015, "unstable"),
        (math.nan, 0.001, 5000, True, -1000.0, "drop"),
        (1.0, math.nan, 5000, True, -1000.0, "drop"),
        (1.0, 0.0751, 5000, True, -1000.0, "drop"),
        (1.0, 0.075, 5000, True, 35.0 - 200.0 * 0.07, "unstable"),  # Z == Z_drop is no drop
        (1.0, 0.001, 1799, True, -1000.0, "drop"),
        (1.0, 0.001, 1800, True, 120.0, "stable"),
        (1.0, 0.001, None, True, 120.0, "stable"),  # not recorded: no point-count test
        (1.0, 0.001, 5000, False, -5000.0, "invalid"),
        (math.nan, math.nan, 0, False, -5000.0, "invalid"),
    ],
)
def test_regimes_and_values(
    theta: float, z: float, n_lift: int | None, valid: bool, reward: float, regime: str
) -> None:
    r, label = compute_reward(theta, z, n_lift=n_lift, is_valid=valid)
    assert label == regime
    assert r == pytest.approx(reward, abs=1e-9)


def test_vectorized_equals_scalar_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    theta = rng.uniform(0, 20, 200)
    z = rng.uniform(0, 0.02, 200)
    z[::23] = 0.08
    theta[::17] = np.nan
    n = rng.integers(1000, 6000, 200).astype(float)
    valid = rng.random(200) > 0.1
    c = RewardConstants(r_drop=-1234.5, k_theta=7.25)
    rewards, codes = compute_rewards(theta, z, n_lift=n, is_valid=valid, constants=c)
    for k in range(200):
        r, _ = compute_reward(theta[k], z[k], n_lift=int(n[k]), is_valid=valid[k], constants=c)
        assert r == rewards[k]
    assert set(np.unique(codes)) == {CODE_INVALID, CODE_DROP, CODE_STABLE, CODE_UNSTABLE}


def test_broadcast_over_configurations_matches_each_configuration() -> None:
    rng = np.random.default_rng(4)
    theta = rng.uniform(0, 20, 50)
    z = rng.uniform(0, 0.02, 50)
    valid = np.ones(50, bool)
    n = np.full(50, 5000.0)
    k_theta = np.array([10.0, 50.0, 90.0])[:, None]
    th_stab = np.array([2.0, 5.0, 8.0])[:, None]
    c0 = RewardConstants()
    swept = {**c0.to_dict(), "k_theta": k_theta, "theta_stab_deg": th_stab}
    codes = classify_arrays(theta, z, n, valid, swept)
    grid = reward_arrays(theta, z, codes, swept)
    assert grid.shape == (3, 50)
    for row in range(3):
        c = c0.with_values(k_theta=float(k_theta[row, 0]), theta_stab_deg=float(th_stab[row, 0]))
        expected, _ = compute_rewards(theta, z, n_lift=n, is_valid=valid, constants=c)
        np.testing.assert_array_equal(grid[row], expected)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"theta_stab_deg": -1.0},
        {"z_stab_m": 0.0},
        {"z_stab_m": 0.1, "z_drop_m": 0.075},
        {"k_theta": -5.0},
        {"r_drop": math.nan},
        {"r_base": "35"},
    ],
)
def test_rejects_nonsense(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        RewardConstants(**kwargs)  # type: ignore[arg-type]


def test_with_values_and_from_mapping() -> None:
    c = RewardConstants.from_mapping({"r_drop": -500})
    assert c.r_drop == -500.0 and c.r_base == 35.0
    assert c.to_dict()["r_drop"] == -500.0
    with pytest.raises(ValueError, match="unknown reward constant"):
        RewardConstants().with_values(r_dorp=1.0)


def test_shape_mismatch_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="differ in shape"):
        compute_rewards(np.zeros(3), np.zeros(4))
