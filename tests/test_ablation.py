"""The ablation sweep: exact equality with the scalar replay, tau, a* changes, Dask."""

from __future__ import annotations

import itertools

import numpy as np
import polars as pl
import pytest
from scipy import stats as sps

from comgrasp.analysis.learning.ablation import (
    AblationGrid,
    ablate_sequence,
    kendall_tau_b,
    replay_sequence,
    run_ablation,
    sequence_from_trials,
    sweep_sequence,
)
from comgrasp.analysis.synthetic import synthetic_trials
from comgrasp.dataset.qlearning_params import (
    Bootstrap,
    QLearningParams,
)
from comgrasp.dataset.reward_constants import RewardConstants
from comgrasp.dataset.stability_params import MIN_LIFT_POINTS as MIN_LIFT


@pytest.fixture(scope="module")
def major() -> pl.DataFrame:
    return synthetic_trials(np.random.default_rng(1), n_trials=40, valid_actions=(0, 1, 2, 3))


@pytest.fixture(scope="module")
def grid() -> pl.DataFrame:
    return synthetic_trials(
        np.random.default_rng(2), n_trials=36, strategy="grid", invalid_cells=((0, 1),)
    )


@pytest.mark.parametrize("bootstrap", ["same_state", "terminal"])
@pytest.mark.parametrize("which", ["major", "grid"])
def test_every_configuration_equals_scalar_replay(
    which: str, bootstrap: Bootstrap, request: pytest.FixtureRequest
) -> None:
    df = request.getfixturevalue(which)
    seq = sequence_from_trials(df)
    g = AblationGrid(
        alpha=(0.01, 0.05),
        gamma=(0.0, 0.95),
        reward={"r_drop": (-500.0, -2000.0), "k_theta": (10.0, 50.0)},
    )
    configs = g.configurations()
    q = sweep_sequence(seq, configs, bootstrap=bootstrap, min_lift_points=MIN_LIFT)
    for c in range(g.size):
        params = QLearningParams(
            alpha=float(configs["alpha"][c]), gamma=float(configs["gamma"][c]), bootstrap=bootstrap
        )
        consts = RewardConstants(
            r_drop=float(configs["r_drop"][c]), k_theta=float(configs["k_theta"][c])
        )
        rep = replay_sequence(seq, params=params, constants=consts, min_lift_points=MIN_LIFT)
        for s, state in enumerate(seq.states):
            assert q[s, :, c].tolist() == rep.result.table.q_values(state).tolist()


@pytest.mark.parametrize(
    "g",
    [
        AblationGrid(reward={"r_drop": (-500.0, -1000.0, -2000.0), "theta_stab_deg": (2.0, 8.0)}),
        AblationGrid(alpha=(0.02, 0.2, 1.0), gamma=(0.3,)),
    ],
)
def test_reward_only_and_learning_only_grids(major: pl.DataFrame, g: AblationGrid) -> None:
    seq = sequence_from_trials(major)
    configs = g.configurations()
    q = sweep_sequence(seq, configs, min_lift_points=MIN_LIFT)
    for c in range(g.size):
        params = QLearningParams(alpha=float(configs["alpha"][c]), gamma=float(configs["gamma"][c]))
        consts = RewardConstants(
            r_drop=float(configs["r_drop"][c]), theta_stab_deg=float(configs["theta_stab_deg"][c])
        )
        rep = replay_sequence(seq, params=params, constants=consts, min_lift_points=MIN_LIFT)
        assert q[0, :, c].tolist() == rep.result.table.q_values(seq.states[0]).tolist()


def test_baseline_reproduces_logged_q(major: pl.DataFrame) -> None:
    seq = sequence_from_trials(major)
    base = {"alpha": np.array([0.05]), "gamma": np.array([0.95])}
    base.update({k: np.array([v]) for k, v in RewardConstants().to_dict().items()})
    q = sweep_sequence(seq, base, min_lift_points=MIN_LIFT)
    last = major.sort("trial").tail(1)
    assert q[0, int(last["action"][0]), 0] == last["q_after"][0]
    rep = replay_sequence(seq, min_lift_points=MIN_LIFT)
    assert rep.result.q_after.tolist() == major["q_after"].to_list()


