"""Q-learning (eq. 4.1), the online/replay QTable and the epsilon-greedy policy."""

from __future__ import annotations

import numpy as np
import polars as pl
import pytest

from comgrasp.analysis.learning.ablation import replay_table
from comgrasp.analysis.learning.qlearning import (
    QTable,
    replay,
    td_update,
)
from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.dataset.reward import compute_reward
from comgrasp.dataset.schema import validate
from comgrasp.dataset.stability_params import MIN_LIFT_POINTS as MIN_LIFT
from comgrasp.grasping.state_keys import major_axis_key
from comgrasp.protocol.policy import (
    EpsilonGreedyPolicy,
    greedy_index,
)
from comgrasp.protocol.policy_params import EpsilonSchedule


def test_seed_q_about_30_after_five_stable_trials() -> None:
    table = QTable()
    for _ in range(5):
        table.update("s", 1, 120.0)
    assert table.q("s", 1) == pytest.approx(29.8504, abs=1e-3)
    assert 29.0 < table.q("s", 1) < 31.0
    assert table.visits("s", 1) == 5


def test_terminal_bootstrap() -> None:
    table = QTable(QLearningParams(bootstrap="terminal"))
    for _ in range(5):
        table.update("s", 1, 120.0)
    assert table.q("s", 1) == pytest.approx(120.0 * (1 - 0.95**5))


def test_update_order_and_same_state_max() -> None:
    table = QTable(QLearningParams(alpha=0.3, gamma=0.7, q_init=2.0))
    assert list(table.q_values("new")) == [2.0] * 5
    table.update("s", 0, 10.0)
    b, a = table.update("s", 3, -7.0)
    q0 = (1.0 - 0.3) * 2.0 + 0.3 * (10.0 + 0.7 * 2.0)
    assert table.q("s", 0) == q0
    assert b == 2.0
    assert a == (1.0 - 0.3) * 2.0 + 0.3 * (-7.0 + 0.7 * max(q0, 2.0))
    assert a == td_update(2.0, -7.0, max(q0, 2.0), alpha=0.3, gamma=0.7)
    rows = table.rows()
    assert [(r["action"], r["visits"]) for r in rows] == [(0, 1), (3, 1)]


@pytest.mark.parametrize(
    "kwargs",
    [{"alpha": 0.0}, {"alpha": 1.5}, {"gamma": -0.1}, {"gamma": 1.1}, {"bootstrap": "next"}],
)
def test_params_reject_nonsense(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        QLearningParams(**kwargs)  # type: ignore[arg-type]


def test_bad_slot_and_reward() -> None:
    table = QTable()
    with pytest.raises(ValueError, match="slot 5"):
        table.update("s", 5, 1.0)
    with pytest.raises(ValueError, match="finite"):
        table.update("s", 0, float("nan"))


def test_replay_equals_online_loop_bit_for_bit() -> None:
    """An online loop (policy + QTable) logged to a table; the replay gives the same Q bits."""
    rng = np.random.default_rng(11)
    policy = EpsilonGreedyPolicy(EpsilonSchedule(0.5, 0.95, 0.05), rng=rng)
    table = QTable()
    state = major_axis_key("bar", 0.0)
    valid = [0, 1, 2]
    rows = []
    for t in range(40):
        choice = policy.choose(table.q_values(state), valid)
        theta = abs(float(rng.normal(0, 3))) + 6.0 * choice.index
        reward, regime = compute_reward(theta, 0.001, n_lift=4000)
        before, after = table.update(state, choice.index, reward)
        rows.append(
            {
                "trial": t,
                "action": choice.index,
                "state_key": state,
                "is_valid": True,
                "theta_deg": theta,
                "z_m": 0.001,
                "delta_theta_deg": theta,
                "delta_z_m": 0.001,
                "n_lift": 4000.0,
                "reward": reward,
                "regime": regime,
                "q_before": before,
                "q_after": after,
                "epsilon": choice.epsilon,
                "explored": choice.explored,
            }
        )
    df = validate(pl.DataFrame(rows), source="online.parquet")
    (rep,) = replay_table(df, min_lift_points=MIN_LIFT)
    assert rep.result.q_after.tolist() == df["q_after"].to_list()
    assert rep.result.q_before.tolist() == df["q_before"].to_list()
    # recomputing the rewards with the same constants changes nothing either
    from comgrasp.dataset.reward_constants import RewardConstants

    (rep2,) = replay_table(df, constants=RewardConstants(), min_lift_points=MIN_LIFT)
    assert rep2.result.q_after.tolist() == df["q_after"].to_list()
    assert rep.best == int(np.argmax(table.q_values(state)[valid]))


def test_replay_rejects_length_mismatch() -> None:
    with pytest.raises(ValueError, match="differ in length"):
        replay(["a", "b"], [0], [1.0, 2.0])


def test_greedy_ties_lowest_index_and_allowed() -> None:
    assert greedy_index([1.0, 3.0, 3.0, 0.0]) == 1
    assert greedy_index([5.0, 3.0, 3.0, 9.0], allowed=[2, 1]) == 1
    with pytest.raises(ValueError, match="no allowed"):
        greedy_index([1.0], allowed=[])


def test_policy_decay_record_and_determinism() -> None:
    def run(seed: int) -> list[tuple[int, float, bool]]:
        pol = EpsilonGreedyPolicy(EpsilonSchedule(0.8, 0.5, 0.1), rng=np.random.default_rng(seed))
        return [
            (c.index, c.epsilon, c.explored)
            for c in (pol.choose(np.array([0.0, 1.0, 0.0, 0.0, 0.0]), [0, 1, 2]) for _ in range(8))
        ]

    a = run(5)
    assert a == run(5)
    assert [e for _, e, _ in a] == [0.8, 0.4, 0.2, 0.1, 0.1, 0.1, 0.1, 0.1]
    assert all(i in (0, 1, 2) for i, _, _ in a)
    assert all(i == 1 for i, _, explored in a if not explored)


def test_policy_epsilon_zero_is_greedy_and_rng_required() -> None:
    pol = EpsilonGreedyPolicy(EpsilonSchedule(0.0, 1.0, 0.0), rng=np.random.default_rng(0))
    assert {pol.choose([0.0, -1.0, 2.0]).index for _ in range(20)} == {2}
    with pytest.raises(TypeError, match="Generator"):
        EpsilonGreedyPolicy(rng=np.random.RandomState(0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="epsilon_min"):
        EpsilonSchedule(0.1, 0.9, 0.5)
