"""The online episode protocol of the thesis, against a :class:`~comgrasp.protocol.cell.Cell`.

As the thesis's stack ran it (seed file 000_9de0d789c8269500.txt, chapters 4-5): per episode
the scene camera sees the object, perception places it, candidates are generated and
validated; per trial an epsilon-greedy choice from the Q-table is executed by the cell, the
in-hand camera looks at grasp and at lift, the stability metrics, the reward and the Q update
come from the very functions the offline replay uses, and everything goes to the recorder.
After training, the validation phase executes only the action the seed's selection rule picks
(5.2). Nothing here knows whether the cell is simulated.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np
import polars as pl
import trimesh
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.analysis.learning.qlearning import QTable
from comgrasp.analysis.perception.fit import ObjectModel
from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.analysis.perception.scene import (
    SOURCE_GROUND_TRUTH,
    SOURCE_PERCEPTION,
    ScenePerception,
    build_database,
    mesh_from_stl,
    perceive_scene,
    scene_base_from_camera,
)
from comgrasp.analysis.stability.measure import (
    StabilityResult,
    measure_stability,
)
from comgrasp.analysis.statistics.stats import summarize_table
from comgrasp.dataset.flags import FLAG_NOT_EXECUTED
from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.dataset.reward import compute_reward
from comgrasp.dataset.reward_constants import RewardConstants
from comgrasp.dataset.stability_params import FLOOR_FRAME_BASE, StabilityParams, stability_rng
from comgrasp.dataset.tf_buffer import TfBuffer
from comgrasp.errors import ComgraspError
from comgrasp.grasping.candidates import candidate_matrix
from comgrasp.grasping.knowledge import ObjectGrasps, candidates_on_placement, key_of_candidate
from comgrasp.grasping.state_keys import (
    GRID_ACTION_SLOT,
    YAW_BINS_FLOOR,
    check_yaw_bins,
    grid_key,
    major_axis_key,
)
from comgrasp.grasping.validation import CandidateCheck, CellValidator, plan_candidates
from comgrasp.msgs import typestore
from comgrasp.progress_types import DoneTotalLabelProgress
from comgrasp.protocol.cell import Capture, Cell, TrialAborted
from comgrasp.protocol.policy import EpsilonGreedyPolicy
from comgrasp.protocol.policy_identify import (
    IdentifyParams,
    Observation,
)
from comgrasp.protocol.policy_identify import choose as identify_choose
from comgrasp.protocol.policy_params import (
    POLICIES,
    POLICY_EPSILON_GREEDY,
    POLICY_IDENTIFY,
    EpsilonSchedule,
)
from comgrasp.recorder import SessionRecorder
from comgrasp.records import ActionRecord, GraspCandidate, OutcomeRecord, Pose, Transform
from comgrasp.transforms import invert, matrix_from_tq, tq_from_matrix

FloatArray = NDArray[np.float64]

# Random streams of the protocol: default_rng([seed, STREAM, ...]) (the cell has its own).
STREAM_POLICY: Final = 11
STREAM_CANDIDATES: Final = 12
#: A trial whose candidate is invalid is not executed: it lasts this long (1 ms).
NOT_EXECUTED_NS: Final = 1_000_000
#: Where the candidates are placed from: the perceived pose, or the cell's ground truth.
POSE_SOURCES: Final = (SOURCE_PERCEPTION, SOURCE_GROUND_TRUTH)


class ProtocolError(ComgraspError):
    """The protocol cannot go on (e.g. nothing to place the candidates from)."""


def check_strategy(strategy: str) -> None:
    """Raise ValueError unless ``strategy`` is one the protocol plans candidates for."""
    if strategy not in (wk.STRATEGY_MAJOR_AXIS, wk.STRATEGY_GRID):
        msg = f"strategy must be {wk.STRATEGY_MAJOR_AXIS!r} or {wk.STRATEGY_GRID!r}"
        raise ValueError(msg)


def check_pose_source(source: str) -> None:
    """Raise ValueError unless ``source`` is one of :data:`POSE_SOURCES`."""
    if source not in POSE_SOURCES:
        msg = f"object_pose_source must be one of {POSE_SOURCES}, got {source!r}"
        raise ValueError(msg)


@dataclass(frozen=True)
class ProtocolSettings:
    """The learning constants of a session: what the protocol decides with."""

    object_id: str
    strategy: str
    seed: int
    policy: EpsilonSchedule
    qlearning: QLearningParams
    reward: RewardConstants
    stability: StabilityParams
    perception: PerceptionParams
    object_pose_source: str = SOURCE_PERCEPTION
    grasps: ObjectGrasps | None = None  # exported grasps: validate them only
    #: The exploration: the seed's epsilon-greedy, or ``identify``
    #: (:mod:`comgrasp.protocol.policy_identify`, major-axis only) with ``identify``'s params.
    exploration: str = POLICY_EPSILON_GREEDY
    identify: IdentifyParams = dataclasses.field(default_factory=IdentifyParams)
    state_yaw_bins: str = YAW_BINS_FLOOR  # grasping.state_keys: "floor" (seed) | "centred"

    def __post_init__(self) -> None:
        check_strategy(self.strategy)
        check_pose_source(self.object_pose_source)
        check_yaw_bins(self.state_yaw_bins)
        if self.exploration not in POLICIES:
            msg = f"policy must be one of {POLICIES}, got {self.exploration!r}"
            raise ValueError(msg)
        if self.exploration == POLICY_IDENTIFY and self.strategy != wk.STRATEGY_MAJOR_AXIS:
            msg = "policy identify chooses offsets along the major axis: strategy major-axis"
            raise ValueError(msg)


@dataclass(frozen=True, eq=False)
class ObjectKnowledge:
    """What the robot knows of the object: its mesh (candidates) and the perception database."""

    vertices: FloatArray
    faces: NDArray[np.int64]
    database: tuple[ObjectModel, ...]

    @classmethod
    def from_stl_bytes(
        cls, mesh: trimesh.Trimesh, stls: Mapping[str, bytes], params: PerceptionParams, seed: int
    ) -> ObjectKnowledge:
        """The object's ``mesh`` and the perception database of ``stls`` (id -> STL bytes):
        built from the bytes the session attaches, so that the replay rebuilds the same one."""
        database = build_database(
            {oid: mesh_from_stl(stl, name=oid) for oid, stl in stls.items()},
            params=params,
            seed=seed,
        )
        return cls(
            np.asarray(mesh.vertices, dtype=np.float64),
            np.asarray(mesh.faces, dtype=np.int64),
            database,
        )


@dataclass(frozen=True)
class TrialLog:
    """What one trial of the loop did (also the row of the end-of-session summary)."""

    episode: int
    trial: int
    phase: str
    action: int
    explored: bool
    candidate: GraspCandidate
    outcome: OutcomeRecord
    pitch_true_deg: float  # physics ground truth (NaN when not executed or unknown)
    dz_true_m: float = math.nan  # truth of the seed's dz (NaN when not executed or unknown)


@dataclass(frozen=True, eq=False)
class _Executed:
    """The readings of one executed trial, before they are written."""

    tf: tuple[list[Transform], ...]  # at SAFE, at grasp, at lift
    grasp: Capture
    lift: Capture
    end_ns: int


def object_frame_grasp(
    candidate: GraspCandidate, base_from_object: FloatArray
) -> tuple[float, float, float]:
    """Grasp point (x, y) and gripper yaw in the object frame: the grid CoM estimate needs them."""
    object_from_tcp = invert(base_from_object) @ candidate_matrix(candidate.grasp)
    x_axis = object_from_tcp[:3, 0]
    return (
        float(object_from_tcp[0, 3]),
        float(object_from_tcp[1, 3]),
        float(math.atan2(x_axis[1], x_axis[0])),
    )


def state_key(settings: ProtocolSettings, candidate: GraspCandidate, reference_yaw: float) -> str:
    """The Q-table state of a candidate (one per object for major-axis, one per cell for grid)."""
    if settings.strategy == wk.STRATEGY_GRID:
        return grid_key(
            settings.object_id,
            reference_yaw,
            candidate.cell_i,
            candidate.cell_j,
            candidate.nx,
            candidate.ny,
            yaw_bins=settings.state_yaw_bins,
        )
    return major_axis_key(settings.object_id, reference_yaw, yaw_bins=settings.state_yaw_bins)


def select_best(strategy: str, logs: Sequence[TrialLog]) -> Any:
    """a* by the seed's tie-aware rule over the training trials (stats.summarize)."""
    train = [log for log in logs if log.phase == wk.PHASE_TRAIN]
    if not train:
        return None
    table = pl.DataFrame(
        {
            "phase": [log.phase for log in train],
            "status": ["complete"] * len(train),
            "action": [log.action for log in train],
            "cell_i": [log.candidate.cell_i for log in train],
            "cell_j": [log.candidate.cell_j for log in train],
            "is_valid": [log.candidate.is_valid for log in train],
            "invalid_reason": [log.candidate.invalid_reason for log in train],
            "regime": [log.outcome.regime for log in train],
            "reward": [log.outcome.reward for log in train],
            "delta_z_m": [log.outcome.delta_z_m for log in train],
            "theta_deg": [log.outcome.theta_deg for log in train],
            "z_m": [log.outcome.z_m for log in train],
            "n_lift": [log.outcome.n_lift for log in train],
        }
    )
    by: Literal["action", "cell"] = "cell" if strategy == wk.STRATEGY_GRID else "action"
    return summarize_table(table, by=by, phase=wk.PHASE_TRAIN).best


