"""The twin as a science instrument, and as a deterministic source of sessions.

It must behave like the thesis's lab closely enough that the analysis means something: grasps
near the true CoM hold, far ones pitch or drop, the measured pitch changes sign across the CoM,
moving the weight moves the stable region, and training then selects the action nearest the
CoM. And it must be reproducible: same arguments, same bytes; replay equals online.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from comgrasp.analysis.learning.ablation import replay_table
from comgrasp.analysis.stability.replay import remeasure_table
from comgrasp.dataset.reward import compute_rewards
from comgrasp.dataset.reward_constants import RewardConstants
from comgrasp.dataset.session import open_session
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.numeric_platform import REPLAY_TOLERANCE_DEG, REPLAY_TOLERANCE_M
from comgrasp.sim.cell import TwinConfig, TwinSession, run_twin_session
from same_bytes import assert_same_trees, digest

SEEDS = (0, 1)
OBJECTS = ("handle_b_left", "handle_b_right")  # one geometry, the weight in two slots


@pytest.fixture(scope="module")
def handle_sessions(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], TwinSession]:
    """Training sessions of one geometry with the weight left and right, over two seeds."""
    root = tmp_path_factory.mktemp("twin")
    return {
        (oid, seed): run_twin_session(
            TwinConfig(object_id=oid, trials=15, validate=0, seed=seed, compression="lz4"),
            root / f"{oid}_{seed}",
        )
        for oid in OBJECTS
        for seed in SEEDS
    }


def _pooled(sessions: dict[tuple[str, int], TwinSession], oid: str) -> pl.DataFrame:
    return pl.concat(
        [open_session(s.path).trials for (o, _), s in sessions.items() if o == oid],
        how="diagonal_relaxed",
    )


def _com_offset(session: TwinSession) -> float:
    """Ground-truth CoM along the major axis, from the centroid the offsets start at."""
    record = open_session(session.path).metadata["comgrasp.object"]
    return float(record["com_axis_offset_m"])


def _nearest_valid_action(session: TwinSession) -> int:
    com_x = _com_offset(session)
    valid = [c for c in session.candidates if c.is_valid]
    return min(valid, key=lambda c: abs(c.offset_m - com_x)).index


@pytest.mark.slow
def test_grasps_near_the_com_hold_far_ones_do_not(
    handle_sessions: dict[tuple[str, int], TwinSession],
) -> None:
    for oid in OBJECTS:
        session = handle_sessions[(oid, SEEDS[0])]
        com_x = _com_offset(session)
        trials = _pooled(handle_sessions, oid).filter(pl.col("is_valid"))
        per_action = trials.group_by("action").agg(
            (pl.col("regime") == "stable").mean().alias("success"),
            pl.col("grasp_offset").first().alias("offset"),
        )
        near = per_action.filter((pl.col("offset") - com_x).abs() < 0.02)
        far = per_action.filter((pl.col("offset") - com_x).abs() > 0.06)
        assert near.height >= 1 and far.height >= 1, per_action
        assert near["success"].min() >= 0.8, per_action  # type: ignore[operator]
        assert far["success"].max() <= 0.2, per_action  # type: ignore[operator]


@pytest.mark.slow
def test_measured_pitch_flips_sign_across_the_com(
    handle_sessions: dict[tuple[str, int], TwinSession],
) -> None:
    """With the weight on the right, grasps left and right of the CoM pitch opposite ways."""
    session = handle_sessions[("handle_b_right", SEEDS[0])]
    com_x = _com_offset(session)
    trials = _pooled(handle_sessions, "handle_b_right").filter(
        pl.col("is_valid") & (pl.col("flag") == "") & pl.col("delta_theta_deg").is_not_nan()
    )
    left = trials.filter(pl.col("grasp_offset") < com_x)["delta_theta_deg"]
    right = trials.filter(pl.col("grasp_offset") > com_x)["delta_theta_deg"]
    assert left.len() >= 3 and right.len() >= 3
    assert np.sign(left.median()) == -np.sign(right.median())  # type: ignore[arg-type]
    # and the physics' own pitch agrees in magnitude with what the camera measured
    measured = trials["delta_theta_deg"].abs().to_numpy()
    truth = trials["pitch_true_deg"].abs().to_numpy()
    assert np.max(np.abs(measured - truth)) < 1.5


@pytest.mark.slow
def test_moving_the_weight_moves_the_stable_region(
    handle_sessions: dict[tuple[str, int], TwinSession],
) -> None:
    def stable_offset(oid: str) -> float:
        stable = _pooled(handle_sessions, oid).filter(pl.col("regime") == "stable")
        assert stable.height > 0
        return float(stable["grasp_offset"].mean())  # type: ignore[arg-type]

    left, right = stable_offset("handle_b_left"), stable_offset("handle_b_right")
    assert right - left > 0.05  # the slots are 7 cm off centre on either side


@pytest.mark.slow
def test_training_selects_the_action_nearest_the_com(
    handle_sessions: dict[tuple[str, int], TwinSession],
) -> None:
    hits = [s.best == _nearest_valid_action(s) for s in handle_sessions.values()]
    assert sum(hits) >= len(hits) - 1, [(k, s.best) for k, s in handle_sessions.items()]


@pytest.mark.slow
def test_recorded_rewards_and_q_equal_their_recomputation(
    handle_sessions: dict[tuple[str, int], TwinSession],
) -> None:
    for session in handle_sessions.values():
        opened = open_session(session.path)
        trials = opened.trials
        lift = SessionConfig.from_mapping(opened.config).min_lift_points
        rewards, _ = compute_rewards(
            trials["theta_deg"].fill_null(np.nan).to_numpy(),
            trials["z_m"].fill_null(np.nan).to_numpy(),
            n_lift=trials["n_lift"].to_numpy(),
            is_valid=trials["is_valid"].to_numpy(),
            constants=RewardConstants(),
        )
        np.testing.assert_array_equal(rewards, trials["reward"].to_numpy())
        [replayed] = replay_table(trials, constants=RewardConstants(), min_lift_points=lift)
        np.testing.assert_array_equal(replayed.result.rewards, trials["reward"].to_numpy())
        np.testing.assert_array_equal(replayed.result.q_after, trials["q_after"].to_numpy())


def test_same_arguments_give_the_same_bytes(tmp_path: Path) -> None:
    config = TwinConfig(object_id="bar_a_left", trials=3, validate=1, seed=4)
    for sub in ("a", "b"):
        run_twin_session(config, tmp_path / sub / "session")
    assert_same_trees(tmp_path / "a" / "session", tmp_path / "b" / "session")
    other = run_twin_session(
        TwinConfig(object_id="bar_a_left", trials=3, validate=1, seed=5), tmp_path / "c" / "session"
    )
    first = tmp_path / "a" / "session" / "trial_000000.mcap"
    assert digest(other.path / "trial_000000.mcap") != digest(first)


@pytest.mark.fixture_bits
def test_replay_of_the_fixtures_equals_online(
    repo_root: Path, fixtures_platform_differences: list[str]
) -> None:
    """Bit for bit where the fixtures were made on this platform, else within the tolerance."""
    fixtures = sorted((repo_root / "datasets" / "fixtures").iterdir())
    assert fixtures, "datasets/fixtures/ is empty: run make fixtures"
    table = remeasure_table(fixtures, workers=1)
    measured = table.filter(pl.col("flag") != "missing_cloud")
    assert measured.height > 0
    same = not fixtures_platform_differences
    tolerance = {
        "theta_deg": REPLAY_TOLERANCE_DEG,
        "delta_theta_deg": REPLAY_TOLERANCE_DEG,
        "z_m": REPLAY_TOLERANCE_M,
        "delta_z_m": REPLAY_TOLERANCE_M,
    }
    for name, tol in tolerance.items():
        diff = measured[f"diff_{name}"].drop_nans().drop_nulls().abs()
        assert diff.len() > 0, name
        assert diff.max() <= (0.0 if same else tol), (name, diff.max(), same)
    for path in fixtures:
        opened = open_session(path)
        trials = opened.trials
        lift = SessionConfig.from_mapping(opened.config).min_lift_points
        [replayed] = replay_table(trials, constants=RewardConstants(), min_lift_points=lift)
        got = (replayed.result.rewards, replayed.result.q_after)
        want = (trials["reward"].to_numpy(), trials["q_after"].to_numpy())
        for g, w in zip(got, want, strict=True):
            if same:
                np.testing.assert_array_equal(g, w)
            else:  # reward = k_theta * Theta + k_z * Z + ...: the metric tolerance, scaled
                np.testing.assert_allclose(g, w, rtol=0.0, atol=1e-6)


@pytest.mark.fixture_bits
@pytest.mark.slow
def test_committed_fixtures_regenerate_byte_for_byte(
    repo_root: Path, tmp_path: Path, fixtures_platform_differences: list[str]
) -> None:
    """`make fixtures` is the definition of datasets/fixtures/: regenerate and compare.

    The twin's physics and cameras use numpy's and OpenBLAS's CPU-dispatched kernels, so the
    same bytes are promised on the same platform only (docs/determinism.md).
    """
    if fixtures_platform_differences:
        pytest.skip(
            "fixtures were made on another CPU kind or numeric stack, where the twin gives "
            "other last bits (docs/determinism.md): " + "; ".join(fixtures_platform_differences)
        )
    script = repo_root / "scripts" / "fixtures.sh"
    comgrasp = Path(sys.executable).with_name("comgrasp")
    fresh_root = tmp_path / "fixtures"
    subprocess.run(
        ["bash", str(script), str(fresh_root)],
        check=True,
        cwd=repo_root,
        env={"COMGRASP": str(comgrasp), "PATH": "/usr/bin:/bin"}
        | {k: v for k, v in os.environ.items() if k == "PYTHONPATH"},
        capture_output=True,
    )
    committed = repo_root / "datasets" / "fixtures"
    assert sorted(p.name for p in committed.iterdir()) == sorted(
        p.name for p in fresh_root.iterdir()
    )
    for session in sorted(committed.iterdir()):
        assert_same_trees(
            session,
            fresh_root / session.name,
            f"{session.name} (run make fixtures)",
            new_marks_ok=True,
        )
