"""The twin's online learning loop: the xArm6 cell as a source for :class:`SessionRecorder`.

As the thesis's stack ran it (seed file 000_9de0d789c8269500.txt, chapters 4-5): per episode
the object is placed, the scene D455 sees it, candidates are generated and validated; per
trial an epsilon-greedy choice from the Q-table is executed in MuJoCo, the in-hand D415 looks
at grasp and at lift, the stability metrics, the reward and the Q update come from the very
functions the offline replay uses, and everything goes to the recorder. After training, the
validation phase executes only the action the seed's selection rule picks (5.2).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np
import polars as pl
from numpy.typing import NDArray

from comgrasp import __version__
from comgrasp import wellknown as wk
from comgrasp.analysis.perception_params import PerceptionParams
from comgrasp.analysis.perception_replay import (
    SOURCE_GROUND_TRUTH,
    SOURCE_PERCEPTION,
    ScenePerception,
    build_database,
    mesh_from_stl,
    perceive_scene,
    scene_base_from_camera,
)
from comgrasp.analysis.policy import EpsilonGreedyPolicy, EpsilonSchedule
from comgrasp.analysis.qlearning import QLearningParams, QTable
from comgrasp.analysis.reward import RewardConstants, compute_reward
from comgrasp.analysis.stability import measure_stability
from comgrasp.analysis.stability_params import FLOOR_FRAME_BASE, StabilityParams, stability_rng
from comgrasp.analysis.stats import summarize
from comgrasp.analysis.tf_buffer import TfBuffer
from comgrasp.grasping.candidates import candidate_matrix
from comgrasp.grasping.geometry import principal_axes
from comgrasp.grasping.knowledge import ObjectGrasps, candidates_on_placement, key_of_candidate
from comgrasp.grasping.state_keys import GRID_ACTION_SLOT, grid_key, major_axis_key
from comgrasp.grasping.validation import CandidateCheck, CellValidator, plan_candidates
from comgrasp.msgs import typestore
from comgrasp.recorder import SessionRecorder
from comgrasp.records import ActionRecord, GraspCandidate, OutcomeRecord, Pose, Transform
from comgrasp.robot import kinematics as kin
from comgrasp.robot.gripper import GripperGeometry
from comgrasp.sim.camera import grasp_scene_meshes, render_frame
from comgrasp.sim.objects import ObjectSpec, catalogue, describe, get_object, write_stl
from comgrasp.sim.physics import GraspExecution, PhysicsParams, execute_grasp
from comgrasp.sim.realsense import CameraModel, realsense
from comgrasp.transforms import invert, matrix_from_tq, tq_from_matrix

FloatArray = NDArray[np.float64]

#: Simulated clock of a session starts here (2023-11-14T22:13:20Z), so stamps look like ROS time.
EPOCH_NS: Final = 1_700_000_000_000_000_000
#: Gap between trials (re-placing the object, moving home), simulated.
TRIAL_GAP_NS: Final = 2_000_000_000

# Random streams, one per purpose: default_rng([seed, STREAM, ...]).
STREAM_POLICY: Final = 11
STREAM_CANDIDATES: Final = 12
STREAM_CAMERA: Final = 13
STREAM_PLACEMENT: Final = 14
STREAM_REPLACEMENT: Final = 15  # per-trial error of putting the object back

Progress = Callable[[int, int, str], None]

#: The stability parameters of the twin: the defaults (the seed's, with the floor test read in
#: link_base: the table lies inside the seed's optical ROI at grasp time and would win the
#: RANSAC).
TWIN_STABILITY: Final = StabilityParams()
#: Exploration of the twin: start fully random and decay slowly, so that training covers every
#: valid action several times as the seed's protocol does (5.2.1: N_a trials per action).
TWIN_POLICY: Final = EpsilonSchedule(epsilon=1.0, epsilon_decay=0.95, epsilon_min=0.1)
#: The in-hand D415 clips beyond 0.30 m (realsense-ros ``clip_distance``): nothing past the
#: stability ROI's 0.27 m is used, and the clipped clouds keep fixture sessions small.
IN_HAND_CLIP_M: Final = 0.30
#: Where the candidates are placed from: the perceived pose, or the simulator's ground truth.
POSE_SOURCES: Final = (SOURCE_PERCEPTION, SOURCE_GROUND_TRUTH)


def perception_meshes(spec: ObjectSpec, *, distractors: bool) -> dict[str, bytes]:
    """STL bytes of the perception database, attached to the session as ``mesh/<id>.stl``.

    The session's object under its id and, with ``distractors``, one mesh per other geometry
    of the catalogue (weight configurations of one geometry look alike, so only one each).
    """
    out = {spec.object_id: write_stl(spec)}
    if distractors:
        for other in catalogue().values():
            geometry = other.geometry_id or other.object_id
            if geometry != (spec.geometry_id or spec.object_id) and geometry not in out:
                out[geometry] = write_stl(other)
    return out


#: The cell's gripper squeezes with 5 N per jaw: the catalogue's bars then hold without
#: pitching only within about one candidate spacing (4-5 cm) of their CoM, which is the shape
#: of the thesis's basin (Table 5.1: two neighbouring stable actions, the rest unstable).
TWIN_PHYSICS: Final = PhysicsParams(gripper_force_n=5.0)


@dataclass(frozen=True)
class TwinConfig:
    """Everything one twin session depends on; recorded whole as the session config."""

    object_id: str = "bar_a_center"
    strategy: str = wk.STRATEGY_MAJOR_AXIS
    trials: int = 25
    validate: int = 5
    seed: int = 0
    episodes: int = 1
    placement: str = "default"  # "default" | "random"
    policy: EpsilonSchedule = field(default_factory=lambda: TWIN_POLICY)
    qlearning: QLearningParams = field(default_factory=QLearningParams)
    reward: RewardConstants = field(default_factory=RewardConstants)
    stability: StabilityParams = field(default_factory=lambda: TWIN_STABILITY)
    physics: PhysicsParams = field(default_factory=lambda: TWIN_PHYSICS)
    placement_jitter_m: float = 0.002
    placement_jitter_deg: float = 1.0
    in_hand_resolution: tuple[int, int] = (424, 240)
    scene_resolution: tuple[int, int] = (424, 240)
    compression: str = "zstd"
    perception: PerceptionParams = field(default_factory=PerceptionParams)
    object_pose_source: str = SOURCE_PERCEPTION  # "perception" | "ground_truth"
    distractors: bool = True  # other catalogue geometries in the perception database
    grasps: ObjectGrasps | None = None  # exported grasps: validate them only, no training

    def __post_init__(self) -> None:
        if self.strategy not in (wk.STRATEGY_MAJOR_AXIS, wk.STRATEGY_GRID):
            msg = f"strategy must be {wk.STRATEGY_MAJOR_AXIS!r} or {wk.STRATEGY_GRID!r}"
            raise ValueError(msg)
        for name in ("trials", "validate", "seed"):
            if getattr(self, name) < 0:
                msg = f"{name} must be >= 0, got {getattr(self, name)}"
                raise ValueError(msg)
        if self.episodes < 1:
            msg = f"episodes must be >= 1, got {self.episodes}"
            raise ValueError(msg)
        if self.trials + self.validate < 1:
            msg = "a session needs at least one trial"
            raise ValueError(msg)
        if self.placement not in ("default", "random"):
            msg = f"placement must be 'default' or 'random', got {self.placement!r}"
            raise ValueError(msg)
        if not (self.placement_jitter_m >= 0.0 and self.placement_jitter_deg >= 0.0):
            msg = "placement jitter must be >= 0"
            raise ValueError(msg)
        if self.compression not in ("none", "lz4", "zstd"):
            msg = f"compression must be none, lz4 or zstd, got {self.compression!r}"
            raise ValueError(msg)
        if self.object_pose_source not in POSE_SOURCES:
            msg = (
                f"object_pose_source must be one of {POSE_SOURCES}, got {self.object_pose_source!r}"
            )
            raise ValueError(msg)
        if self.grasps is not None:
            if self.grasps.object_id != self.object_id:
                msg = f"the grasps are for {self.grasps.object_id!r}, the session's object is "
                msg += f"{self.object_id!r}"
                raise ValueError(msg)
            if self.grasps.strategy != self.strategy:
                msg = (
                    f"the grasps were learned with {self.grasps.strategy!r}, not {self.strategy!r}"
                )
                raise ValueError(msg)
            if self.trials != 0:
                msg = "with exported grasps the session only validates: trials must be 0"
                raise ValueError(msg)
            if self.grasps.selected is None:
                msg = f"the grasps of {self.object_id!r} hold no selected grasp"
                raise ValueError(msg)

    def to_config(self) -> dict[str, Any]:
        """The session config (``comgrasp.config``): every constant and the seed."""
        return {
            "source": "twin",
            "software_version": __version__,
            "seed": self.seed,
            "object_id": self.object_id,
            "strategy": self.strategy,
            "trials": self.trials,
            "validate": self.validate,
            "episodes": self.episodes,
            "placement": self.placement,
            "placement_jitter_m": self.placement_jitter_m,
            "placement_jitter_deg": self.placement_jitter_deg,
            "policy": dataclasses.asdict(self.policy),
            "qlearning": {
                "alpha": self.qlearning.alpha,
                "gamma": self.qlearning.gamma,
                "q_init": self.qlearning.q_init,
                "bootstrap": self.qlearning.bootstrap,
                "n_actions": self.qlearning.n_actions,
            },
            "reward": self.reward.to_dict(),
            "stability": self.stability.to_dict(),
            "twin": {
                "physics": self.physics.as_dict(),
                "in_hand_camera": {"model": "D415", "resolution": list(self.in_hand_resolution)},
                "scene_camera": {"model": "D455", "resolution": list(self.scene_resolution)},
                "object_pose_source": self.object_pose_source,
                "trial_gap_ns": TRIAL_GAP_NS,
                "epoch_ns": EPOCH_NS,
            },
            "perception": {
                "params": self.perception.to_dict(),
                "order": "pruned",
                "distractors": self.distractors,
                "database": sorted(
                    perception_meshes(get_object(self.object_id), distractors=self.distractors)
                ),
            },
            **({} if self.grasps is None else {"grasps": self.grasps.to_dict()}),
        }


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
    pitch_true_deg: float  # physics ground truth (NaN when not executed)
    dz_true_m: float = math.nan  # truth of the seed's dz (NaN when not executed)


@dataclass(frozen=True)
class TwinSession:
    """The result of :func:`run_twin_session`: where it went and what happened."""

    path: Path
    config: TwinConfig
    spec: ObjectSpec
    candidates: tuple[GraspCandidate, ...]
    trials: tuple[TrialLog, ...]
    best: Any  # the action (int) or cell ((i, j)) validated, None without training trials
    q_table: tuple[dict[str, object], ...]
    perceptions: tuple[ScenePerception, ...] = ()  # one per episode


def placement_of(config: TwinConfig, episode: int) -> FloatArray:
    """``link_base_from_object`` of an episode: the default spot, or a seeded random one."""
    if config.placement == "default":
        return kin.default_placement()
    rng = np.random.default_rng([config.seed, STREAM_PLACEMENT, episode])
    x_m, y_m = rng.uniform(0.36, 0.44), rng.uniform(-0.06, 0.06)
    yaw = rng.uniform(-math.pi / 4.0, math.pi / 4.0)
    return kin.default_placement(x_m=float(x_m), y_m=float(y_m), yaw_rad=float(yaw))


def in_hand_camera(config: TwinConfig) -> CameraModel:
    """The in-hand D415 of the twin at the configured resolution."""
    return realsense("D415", *config.in_hand_resolution, clip_distance_m=IN_HAND_CLIP_M)


def replaced_pose(
    config: TwinConfig, base_from_object: FloatArray, episode: int, trial: int
) -> FloatArray:
    """Where the object really lies in a trial: the episode's pose plus the small error of
    putting it back (uniform in +-jitter), so trials of one action differ as in a lab."""
    rng = np.random.default_rng([config.seed, STREAM_REPLACEMENT, episode, trial])
    dx, dy = rng.uniform(-config.placement_jitter_m, config.placement_jitter_m, size=2)
    dyaw = math.radians(
        float(rng.uniform(-config.placement_jitter_deg, config.placement_jitter_deg))
    )
    delta = kin.default_placement(x_m=float(dx), y_m=float(dy), yaw_rad=dyaw, table_z_m=0.0)
    moved = base_from_object.copy()
    moved[:3, :3] = delta[:3, :3] @ base_from_object[:3, :3]
    moved[:3, 3] = base_from_object[:3, 3] + delta[:3, 3]
    return moved


def true_delta_z_m(pitch_true_deg: float, slip_in_tcp_m: FloatArray) -> float:
    """The seed's dz evaluated on the physics' true in-hand motion (ground truth of ``dz``).

    The measured dtheta reads the in-hand rotation phi about link_tcp y as -phi; for a motion
    l = R_y(phi) g + s of the object point g that sat at the TCP at grasp (g = 0, l = slip),
    dz = (g - R_y(dtheta) l) . z with dtheta = -phi, whatever point the axes start at when the
    rotation is about the grasp line.
    """
    dtheta = -math.radians(pitch_true_deg)
    sx, sz = float(slip_in_tcp_m[0]), float(slip_in_tcp_m[2])
    return -(-math.sin(dtheta) * sx + math.cos(dtheta) * sz)


def _stamp(t_ns: int) -> int:
    return EPOCH_NS + t_ns


def _in_hand_frame(
    camera: CameraModel,
    spec: ObjectSpec,
    gripper: GripperGeometry,
    base_from_tcp: FloatArray,
    base_from_object: FloatArray,
    opening_m: float,
    tcp_from_camera: FloatArray,
    rng: np.random.Generator,
) -> NDArray[np.float32]:
    """Depth-only in-hand cloud (the stability pipeline uses no colour)."""
    meshes, _ = grasp_scene_meshes(
        spec.mesh,
        base_from_object,
        table_z_m=kin.TABLE_Z_M,
        gripper=gripper,
        base_from_tcp=base_from_tcp,
        opening_m=opening_m,
    )
    frame = render_frame(camera, base_from_tcp @ tcp_from_camera, meshes, rng)
    return frame.points


def _tf_at(q: FloatArray, stamp_ns: int) -> list[Transform]:
    return kin.tf_tree(q, stamp_ns)[1]


def _lift_q(base_from_tcp_lift: FloatArray, q_grasp: FloatArray) -> FloatArray:
    result = kin.ik(base_from_tcp_lift, q_grasp)
    return np.asarray(result.q if result.success else q_grasp, dtype=np.float64)


def _object_frame_grasp(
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


def _com_in_perceived_frame(
    com_m: FloatArray, base_from_object: FloatArray, base_from_object_est: FloatArray
) -> tuple[float, float]:
    """(x, y) of the true CoM in the perceived object frame (where grasp_*_obj_m live)."""
    com_base = (
        base_from_object[:3, :3] @ np.asarray(com_m, dtype=np.float64) + base_from_object[:3, 3]
    )
    com_est = invert(base_from_object_est) @ np.append(com_base, 1.0)
    return float(com_est[0]), float(com_est[1])


def _state_key(config: TwinConfig, candidate: GraspCandidate, reference_yaw: float) -> str:
    if config.strategy == wk.STRATEGY_GRID:
        return grid_key(
            config.object_id,
            reference_yaw,
            candidate.cell_i,
            candidate.cell_j,
            candidate.nx,
            candidate.ny,
        )
    return major_axis_key(config.object_id, reference_yaw)


def _nan3() -> tuple[float, float, float]:
    return (math.nan, math.nan, math.nan)


def _select_best(config: TwinConfig, logs: Sequence[TrialLog]) -> Any:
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
    by: Literal["action", "cell"] = "cell" if config.strategy == wk.STRATEGY_GRID else "action"
    return summarize(table, by=by, phase=wk.PHASE_TRAIN).best


class _Loop:
    """State of one running session (kept small: the recorder holds what is written)."""

    def __init__(self, config: TwinConfig, recorder: SessionRecorder, progress: Progress | None):
        self.config = config
        self.recorder = recorder
        self.progress = progress
        self.spec = get_object(config.object_id)
        self.gripper = GripperGeometry()
        self.in_hand = in_hand_camera(config)
        self.scene = realsense("D455", *config.scene_resolution)
        self.q_table = QTable(config.qlearning)
        self.policy = EpsilonGreedyPolicy(
            config.policy, rng=np.random.default_rng([config.seed, STREAM_POLICY])
        )
        static, _ = kin.tf_tree(kin.HOME_Q_RAD, _stamp(0))
        self.static_tf = static
        in_hand_tf = next(t for t in static if t.child == wk.FRAME_IN_HAND_OPTICAL)
        # The replay reads this single static hop back from /tf_static: same bits online.
        self.tcp_from_camera = matrix_from_tq(in_hand_tf.translation, in_hand_tf.rotation_xyzw)
        self.clock_ns = 0
        self.trial = 0
        self.logs: list[TrialLog] = []
        self.perceptions: list[ScenePerception] = []
        # The database from the very STL bytes the session attaches: the replay rebuilds it.
        meshes = perception_meshes(self.spec, distractors=config.distractors)
        self.database = build_database(
            {oid: mesh_from_stl(stl, name=oid) for oid, stl in meshes.items()},
            params=config.perception,
            seed=config.seed,
        )
        self.total = config.episodes * (config.trials + config.validate)

    # -- episode ------------------------------------------------------------------------------
    def episode(self, episode: int, n_train: int, n_validate: int) -> list[GraspCandidate]:
        cfg, rec = self.config, self.recorder
        base_from_object = placement_of(cfg, episode)  # ground truth: physics and cameras
        rec.begin_episode(episode, stamp_ns=_stamp(self.clock_ns))
        stamp = _stamp(self.clock_ns)
        static = [dataclasses.replace(t, stamp_ns=stamp) for t in self.static_tf]
        rec.log_tf(static, static=True)
        rec.log_tf(_tf_at(kin.HOME_Q_RAD, stamp))
        scene_rng = np.random.default_rng([cfg.seed, STREAM_CAMERA, episode, 1 << 20])
        meshes, colours = grasp_scene_meshes(self.spec.mesh, base_from_object)
        scene = render_frame(self.scene, kin.world_from_d455(), meshes, scene_rng, colours=colours)
        rec.log_cloud(
            wk.TOPIC_CLOUD_SCENE,
            scene.points,
            rgb=scene.rgb,
            frame_id=wk.FRAME_SCENE_OPTICAL,
            stamp_ns=stamp,
        )
        perceived = self._perceive(episode, scene.points, static, stamp)
        base_from_object_est = (
            base_from_object
            if perceived.source == SOURCE_GROUND_TRUTH or perceived.base_from_object is None
            else perceived.base_from_object
        )
        for topic, pose in (
            (wk.TOPIC_OBJECT_POSE, base_from_object_est),
            (wk.TOPIC_OBJECT_POSE_TRUE, base_from_object),
        ):
            t, q = tq_from_matrix(pose)
            rec.log_pose(topic, Pose(t, q), frame_id=wk.FRAME_BASE, stamp_ns=stamp)
        text = typestore().types[wk.TYPE_STRING](data=perceived.to_json())
        rec.log_message(wk.TOPIC_DETECTION, wk.TYPE_STRING, text, stamp_ns=stamp, latched=True)
        if cfg.grasps is None:
            checks = plan_candidates(
                cfg.strategy,
                np.asarray(self.spec.mesh.vertices, dtype=np.float64),
                np.asarray(self.spec.mesh.faces, dtype=np.int64),
                base_from_object_est,
                rng=np.random.default_rng([cfg.seed, STREAM_CANDIDATES, episode]),
                gripper=self.gripper,
            )
        else:
            checks = self._known_candidates(cfg.grasps, base_from_object_est)
        candidates = [c.candidate for c in checks]
        rec.log_candidates(
            candidates, object_id=cfg.object_id, strategy=cfg.strategy, stamp_ns=stamp
        )
        reference_yaw = candidates[0].yaw_rad if candidates else 0.0
        states = [_state_key(cfg, c, reference_yaw) for c in candidates]
        poses = (base_from_object, base_from_object_est)
        for _ in range(n_train):
            self._trial(episode, wk.PHASE_TRAIN, checks, states, poses, forced=None)
        if cfg.grasps is None:
            best = _select_best(cfg, [log for log in self.logs if log.episode == episode])
            forced = self._index_of(best, candidates)
        else:
            forced = self._best_known(cfg.grasps, candidates)
        for _ in range(n_validate):
            if forced is None:
                break
            self._trial(episode, wk.PHASE_VALIDATE, checks, states, poses, forced)
        rec.end_episode(stamp_ns=_stamp(self.clock_ns))
        return candidates

    def _perceive(
        self,
        episode: int,
        scene_points: NDArray[np.float32],
        static: Sequence[Transform],
        stamp_ns: int,
    ) -> ScenePerception:
        """Perception on the recorded cloud, with the camera looked up in the recorded TF."""
        cfg = self.config
        base_from_camera = scene_base_from_camera(TfBuffer([], static), stamp_ns)
        perceived = perceive_scene(
            scene_points,
            base_from_camera=base_from_camera,
            database=self.database,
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

    def _known_candidates(
        self, grasps: ObjectGrasps, base_from_object_est: FloatArray
    ) -> list[CandidateCheck]:
        """Exported grasps mapped through the perceived pose, checked on this placement."""
        validator = CellValidator(
            np.asarray(self.spec.mesh.vertices, dtype=np.float64),
            np.asarray(self.spec.mesh.faces, dtype=np.int64),
            base_from_object_est,
            gripper=self.gripper,
        )
        return [validator.check(c) for c in candidates_on_placement(grasps, base_from_object_est)]

    def _best_known(self, grasps: ObjectGrasps, candidates: Sequence[GraspCandidate]) -> int | None:
        """The best-ranked exported grasp that is valid here (a* unless it became invalid)."""
        by_key = {key_of_candidate(c, self.config.strategy): c for c in candidates}
        for g in grasps.ranked:
            c = by_key.get(g.key)
            if c is not None and c.is_valid:
                return c.index
        return None

    def _index_of(self, best: Any, candidates: Sequence[GraspCandidate]) -> int | None:
        if best is None:
            return None
        if self.config.strategy == wk.STRATEGY_GRID:
            i, j = best
            return next(
                (c.index for c in candidates if (c.cell_i, c.cell_j) == (i, j) and c.is_valid),
                None,
            )
        return int(best)

    # -- trial --------------------------------------------------------------------------------
    def _choose(self, states: Sequence[str], candidates: Sequence[GraspCandidate]) -> Any:
        if self.config.strategy == wk.STRATEGY_GRID:
            q_values = np.array([self.q_table.q(s, GRID_ACTION_SLOT) for s in states])
            return q_values, self.policy.choose(q_values)
        q_values = self.q_table.q_values(states[0])
        allowed = [c.index for c in candidates if c.is_valid]
        return q_values, self.policy.choose(q_values, allowed)

    def _trial(
        self,
        episode: int,
        phase: str,
        checks: Sequence[CandidateCheck],
        states: Sequence[str],
        poses: tuple[FloatArray, FloatArray],
        forced: int | None,
    ) -> None:
        cfg, rec = self.config, self.recorder
        base_from_object, base_from_object_est = poses  # truth (physics), perceived (robot)
        candidates = [c.candidate for c in checks]
        start = _stamp(self.clock_ns)
        trial = rec.begin_trial(episode=episode, phase=phase, stamp_ns=start)
        if forced is None:
            q_values, choice = self._choose(states, candidates)
            index, epsilon, explored = choice.index, choice.epsilon, choice.explored
        else:
            q_values = (
                np.array([self.q_table.q(s, GRID_ACTION_SLOT) for s in states])
                if cfg.strategy == wk.STRATEGY_GRID
                else self.q_table.q_values(states[0])
            )
            index, epsilon, explored = forced, 0.0, False
        candidate = candidates[index]
        state = states[index] if cfg.strategy == wk.STRATEGY_GRID else states[0]
        slot = GRID_ACTION_SLOT if cfg.strategy == wk.STRATEGY_GRID else index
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
                _object_frame_grasp(candidate, base_from_object_est),
                strict=True,
            )
        )
        # The true CoM in the frame the candidates were placed in (the perceived one): a pose
        # perceived turned by 180 degrees would otherwise flip the sign of the CoM's truth.
        com_x, com_y = _com_in_perceived_frame(
            self.spec.com_m, base_from_object, base_from_object_est
        )
        extra["com_x_obj_true_m"], extra["com_y_obj_true_m"] = com_x, com_y
        if not candidate.is_valid:
            reward, regime = compute_reward(
                math.nan, math.nan, is_valid=False, constants=cfg.reward
            )
            q_before, q_after = self.q_table.update(state, slot, reward)
            outcome = OutcomeRecord(
                episode=episode,
                trial=trial,
                action=index,
                delta_theta_deg=math.nan,
                delta_z_m=math.nan,
                theta_deg=math.nan,
                z_m=math.nan,
                n_lift=0,
                valid=False,
                drop=False,
                stable=False,
                regime=regime,
                reward=reward,
                q_before=q_before,
                q_after=q_after,
                flag="not_executed",
            )
            end = start + 1_000_000
            rec.log_outcome(outcome, stamp_ns=end)
            pitch_true, dz_true = math.nan, math.nan
        else:
            outcome, end, pitch_true, dz_true = self._execute(
                episode, trial, index, checks[index], state, slot, base_from_object, start
            )
        extra["pitch_true_deg"] = pitch_true
        extra["dz_true_m"] = dz_true
        if cfg.grasps is not None:
            known = cfg.grasps.grasp(key_of_candidate(candidate, cfg.strategy))
            extra["grasp_rank"] = known.rank
        rec.end_trial(stamp_ns=end, extra=extra)
        self.clock_ns = end - EPOCH_NS + TRIAL_GAP_NS
        self.logs.append(
            TrialLog(
                episode,
                trial,
                phase,
                index,
                bool(explored),
                candidate,
                outcome,
                pitch_true,
                dz_true,
            )
        )
        self.trial += 1
        if self.progress is not None:
            self.progress(self.trial, self.total, f"{phase} trial {trial}: {outcome.regime}")

    def _execute(
        self,
        episode: int,
        trial: int,
        index: int,
        check: CandidateCheck,
        state: str,
        slot: int,
        base_from_object: FloatArray,
        start: int,
    ) -> tuple[OutcomeRecord, int, float, float]:
        cfg, rec = self.config, self.recorder
        candidate = check.candidate
        actual_pose = replaced_pose(cfg, base_from_object, episode, trial)
        t, q = tq_from_matrix(actual_pose)
        rec.log_pose(
            wk.TOPIC_OBJECT_POSE_TRUE,
            Pose(t, q),
            frame_id=wk.FRAME_BASE,
            stamp_ns=start,
            latched=False,
        )
        execution: GraspExecution = execute_grasp(
            self.spec,
            base_from_object=actual_pose,
            base_from_tcp_safe=candidate_matrix(candidate.safe),
            base_from_tcp_grasp=candidate_matrix(candidate.grasp),
            params=cfg.physics,
            table_z_m=kin.TABLE_Z_M,
        )
        grasp_stamp = start + execution.sim_time_ns_at_grasp
        lift_stamp = start + execution.sim_time_ns_at_lift
        end = start + execution.sim_time_ns_end
        q_safe = np.asarray(check.q_safe, dtype=np.float64)
        q_grasp = np.asarray(check.q_grasp, dtype=np.float64)
        q_lift = _lift_q(execution.base_from_tcp_at_lift, q_grasp)
        dynamic = [_tf_at(q_safe, start), _tf_at(q_grasp, grasp_stamp), _tf_at(q_lift, lift_stamp)]
        for transforms in dynamic:
            rec.log_tf(transforms)
        # The replay looks the camera up in the recorded TF; the same buffer gives the same bits.
        tf = TfBuffer([t for ts in dynamic for t in ts], self.static_tf)
        base_from_camera_grasp = tf.lookup(wk.FRAME_BASE, wk.FRAME_IN_HAND_OPTICAL, grasp_stamp)
        base_from_camera_lift = tf.lookup(wk.FRAME_BASE, wk.FRAME_IN_HAND_OPTICAL, lift_stamp)
        camera_rng = np.random.default_rng([cfg.seed, STREAM_CAMERA, episode, trial])
        acquisitions = (  # the in-hand D415 right after closing, then at the lift pose
            (
                execution.base_from_tcp_at_grasp,
                execution.base_from_object_at_grasp,
                execution.opening_m_at_grasp,
                grasp_stamp,
                wk.EVENT_GRASP_CLOSED,
                wk.TOPIC_CLOUD_GRASP,
            ),
            (
                execution.base_from_tcp_at_lift,
                execution.base_from_object_at_lift,
                execution.opening_m_at_lift,
                lift_stamp,
                wk.EVENT_LIFT_DONE,
                wk.TOPIC_CLOUD_LIFT,
            ),
        )
        clouds = []
        for base_from_tcp, base_from_obj, opening_m, stamp, event, topic in acquisitions:
            points = _in_hand_frame(
                self.in_hand,
                self.spec,
                self.gripper,
                base_from_tcp,
                base_from_obj,
                opening_m,
                self.tcp_from_camera,
                camera_rng,
            )
            rec.log_event(event, stamp_ns=stamp)
            rec.log_cloud(topic, points, frame_id=wk.FRAME_IN_HAND_OPTICAL, stamp_ns=stamp)
            clouds.append(points)
        grasp_points, lift_points = clouds
        in_base = cfg.stability.floor_frame == FLOOR_FRAME_BASE
        metrics = measure_stability(
            grasp_points,
            lift_points,
            tcp_from_camera_grasp=self.tcp_from_camera,
            tcp_from_camera_lift=self.tcp_from_camera,
            params=cfg.stability,
            rng=stability_rng(cfg.seed, episode, trial),
            base_from_camera_grasp=base_from_camera_grasp if in_base else None,
            base_from_camera_lift=base_from_camera_lift if in_base else None,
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
        outcome = OutcomeRecord(
            episode=episode,
            trial=trial,
            action=index,
            delta_theta_deg=metrics.delta_theta_deg,
            delta_z_m=metrics.delta_z_m,
            theta_deg=metrics.theta_deg,
            z_m=metrics.z_m,
            n_lift=metrics.n_lift,
            valid=True,
            drop=regime == "drop",
            stable=regime == "stable",
            regime=regime,
            reward=reward,
            q_before=q_before,
            q_after=q_after,
            flag=metrics.flag,
            grasp_axis_start=tuple(metrics.grasp_axis_start),  # type: ignore[arg-type]
            grasp_axis_end=tuple(metrics.grasp_axis_end),  # type: ignore[arg-type]
            lift_axis_start=tuple(metrics.lift_axis_start),  # type: ignore[arg-type]
            lift_axis_end=tuple(metrics.lift_axis_end),  # type: ignore[arg-type]
        )
        rec.log_outcome(outcome, stamp_ns=end)
        pitch_true = float(execution.pitch_in_hand_deg)
        return outcome, end, pitch_true, true_delta_z_m(pitch_true, execution.slip_in_tcp_m)


def run_twin_session(
    config: TwinConfig,
    out: str | Path,
    *,
    overwrite: bool = False,
    resume: bool = False,
    progress: Progress | None = None,
) -> TwinSession:
    """Record one twin session into ``out`` (a new session directory) and return what it did.

    With ``resume`` the episodes are appended to the session at ``out`` (same object,
    calibration and constants; the seed may differ): they are numbered after its last
    episode and stamped after its last message, and their learner starts afresh.
    """
    first_episode, clock_ns = 0, 0
    # a session killed before its first trial finished has nothing to continue after
    if resume and Path(out).is_dir() and any(Path(out).glob("trial_*.mcap")):
        from comgrasp.analysis.session import open_session

        previous = open_session(out)
        episodes = previous.trials["episode"].drop_nulls()
        first_episode = int(episodes.max()) + 1 if len(episodes) else 0  # type: ignore[arg-type]
        end_ns = int(previous.info()["end_ns"])
        clock_ns = max(0, end_ns - EPOCH_NS + TRIAL_GAP_NS)
    spec = get_object(config.object_id)
    object_info = describe(spec)
    object_info["object_id"] = spec.object_id
    object_info["source"] = "twin ground truth"
    # The major axis and centroid the candidates are placed along: offsets are measured from
    # this centroid, so the CoM's offset along the axis is what the CoM estimate is judged by.
    axes = principal_axes(
        np.asarray(spec.mesh.vertices, dtype=np.float64),
        np.asarray(spec.mesh.faces, dtype=np.int64),
    )
    object_info["centroid_m"] = [float(v) for v in axes.centroid]
    object_info["major_axis"] = [float(v) for v in axes.major_axis]
    object_info["com_axis_offset_m"] = float((spec.com_m - axes.centroid) @ axes.major_axis)
    calibration = {
        "robot": {"model": "xArm6", "dh_rows_mm": [list(r) for r in kin.DH_ROWS_MM]},
        "tcp_offset_m": kin.TCP_OFFSET_M,
        "in_hand_camera": in_hand_camera(config).as_dict(),
        "scene_camera": realsense("D455", *config.scene_resolution).as_dict(),
    }
    with SessionRecorder(
        out,
        config=config.to_config(),
        object_info=object_info,
        calibration=calibration,
        session_info={"source": "twin", "created_ns": EPOCH_NS},
        compression=config.compression,  # type: ignore[arg-type]
        overwrite=overwrite,
        resume=resume,
    ) as recorder:
        for object_id, stl in perception_meshes(spec, distractors=config.distractors).items():
            recorder.attach_mesh(object_id, stl)
        loop = _Loop(config, recorder, progress)
        loop.clock_ns = clock_ns
        candidates: list[GraspCandidate] = []
        for episode in range(first_episode, first_episode + config.episodes):
            candidates = loop.episode(episode, config.trials, config.validate)
        path = recorder.path
    best = _select_best(config, loop.logs)
    if best is None and config.grasps is not None:
        best = config.grasps.selected
    return TwinSession(
        path=Path(path),
        config=config,
        spec=spec,
        candidates=tuple(candidates),
        trials=tuple(loop.logs),
        best=best,
        q_table=tuple(loop.q_table.rows()),
        perceptions=tuple(loop.perceptions),
    )