def outcome_record(
    episode: int,
    trial: int,
    action: int,
    metrics: StabilityResult | None,
    regime: str,
    reward: float,
    q: tuple[float, float],
) -> OutcomeRecord:
    """The outcome record of a trial: its metrics, or NaN and ``not_executed`` (None: the
    candidate was invalid and nothing ran)."""
    measured: dict[str, Any] = {}
    if metrics is not None:
        measured = {
            name: tuple(getattr(metrics, name))
            for name in ("grasp_axis_start", "grasp_axis_end", "lift_axis_start", "lift_axis_end")
        }
    return OutcomeRecord(
        episode=episode,
        trial=trial,
        action=action,
        delta_theta_deg=math.nan if metrics is None else metrics.delta_theta_deg,
        delta_z_m=math.nan if metrics is None else metrics.delta_z_m,
        theta_deg=math.nan if metrics is None else metrics.theta_deg,
        z_m=math.nan if metrics is None else metrics.z_m,
        n_lift=0 if metrics is None else metrics.n_lift,
        valid=metrics is not None,
        drop=regime == "drop",
        stable=regime == "stable",
        regime=regime,
        reward=reward,
        q_before=q[0],
        q_after=q[1],
        flag=FLAG_NOT_EXECUTED if metrics is None else metrics.flag,
        **measured,
    )