def test_kendall_tau_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    y = np.array([3.0, 1.0, 2.0, 2.0, -1.0])
    x = rng.integers(0, 3, (50, 5)).astype(float)
    tau = kendall_tau_b(x, y)
    for row, t in zip(x, tau, strict=True):
        expected = sps.kendalltau(row, y).statistic
        if np.isnan(expected):
            assert np.isnan(t)
        else:
            assert t == pytest.approx(expected)


def test_ablation_table_and_changed_best(major: pl.DataFrame) -> None:
    seq = sequence_from_trials(major)
    g = AblationGrid(
        alpha=(0.05,),
        gamma=(0.95,),
        reward={"r_stable_bonus": (50.0, -200.0), "k_theta": (50.0, 0.0)},
    )
    out = ablate_sequence(seq, g, min_lift_points=MIN_LIFT)
    assert out.height == 4
    base = out.filter((pl.col("r_stable_bonus") == 50.0) & (pl.col("k_theta") == 50.0))
    assert base["differs"].to_list() == [False]
    assert base["kendall_tau"][0] == pytest.approx(1.0)
    assert base["best_action"][0] == replay_sequence(seq, min_lift_points=MIN_LIFT).best
    assert base["best_q"][0] == replay_sequence(seq, min_lift_points=MIN_LIFT).best_q
    # stable grasps worth less than unstable ones (no penalties): a* moves
    flipped = out.filter((pl.col("r_stable_bonus") == -200.0) & (pl.col("k_theta") == 0.0))
    assert flipped["differs"].to_list() == [True]
    assert flipped["best_action"][0] != base["best_action"][0]
    assert (out["differs"] == (out["best_action"] != out["baseline_best_action"])).all()


def test_grid_ablation_keys(grid: pl.DataFrame) -> None:
    grid_seq = sequence_from_trials(grid)
    out = ablate_sequence(grid_seq, AblationGrid(gamma=(0.0, 0.5)), min_lift_points=MIN_LIFT)
    assert {"best_cell_i", "best_cell_j", "baseline_best_cell_i"} <= set(out.columns)
    assert out["best_cell_i"].null_count() == 0


def test_candidates_add_unexecuted_valid_actions(major: pl.DataFrame) -> None:
    cands = pl.DataFrame(
        {
            "session": ["synthetic"] * 5,
            "episode": [0] * 5,
            "action": [0, 1, 2, 3, 4],
            "is_valid": [True] * 5,
            "invalid_reason": [""] * 5,
        }
    )
    seq = sequence_from_trials(major, candidates=cands)
    assert seq.choices == (0, 1, 2, 3, 4)
    assert sequence_from_trials(major).choices == (0, 1, 2, 3)


def test_aborted_trials_are_skipped(major: pl.DataFrame) -> None:
    aborted = major.with_columns(
        pl.when(pl.col("trial") == 5)
        .then(pl.lit("aborted"))
        .otherwise(pl.col("status"))
        .alias("status")
    )
    seq = sequence_from_trials(aborted)
    assert 5 not in seq.trials.tolist() and len(seq.trials) == major.height - 1


def test_grid_validation() -> None:
    with pytest.raises(ValueError, match="unknown reward constant"):
        AblationGrid(reward={"r_dorp": (1.0,)})
    with pytest.raises(ValueError, match="alpha"):
        AblationGrid(alpha=(0.0,))
    with pytest.raises(ValueError, match="z_stab_m"):
        AblationGrid(reward={"z_stab_m": (0.1,)}).configurations()
    assert (
        AblationGrid(alpha=(0.1, 0.2), gamma=(0.5,), reward={"r_drop": (1.0, 2.0, 3.0)}).size == 6
    )


def test_configurations_are_the_cartesian_product() -> None:
    g = AblationGrid(alpha=(0.01, 0.1), gamma=(0.0, 0.9), reward={"r_drop": (-1.0, -2.0)})
    c = g.configurations()
    got = set(zip(c["alpha"], c["gamma"], c["r_drop"], strict=True))
    assert got == set(itertools.product((0.01, 0.1), (0.0, 0.9), (-1.0, -2.0)))
    assert (c["r_base"] == 35.0).all()


