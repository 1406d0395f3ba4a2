"""The episode protocol's contract, against a fake cell of a few lines (no MuJoCo, no renderer).

The fake cell moves instantly along a clock of its own, sees an empty table (perception finds
nothing, so the candidates come from its ground truth) and a flat face in hand that turns
about the grasp line at lift in proportion to the grasp's distance from the bar's CoM. What the
protocol must do with any cell: plan the candidates, choose epsilon-greedily, execute only
valid candidates (SAFE, GRASP, close, lift, release), update Q trial after trial, validate
a* by the seed's rule, and record exactly that sequence.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from comgrasp import wellknown as wk
from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.analysis.perception.scene import SOURCE_GROUND_TRUTH, build_database
from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.dataset.reward_constants import RewardConstants
from comgrasp.dataset.session import open_session
from comgrasp.dataset.stability_params import FLOOR_FRAME_OPTICAL, StabilityParams
from comgrasp.protocol.cell import Capture, Cell
from comgrasp.protocol.episode import (
    EpisodeProtocol,
    ObjectKnowledge,
    ProtocolError,
    ProtocolSettings,
    object_frame_grasp,
    select_best,
)
from comgrasp.protocol.policy_params import EpsilonSchedule
from comgrasp.recorder import SessionRecorder
from comgrasp.records import Transform
from comgrasp.robot import kinematics as kin
from comgrasp.robot.gripper import GripperGeometry
from comgrasp.transforms import invert, matrix_from_tq

STEP_NS = 100_000_000
#: The fake bar's CoM along its axis (object frame), and how far it turns per metre off it.
COM_X_M = 0.04
PITCH_DEG_PER_M = 400.0


class FakeCell:
    """A cell that does what it is told at once and logs the calls."""

    def __init__(self, *, truth: bool = True) -> None:
        self.gripper = GripperGeometry()
        self.calls: list[str] = []
        self.clock = 1_000_000_000
        self.q = np.asarray(kin.HOME_Q_RAD, dtype=np.float64)
        self.truth = truth
        self.grasp_x_m = math.nan
        self.lifted = False
        # The bar's top face, 0.2 m in front of the in-hand camera at grasp.
        u, v = np.meshgrid(np.linspace(-0.08, 0.08, 60), np.linspace(-0.012, 0.012, 12))
        self.patch = np.stack([u.ravel(), v.ravel(), np.full(u.size, 0.2)], axis=1)
        hop = next(t for t in self.static_tf() if t.child == wk.FRAME_IN_HAND_OPTICAL)
        self.camera_from_tcp = invert(matrix_from_tq(hop.translation, hop.rotation_xyzw))

    def static_tf(self) -> list[Transform]:
        return kin.tf_tree(kin.HOME_Q_RAD, 0)[0]

    def read_tf(self) -> list[Transform]:
        return kin.tf_tree(self.q, self.clock)[1]

    def now_ns(self) -> int:
        return self.clock

    def _step(self, call: str) -> None:
        self.calls.append(call)
        self.clock += STEP_NS

    def begin_episode(self, episode: int) -> None:
        self.calls.append(f"episode {episode}")
        self.q = np.asarray(kin.HOME_Q_RAD, dtype=np.float64)

    def object_truth(self) -> np.ndarray | None:
        return kin.default_placement() if self.truth else None

    def scene_cloud(self) -> Capture:
        return Capture(np.zeros((0, 3), np.float32), wk.FRAME_SCENE_OPTICAL, self.clock)

    def begin_trial(self, episode: int, trial: int) -> np.ndarray | None:
        self.calls.append(f"trial {trial}")
        self.lifted = False
        return None

    def move_to(self, q_rad: np.ndarray, base_from_tcp: np.ndarray) -> None:
        self.q = np.asarray(q_rad, dtype=np.float64)
        self.grasp_x_m = float((invert(kin.default_placement()) @ base_from_tcp)[0, 3])
        self._step("move")

    def close_gripper(self) -> None:
        self._step("close")

    def lift(self) -> None:
        self.lifted = True
        self._step("lift")

    def open_gripper(self) -> None:
        self._step("open")

    def in_hand_cloud(self) -> Capture:
        points = self.patch
        if self.lifted:  # turned about the grasp line (link_tcp y), seen from the camera
            phi = math.radians(PITCH_DEG_PER_M * (self.grasp_x_m - COM_X_M))
            turn = np.eye(4)
            turn[[0, 0, 2, 2], [0, 2, 0, 2]] = (
                math.cos(phi),
                math.sin(phi),
                -math.sin(phi),
                math.cos(phi),
            )
            move = self.camera_from_tcp @ turn @ invert(self.camera_from_tcp)
            points = points @ move[:3, :3].T + move[:3, 3]
        return Capture(points.astype(np.float32), wk.FRAME_IN_HAND_OPTICAL, self.clock)

    def trial_truth(self, base_from_object_est: np.ndarray) -> dict[str, float]:
        return {}

    def end_trial(self, end_ns: int) -> None:
        self.calls.append("end")
        self.clock = end_ns + STEP_NS


def _bar() -> trimesh.Trimesh:
    """A 20 cm bar lying on the table (its object frame at the bottom face's centre)."""
    mesh: trimesh.Trimesh = trimesh.creation.box(extents=(0.20, 0.03, 0.03))
    mesh.apply_translation((0.0, 0.0, 0.015))
    return mesh


def _settings(**changes: object) -> ProtocolSettings:
    values: dict[str, object] = {
        "object_id": "bar",
        "strategy": wk.STRATEGY_MAJOR_AXIS,
        "seed": 4,
        "policy": EpsilonSchedule(epsilon=1.0, epsilon_decay=0.9, epsilon_min=0.1),
        "qlearning": QLearningParams(),
        "reward": RewardConstants(),
        # The fake's face is all there is in hand: no table to remove, a small cloud.
        "stability": StabilityParams(min_lift_points=100, floor_frame=FLOOR_FRAME_OPTICAL),
        "perception": PerceptionParams(),
    }
    values.update(changes)
    return ProtocolSettings(**values)  # type: ignore[arg-type]


def _run(
    tmp_path: Path, cell: Cell, settings: ProtocolSettings, n_train: int, n_validate: int
) -> EpisodeProtocol:
    mesh = _bar()
    knowledge = ObjectKnowledge(
        np.asarray(mesh.vertices, dtype=np.float64),
        np.asarray(mesh.faces, dtype=np.int64),
        build_database({"bar": mesh}, params=settings.perception, seed=settings.seed),
    )
    with SessionRecorder(tmp_path / "s", config={"source": "fake", "seed": 4}) as recorder:
        protocol = EpisodeProtocol(settings, cell, recorder, knowledge, total_trials=0)
        protocol.episode(0, n_train, n_validate)
    return protocol


def test_the_protocol_records_the_thesis_sequence_against_any_cell(tmp_path: Path) -> None:
    cell = FakeCell()
    protocol = _run(tmp_path, cell, _settings(), n_train=12, n_validate=2)
    trials = open_session(tmp_path / "s").trials.sort("trial")
    logs = protocol.logs

    # Training first, then validation of a*: the seed's rule over the training trials picks
    # the grasp the fake holds without turning, the one at its CoM.
    assert trials["phase"].to_list() == [wk.PHASE_TRAIN] * 12 + [wk.PHASE_VALIDATE] * 2
    best = select_best(wk.STRATEGY_MAJOR_AXIS, logs[:12])
    assert trials["action"].to_list()[12:] == [best, best]
    assert [log.explored for log in logs[12:]] == [False, False]
    placement = kin.default_placement()
    at_com = min(
        (log.candidate for log in logs),
        key=lambda c: abs(object_frame_grasp(c, placement)[0] - COM_X_M),
    )
    assert best == at_com.index
    # The measurement reads back the turn the cell made (dtheta = pitch off the CoM).
    for log in logs:
        x_m = object_frame_grasp(log.candidate, placement)[0]
        expected = PITCH_DEG_PER_M * abs(x_m - COM_X_M)
        assert abs(log.outcome.delta_theta_deg) == pytest.approx(expected, abs=1e-3)
    # What was recorded is what the protocol did, trial by trial.
    assert trials["action"].to_list() == [log.action for log in logs]
    assert trials["regime"].to_list() == [log.outcome.regime for log in logs]
    assert trials["reward"].to_list() == pytest.approx([log.outcome.reward for log in logs])
    # Perception found nothing on the empty table: the candidates came from the truth.
    assert protocol.perceptions[0].source == SOURCE_GROUND_TRUTH

    # Only valid candidates are executed, each as SAFE, GRASP, close, lift, release.
    executed = [log for log in logs if log.candidate.is_valid]
    assert executed, "the bar on the default placement has valid candidates"
    script = "|".join(cell.calls)
    assert script.startswith("episode 0|")
    assert script.count("move|move|close|lift|open") == len(executed)
    assert script.count("end") == len(logs)
    for log in logs:
        if not log.candidate.is_valid:
            assert log.outcome.flag == "not_executed"
            assert math.isnan(log.outcome.theta_deg)
        # No ground truth from this cell: NaN, never 0.0.
        assert math.isnan(log.pitch_true_deg)

    # Q is updated trial after trial: each trial starts from the last value of its action.
    last: dict[int, float] = {}
    for row in trials.iter_rows(named=True):
        assert row["q_before"] == last.get(row["action"], QLearningParams().q_init)
        last[row["action"]] = row["q_after"]


def test_the_same_cell_and_seed_give_the_same_sequence(tmp_path: Path) -> None:
    first = _run(tmp_path / "a", FakeCell(), _settings(), n_train=6, n_validate=1)
    second = _run(tmp_path / "b", FakeCell(), _settings(), n_train=6, n_validate=1)
    assert len(first.logs) == 7
    assert [g.action for g in first.logs] == [g.action for g in second.logs]
    assert [g.outcome.reward for g in first.logs] == [g.outcome.reward for g in second.logs]
    same = open_session(tmp_path / "a" / "s").trials.drop("session", strict=False)
    again = open_session(tmp_path / "b" / "s").trials.drop("session", strict=False)
    assert same.select("action", "reward", "q_after").equals(
        again.select("action", "reward", "q_after")
    )


def test_a_cell_without_ground_truth_needs_perception(tmp_path: Path) -> None:
    with pytest.raises(ProtocolError, match="no ground truth"):
        _run(tmp_path, FakeCell(truth=False), _settings(), n_train=1, n_validate=0)


def test_the_identify_policy_finds_the_grasp_at_the_com_and_replays(tmp_path: Path) -> None:
    """``policy identify`` brackets the CoM by the pitch signs, exploits the grasp nearest
    it (validated by the seed's rule), logs no random choice, and re-makes every choice
    when re-run on the recorded outcomes."""
    from comgrasp.protocol.policy_identify import IdentifyParams, replay_session_choices

    settings = _settings(exploration="identify")
    protocol = _run(tmp_path, FakeCell(), settings, n_train=8, n_validate=2)
    logs = protocol.logs
    placement = kin.default_placement()
    valid = [log.candidate for log in logs if log.candidate.is_valid]
    at_com = min(valid, key=lambda c: abs(object_frame_grasp(c, placement)[0] - COM_X_M))
    assert [log.action for log in logs[-2:]] == [at_com.index] * 2  # validated
    assert [log.explored for log in logs[-3:]] == [False] * 3  # exploiting by then
    session = open_session(tmp_path / "s")
    assert replay_session_choices(session, IdentifyParams()) == (8, 8)
    assert session.trials["epsilon"].to_list() == [0.0] * 10
    with pytest.raises(ValueError, match="major axis"):
        _settings(exploration="identify", strategy=wk.STRATEGY_GRID)