class EpisodeProtocol:
    """The learner and the loop of one session; the recorder holds what is written.

    Per episode :meth:`episode` perceives, plans, trains ``n_train`` trials and validates a*
    ``n_validate`` times (or the best exported grasp when ``settings.grasps`` is set).
    """

    def __init__(
        self,
        settings: ProtocolSettings,
        cell: Cell,
        recorder: SessionRecorder,
        knowledge: ObjectKnowledge,
        *,
        total_trials: int = 0,
        progress: DoneTotalLabelProgress | None = None,
    ) -> None:
        self.settings = settings
        self.cell = cell
        self.recorder = recorder
        self.knowledge = knowledge
        self.progress = progress
        self.total = total_trials
        self.q_table = QTable(settings.qlearning)
        self.policy = EpsilonGreedyPolicy(
            settings.policy, rng=np.random.default_rng([settings.seed, STREAM_POLICY])
        )
        self.static_tf = list(cell.static_tf())
        in_hand_tf = next(t for t in self.static_tf if t.child == wk.FRAME_IN_HAND_OPTICAL)
        # The replay reads this single static hop back from /tf_static: same bits online.
        self.tcp_from_camera = matrix_from_tq(in_hand_tf.translation, in_hand_tf.rotation_xyzw)
        self.trial = 0
        self.logs: list[TrialLog] = []
        self.perceptions: list[ScenePerception] = []
        self.aborted: list[tuple[int, str]] = []  # (trial, reason) of trials a cell cut short

    # -- episode ------------------------------------------------------------------------------
    def episode(self, episode: int, n_train: int, n_validate: int) -> list[GraspCandidate]:
        """Run one episode and return its candidates."""
        cfg, rec, cell = self.settings, self.recorder, self.cell
        cell.begin_episode(episode)
        stamp = cell.now_ns()
        rec.begin_episode(episode, stamp_ns=stamp)
        static = [dataclasses.replace(t, stamp_ns=stamp) for t in self.static_tf]
        rec.log_tf(static, static=True)
        rec.log_tf(cell.read_tf())
        scene = cell.scene_cloud()
        rec.log_cloud(
            wk.TOPIC_CLOUD_SCENE,
            scene.points,
            rgb=scene.rgb,
            frame_id=scene.frame_id,
            stamp_ns=scene.stamp_ns,
        )
        perceived = self._perceive(episode, scene.points, static, stamp)
        truth = cell.object_truth()
        base_from_object_est = self._placement(perceived, truth)
        poses = [(wk.TOPIC_OBJECT_POSE, base_from_object_est)]
        if truth is not None:
            poses.append((wk.TOPIC_OBJECT_POSE_TRUE, truth))
        for topic, pose in poses:
            t, q = tq_from_matrix(pose)
            rec.log_pose(topic, Pose(t, q), frame_id=wk.FRAME_BASE, stamp_ns=stamp)
        text = typestore().types[wk.TYPE_STRING](data=perceived.to_json())
        rec.log_message(wk.TOPIC_DETECTION, wk.TYPE_STRING, text, stamp_ns=stamp, latched=True)
        if cfg.grasps is None:
            checks = plan_candidates(
                cfg.strategy,
                self.knowledge.vertices,
                self.knowledge.faces,
                base_from_object_est,
                rng=np.random.default_rng([cfg.seed, STREAM_CANDIDATES, episode]),
                gripper=cell.gripper,
            )
        else:
            checks = self._known_candidates(cfg.grasps, base_from_object_est)
        candidates = [c.candidate for c in checks]
        rec.log_candidates(
            candidates, object_id=cfg.object_id, strategy=cfg.strategy, stamp_ns=stamp
        )
        reference_yaw = candidates[0].yaw_rad if candidates else 0.0
        states = [state_key(cfg, c, reference_yaw) for c in candidates]
        for _ in range(n_train):
            self._trial(episode, wk.PHASE_TRAIN, checks, states, base_from_object_est, None)
        if cfg.grasps is None:
            best = select_best(cfg.strategy, [log for log in self.logs if log.episode == episode])
            forced = self._index_of(best, candidates)
        else:
            forced = self._best_known(cfg.grasps, candidates)
        for _ in range(n_validate):
            if forced is None:
                break
            self._trial(episode, wk.PHASE_VALIDATE, checks, states, base_from_object_est, forced)
        rec.end_episode(stamp_ns=cell.now_ns())
        return candidates

    def _perceive(
        self,
        episode: int,
        scene_points: NDArray[np.float32],
        static: Sequence[Transform],
        stamp_ns: int,
    ) -> ScenePerception:
        """Perception on the recorded cloud, with the camera looked up in the recorded TF."""
        cfg = self.settings
        base_from_camera = scene_base_from_camera(TfBuffer([], static), stamp_ns)
        perceived = perceive_scene(
            scene_points,
            base_from_camera=base_from_camera,
            database=self.knowledge.database,
            params=cfg.perception,
            seed=cfg.seed,
            episode=episode,
            object_id=cfg.object_id,
        )
        if perceived.source == SOURCE_PERCEPTION and cfg.object_pose_source == SOURCE_GROUND_TRUTH:
            perceived = dataclasses.replace(
                perceived,
                source=SOURCE_GROUND_TRUTH,
                reason=f"{perceived.reason}; candidates from the ground truth (configured)",
            )
        self.perceptions.append(perceived)
        return perceived

    def _placement(self, perceived: ScenePerception, truth: FloatArray | None) -> FloatArray:
        """The pose the candidates are placed from: perception's, else the cell's truth."""
        if perceived.source == SOURCE_PERCEPTION and perceived.base_from_object is not None:
            return perceived.base_from_object
        if truth is None:
            msg = f"episode {perceived.episode}: {perceived.reason}, and the cell knows no "
            msg += "ground truth to place the candidates from"
            raise ProtocolError(msg)
        return truth

    def _known_candidates(
        self, grasps: ObjectGrasps, base_from_object_est: FloatArray
    ) -> list[CandidateCheck]:
        """Exported grasps mapped through the perceived pose, checked on this placement."""
        validator = CellValidator(
            self.knowledge.vertices,
            self.knowledge.faces,
            base_from_object_est,
            gripper=self.cell.gripper,
        )
        return [validator.check(c) for c in candidates_on_placement(grasps, base_from_object_est)]

    def _best_known(self, grasps: ObjectGrasps, candidates: Sequence[GraspCandidate]) -> int | None:
        """The best-ranked exported grasp that is valid here (a* unless it became invalid)."""
        by_key = {key_of_candidate(c, self.settings.strategy): c for c in candidates}
        for g in grasps.ranked:
            c = by_key.get(g.key)
            if c is not None and c.is_valid:
                return c.index
        return None

    def _index_of(self, best: Any, candidates: Sequence[GraspCandidate]) -> int | None:
        if best is None:
            return None
        if self.settings.strategy == wk.STRATEGY_GRID:
            i, j = best
            return next(
                (c.index for c in candidates if (c.cell_i, c.cell_j) == (i, j) and c.is_valid),
                None,
            )
        return int(best)

    # -- trial --------------------------------------------------------------------------------
    def _q_values(self, states: Sequence[str]) -> FloatArray:
        if self.settings.strategy == wk.STRATEGY_GRID:
            return np.array([self.q_table.q(s, GRID_ACTION_SLOT) for s in states])
        return self.q_table.q_values(states[0])

    def _trial(
        self,
        episode: int,
        phase: str,
        checks: Sequence[CandidateCheck],
        states: Sequence[str],
        base_from_object_est: FloatArray,
        forced: int | None,
    ) -> None:
        cfg, rec, cell = self.settings, self.recorder, self.cell
        grid = cfg.strategy == wk.STRATEGY_GRID
        candidates = [c.candidate for c in checks]
        start = cell.now_ns()
        trial = rec.begin_trial(episode=episode, phase=phase, stamp_ns=start)
        q_values = self._q_values(states)
        if forced is None and cfg.exploration == POLICY_IDENTIFY:
            index, epsilon, explored = self._identify(episode, candidates, base_from_object_est)
        elif forced is None:
            allowed = None if grid else [c.index for c in candidates if c.is_valid]
            choice = self.policy.choose(q_values, allowed)
            index, epsilon, explored = choice.index, choice.epsilon, choice.explored
        else:
            index, epsilon, explored = forced, 0.0, False
        candidate = candidates[index]
        state = states[index] if grid else states[0]
        slot = GRID_ACTION_SLOT if grid else index
        rec.log_action(
            ActionRecord(
                episode=episode,
                trial=trial,
                phase=phase,
                state_key=state,
                action=index,
                epsilon=float(epsilon),
                explored=bool(explored),
                q_values=tuple(float(v) for v in q_values),
            ),
            stamp_ns=start,
        )
        extra: dict[str, Any] = dict(
            zip(
                ("grasp_x_obj_m", "grasp_y_obj_m", "grasp_yaw_obj_rad"),
                object_frame_grasp(candidate, base_from_object_est),
                strict=True,
            )
        )
        if not candidate.is_valid:
            reward, regime = compute_reward(
                math.nan, math.nan, is_valid=False, constants=cfg.reward
            )
            q_before, q_after = self.q_table.update(state, slot, reward)
            outcome = outcome_record(
                episode, trial, index, None, regime, reward, (q_before, q_after)
            )
            end = start + NOT_EXECUTED_NS
            rec.log_outcome(outcome, stamp_ns=end)
        else:
            try:
                outcome, end = self._execute(
                    episode, trial, index, checks[index], state, slot, start
                )
            except TrialAborted as abort:  # nothing measured, Q unchanged
                self._aborted(trial, abort, extra)
                return
        truth = dict(cell.trial_truth(base_from_object_est))
        extra.update(truth)
        if cfg.grasps is not None:
            known = cfg.grasps.grasp(key_of_candidate(candidate, cfg.strategy))
            extra["grasp_rank"] = known.rank
        rec.end_trial(stamp_ns=end, extra=extra)
        cell.end_trial(end)
        self.logs.append(
            TrialLog(
                episode,
                trial,
                phase,
                index,
                bool(explored),
                candidate,
                outcome,
                float(truth.get("pitch_true_deg", math.nan)),
                float(truth.get("dz_true_m", math.nan)),
            )
        )
        self.trial += 1
        if self.progress is not None:
            self.progress(self.trial, self.total, f"{phase} trial {trial}: {outcome.regime}")

    def _aborted(self, trial: int, abort: TrialAborted, extra: dict[str, Any]) -> None:
        """Record the trial as aborted with the cell's reason; stop when the cell says so."""
        end = self.cell.now_ns()
        self.recorder.end_trial(stamp_ns=end, aborted=True, detail=abort.reason, extra=extra)
        self.aborted.append((trial, abort.reason))
        self.trial += 1
        if self.progress is not None:
            self.progress(self.trial, self.total, f"trial {trial}: aborted")
        if abort.stop_session:
            raise abort
        self.cell.end_trial(end)

    def _identify(
        self, episode: int, candidates: Sequence[GraspCandidate], base_from_object: FloatArray
    ) -> tuple[int, float, bool]:
        """The identify policy's choice from this episode's training outcomes so far: the
        pitch signed by the gripper's direction along the axis (com._axis_side's rule)."""
        allowed = [c.index for c in candidates if c.is_valid]
        if not allowed:
            msg = f"episode {episode}: no valid candidate to choose from"
            raise ProtocolError(msg)
        yaw = object_frame_grasp(candidates[allowed[0]], base_from_object)[2]
        side = 1.0 if abs(math.cos(yaw)) < 0.5 else -math.copysign(1.0, math.cos(yaw))
        seen = [
            Observation(log.action, side * log.outcome.delta_theta_deg)
            for log in self.logs
            if log.episode == episode and log.phase == wk.PHASE_TRAIN and log.outcome.valid
        ]
        offsets = [c.offset_m for c in candidates]
        pick = identify_choose(offsets, allowed, seen, self.settings.identify)
        return pick.index, 0.0, pick.step != "exploit"

    def _motion(self, episode: int, trial: int, check: CandidateCheck, start: int) -> _Executed:
        """SAFE, GRASP, close, look, lift, look, release: the cell's readings of one grasp."""
        cell, rec = self.cell, self.recorder
        truth = cell.begin_trial(episode, trial)
        if truth is not None:
            t, q = tq_from_matrix(truth)
            rec.log_pose(
                wk.TOPIC_OBJECT_POSE_TRUE,
                Pose(t, q),
                frame_id=wk.FRAME_BASE,
                stamp_ns=start,
                latched=False,
            )
        if check.q_safe is None or check.q_grasp is None:  # a valid candidate has both
            msg = f"trial {trial}: a valid candidate without joint solutions"
            raise ProtocolError(msg)
        candidate = check.candidate
        cell.move_to(np.asarray(check.q_safe, dtype=np.float64), candidate_matrix(candidate.safe))
        tf_safe = cell.read_tf()
        cell.move_to(np.asarray(check.q_grasp, dtype=np.float64), candidate_matrix(candidate.grasp))
        cell.close_gripper()
        tf_grasp = cell.read_tf()
        grasp = cell.in_hand_cloud()
        cell.lift()
        tf_lift = cell.read_tf()
        lift = cell.in_hand_cloud()
        cell.open_gripper()
        return _Executed((tf_safe, tf_grasp, tf_lift), grasp, lift, cell.now_ns())

    def _execute(
        self,
        episode: int,
        trial: int,
        index: int,
        check: CandidateCheck,
        state: str,
        slot: int,
        start: int,
    ) -> tuple[OutcomeRecord, int]:
        cfg, rec = self.settings, self.recorder
        done = self._motion(episode, trial, check, start)
        # Written once the arm is back: the TF of the motion first, then the two looks.
        for transforms in done.tf:
            rec.log_tf(transforms)
        for capture, event, topic in (
            (done.grasp, wk.EVENT_GRASP_CLOSED, wk.TOPIC_CLOUD_GRASP),
            (done.lift, wk.EVENT_LIFT_DONE, wk.TOPIC_CLOUD_LIFT),
        ):
            rec.log_event(event, stamp_ns=capture.stamp_ns)
            rec.log_cloud(
                topic, capture.points, frame_id=capture.frame_id, stamp_ns=capture.stamp_ns
            )
        # The replay looks the camera up in the recorded TF; the same buffer gives the same bits.
        tf = TfBuffer([t for ts in done.tf for t in ts], self.static_tf)
        in_base = cfg.stability.floor_frame == FLOOR_FRAME_BASE
        base_from_camera_grasp = base_from_camera_lift = None
        if in_base:
            base_from_camera_grasp = tf.lookup(
                wk.FRAME_BASE, wk.FRAME_IN_HAND_OPTICAL, done.grasp.stamp_ns
            )
            base_from_camera_lift = tf.lookup(
                wk.FRAME_BASE, wk.FRAME_IN_HAND_OPTICAL, done.lift.stamp_ns
            )
        metrics = measure_stability(
            done.grasp.points,
            done.lift.points,
            tcp_from_camera_grasp=self.tcp_from_camera,
            tcp_from_camera_lift=self.tcp_from_camera,
            params=cfg.stability,
            rng=stability_rng(cfg.seed, episode, trial),
            base_from_camera_grasp=base_from_camera_grasp,
            base_from_camera_lift=base_from_camera_lift,
        )
        reward, regime = compute_reward(
            metrics.theta_deg,
            metrics.z_m,
            n_lift=metrics.n_lift,
            is_valid=True,
            constants=cfg.reward,
            min_lift_points=cfg.stability.min_lift_points,
        )
        q_before, q_after = self.q_table.update(state, slot, reward)
        outcome = outcome_record(
            episode, trial, index, metrics, regime, reward, (q_before, q_after)
        )
        rec.log_outcome(outcome, stamp_ns=done.end_ns)
        return outcome, done.end_ns


__all__ = [
    "NOT_EXECUTED_NS",
    "POSE_SOURCES",
    "STREAM_CANDIDATES",
    "STREAM_POLICY",
    "EpisodeProtocol",
    "ObjectKnowledge",
    "ProtocolError",
    "ProtocolSettings",
    "TrialLog",
    "check_pose_source",
    "check_strategy",
    "object_frame_grasp",
    "outcome_record",
    "select_best",
    "state_key",
]