@pytest.mark.slow
def test_dask_local_cluster_gives_identical_results(major: pl.DataFrame) -> None:
    from distributed import LocalCluster

    two = pl.concat([major, major.with_columns(pl.lit("second").alias("session"))])
    g = AblationGrid(
        alpha=(0.01, 0.05, 0.1),
        gamma=(0.0, 0.5, 0.95),
        reward={"r_drop": (-500.0, -1000.0, -2000.0)},
    )
    local = run_ablation(two, g, min_lift_points=MIN_LIFT)
    with LocalCluster(  # type: ignore[no-untyped-call]
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        remote = run_ablation(two, g, scheduler=cluster.scheduler_address, min_lift_points=MIN_LIFT)
    assert local.height == 2 * 27
    assert remote.equals(local)


def test_invalid_rows_of_a_major_axis_log_earn_no_r_invalid() -> None:
    """R_invalid is the grid pipeline's (seed 4.3); a major-axis log's invalid row is skipped."""
    from comgrasp.analysis.learning.ablation import sequence_from_trials
    from comgrasp.analysis.synthetic import synthetic_trials

    df = synthetic_trials(np.random.default_rng(3), n_trials=10)
    flagged = df.with_columns(
        pl.when(pl.col("trial") == 4).then(False).otherwise(pl.col("is_valid")).alias("is_valid")
    )
    seq = sequence_from_trials(flagged)
    assert 4 not in seq.trials.tolist() and seq.trials.size == 9
    grid = synthetic_trials(
        np.random.default_rng(2), n_trials=36, strategy="grid", invalid_cells=((0, 1),)
    )
    grid_seq = sequence_from_trials(grid)
    assert (~grid_seq.is_valid).any()  # the grid keeps its invalid cells: they earn R_invalid


def test_both_baselines_are_named_and_agree_across_routes(major: pl.DataFrame) -> None:
    """The logged and the replayed learning come out under their own names, and the same
    whether the re-measured trials arrive as a replayed table (online_* columns beside) or
    with the recorded trials as the baseline (the --stability route)."""
    from comgrasp.analysis.learning.ablation import ablate_trialset
    from comgrasp.dataset.trialset import TrialSet

    # a "re-measurement" that tips a few trials: other metrics, other rewards
    shift = np.where(np.arange(major.height) % 3 == 0, 25.0, 0.0)
    theta = pl.Series(major["theta_deg"].to_numpy() + shift)
    remeasured = major.with_columns(theta.alias("theta_deg"))
    from comgrasp.dataset.reward import compute_rewards

    rewards, _ = compute_rewards(
        remeasured["theta_deg"].to_numpy(),
        remeasured["z_m"].to_numpy(),
        n_lift=remeasured["n_lift"].cast(pl.Float64).to_numpy(),
        is_valid=remeasured["is_valid"].to_numpy(),
    )
    remeasured = remeasured.with_columns(pl.Series("reward", rewards))
    online = [pl.col(n).alias(f"online_{n}") for n in ("theta_deg", "z_m", "n_lift", "reward")]
    table = remeasured.with_columns(major.select(online).get_columns())
    grid = AblationGrid(alpha=(0.05, 0.5), gamma=(0.95,))
    by_table = ablate_trialset(TrialSet(table), grid)
    by_route = ablate_trialset(TrialSet(remeasured), grid, baseline=TrialSet(major))
    names = ["logged_best_action", "logged_best_q", "differs_from_logged", "kendall_tau_logged"]
    names += [n.replace("logged", "replayed") for n in names]
    assert by_table.select(names).equals(by_route.select(names))
    # the logged learning is the recorded trials' own replay; the replayed one the table's
    logged_only = ablate_trialset(TrialSet(major), grid)
    assert by_table["logged_best_q"].equals(logged_only["replayed_best_q"])
    assert not by_table["logged_best_q"].equals(by_table["replayed_best_q"])
