"""The MuJoCo twin of the xArm6 cell: a :class:`~comgrasp.protocol.cell.Cell` for the protocol.

The episode protocol (:mod:`comgrasp.protocol.episode`, the thesis's online loop, seed file
000_9de0d789c8269500.txt, chapters 4-5) runs against :class:`TwinCell`: it places the object
(the default spot or a seeded random one, put back with a small error each trial), renders the
scene D455 and the in-hand D415, simulates the grasp and lift in MuJoCo and knows the ground
truth (the object's pose, CoM, in-hand pitch and dz). :func:`run_twin_session` records one
session with it through :class:`SessionRecorder`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.analysis.perception.scene import (
    SOURCE_PERCEPTION,
    ScenePerception,
)
from comgrasp.catalog import Catalog, object_record
from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.dataset.reward_constants import RewardConstants
from comgrasp.dataset.session import open_session
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.stability_params import StabilityParams
from comgrasp.grasping.geometry import principal_axes
from comgrasp.grasping.knowledge import ObjectGrasps
from comgrasp.grasping.state_keys import YAW_BINS_FLOOR
from comgrasp.progress_types import DoneTotalLabelProgress
from comgrasp.protocol.cell import Capture
from comgrasp.protocol.episode import (
    EpisodeProtocol,
    ObjectKnowledge,
    ProtocolSettings,
    TrialLog,
    check_pose_source,
    check_strategy,
    select_best,
)
from comgrasp.protocol.policy_identify import IdentifyParams
from comgrasp.protocol.policy_params import POLICY_EPSILON_GREEDY, EpsilonSchedule
from comgrasp.recorder import SessionRecorder
from comgrasp.records import GraspCandidate, Transform
from comgrasp.robot import kinematics as kin
from comgrasp.robot.gripper import GripperGeometry
from comgrasp.sim.camera import grasp_scene_meshes, render_frame
from comgrasp.sim.objects import ObjectSpec, describe, write_stl
from comgrasp.sim.physics import GraspExecution, execute_grasp
from comgrasp.sim.physics_params import PhysicsParams
from comgrasp.sim.realsense import CameraModel, realsense
from comgrasp.sim.record_config import PLACEMENTS, RECORD_DEFAULTS, TWIN_POLICY
from comgrasp.transforms import invert, matrix_from_tq

FloatArray = NDArray[np.float64]

#: Simulated clock of a session starts here (2023-11-14T22:13:20Z), so stamps look like ROS time.
EPOCH_NS: Final = 1_700_000_000_000_000_000
#: Gap between trials (re-placing the object, moving home), simulated.
TRIAL_GAP_NS: Final = 2_000_000_000

# Random streams of the twin, one per purpose: default_rng([seed, STREAM, ...]) (the protocol's
# policy and candidate streams, 11 and 12, are in comgrasp.protocol.episode).
STREAM_CAMERA: Final = 13
STREAM_PLACEMENT: Final = 14
STREAM_REPLACEMENT: Final = 15  # per-trial error of putting the object back


#: The stability parameters of the twin: the defaults (the seed's, with the floor test read in
#: link_base: the table lies inside the seed's optical ROI at grasp time and would win the
#: RANSAC).
TWIN_STABILITY: Final = StabilityParams()
#: The in-hand D415 clips beyond 0.30 m (realsense-ros ``clip_distance``): nothing past the
#: stability ROI's 0.27 m is used, and the clipped clouds keep fixture sessions small.
IN_HAND_CLIP_M: Final = 0.30


def perception_meshes(
    spec: ObjectSpec, *, distractors: bool, catalog: Catalog | None = None
) -> dict[str, bytes]:
    """STL bytes of the perception database, attached to the session as ``mesh/<id>.stl``.

    The session's object under its id and, with ``distractors``, one mesh per other geometry
    of the catalogue in use (weight configurations of one geometry look alike, so only one
    each).
    """
    out = {spec.object_id: write_stl(spec)}
    if distractors:
        for other in (catalog or Catalog(None)).geometry_specs().values():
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

    # the defaults a recording is asked with (numpy-free, so the CLI shows them): written once
    object_id: str = RECORD_DEFAULTS.object_id
    strategy: str = RECORD_DEFAULTS.strategy
    trials: int = RECORD_DEFAULTS.trials
    validate: int = RECORD_DEFAULTS.validate
    seed: int = RECORD_DEFAULTS.seed
    episodes: int = RECORD_DEFAULTS.episodes
    placement: str = RECORD_DEFAULTS.placement  # one of PLACEMENTS: "default" | "random"
    policy: EpsilonSchedule = field(default_factory=lambda: TWIN_POLICY)
    qlearning: QLearningParams = field(default_factory=QLearningParams)
    reward: RewardConstants = field(default_factory=RewardConstants)
    stability: StabilityParams = field(default_factory=lambda: TWIN_STABILITY)
    physics: PhysicsParams = field(default_factory=lambda: TWIN_PHYSICS)
    placement_jitter_m: float = 0.002
    placement_jitter_deg: float = 1.0
    in_hand_resolution: tuple[int, int] = (424, 240)
    scene_resolution: tuple[int, int] = (424, 240)
    compression: str = RECORD_DEFAULTS.compression
    perception: PerceptionParams = field(default_factory=PerceptionParams)
    object_pose_source: str = SOURCE_PERCEPTION  # "perception" | "ground_truth"
    distractors: bool = True  # other catalogue geometries in the perception database
    grasps: ObjectGrasps | None = None  # exported grasps: validate them only, no training
    #: slots holding a slug (None: the catalogue entry's default); recorded when given
    filled: tuple[str, ...] | None = None
    #: the catalogue the object is looked up in (None: the built-ins); not part of the config
    catalog: Catalog | None = field(default=None, compare=False, repr=False)
    exploration: str = POLICY_EPSILON_GREEDY  # "epsilon_greedy" (seed) | "identify"
    identify: IdentifyParams = field(default_factory=IdentifyParams)
    state_yaw_bins: str = YAW_BINS_FLOOR  # "floor" (seed) | "centred"

    def __post_init__(self) -> None:
        check_strategy(self.strategy)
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
        if self.placement not in PLACEMENTS:
            msg = f"placement must be 'default' or 'random', got {self.placement!r}"
            raise ValueError(msg)
        if not (self.placement_jitter_m >= 0.0 and self.placement_jitter_deg >= 0.0):
            msg = "placement jitter must be >= 0"
            raise ValueError(msg)
        if self.compression not in wk.COMPRESSIONS:
            msg = f"compression must be none, lz4 or zstd, got {self.compression!r}"
            raise ValueError(msg)
        check_pose_source(self.object_pose_source)
        self.settings()  # the protocol's own checks (policy, yaw bins) at once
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

    def object_catalog(self) -> Catalog:
        """The catalogue in use (the built-ins when none was given)."""
        return self.catalog if self.catalog is not None else Catalog(None)

    def object_spec(self) -> ObjectSpec:
        """The session's object with its slots filled as configured."""
        return self.object_catalog().spec(self.object_id, self.filled)

    def settings(self) -> ProtocolSettings:
        """The constants the episode protocol learns with."""
        return ProtocolSettings(
            object_id=self.object_id,
            strategy=self.strategy,
            seed=self.seed,
            policy=self.policy,
            qlearning=self.qlearning,
            reward=self.reward,
            stability=self.stability,
            perception=self.perception,
            object_pose_source=self.object_pose_source,
            grasps=self.grasps,
            exploration=self.exploration,
            identify=self.identify,
            state_yaw_bins=self.state_yaw_bins,
        )

    def to_config(self) -> dict[str, Any]:
        """The session config (``comgrasp.config``): every constant and the seed."""
        about = {
            "object_id": self.object_id,
            "strategy": self.strategy,
            "trials": self.trials,
            "validate": self.validate,
            "episodes": self.episodes,
            "placement": self.placement,
            "placement_jitter_m": self.placement_jitter_m,
            "placement_jitter_deg": self.placement_jitter_deg,
            "policy": self._policy_config(),
        }
        twin = {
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
                    perception_meshes(
                        self.object_spec(),
                        distractors=self.distractors,
                        catalog=self.object_catalog(),
                    )
                ),
            },
            **({} if self.grasps is None else {"grasps": self.grasps.to_dict()}),
            **({} if self.filled is None else {"filled": list(self.filled)}),
            # written only where not the seed's, so the seed's configs keep their bytes
            **({} if self.state_yaw_bins == YAW_BINS_FLOOR else {"state_yaw_bins": "centred"}),
        }
        constants = SessionConfig(self.seed, self.stability, self.reward, self.qlearning)
        return constants.record("twin", about=about, sources=twin)

    def _policy_config(self) -> dict[str, Any]:
        """The config's ``policy``: the epsilon schedule, plus the name and parameters of
        any other exploration (absent: the seed's epsilon-greedy)."""
        out: dict[str, Any] = dataclasses.asdict(self.policy)
        if self.exploration != POLICY_EPSILON_GREEDY:
            out = {"name": self.exploration, **out, **self.identify.to_dict()}
        return out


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


def _tf_at(q: FloatArray, stamp_ns: int) -> list[Transform]:
    return kin.tf_tree(q, stamp_ns)[1]


def _com_in_perceived_frame(
    com_m: FloatArray, base_from_object: FloatArray, base_from_object_est: FloatArray
) -> tuple[float, float]:
    """(x, y) of the true CoM in the perceived object frame (where grasp_*_obj_m live)."""
    com_base = (
        base_from_object[:3, :3] @ np.asarray(com_m, dtype=np.float64) + base_from_object[:3, 3]
    )
    com_est = invert(base_from_object_est) @ np.append(com_base, 1.0)
    return float(com_est[0]), float(com_est[1])


class TwinCell:
    """The simulated cell: the twin's side of :class:`comgrasp.protocol.cell.Cell`.

    The arm moves in MuJoCo in one run per grasp: :meth:`move_to` takes the SAFE and GRASP
    targets, :meth:`close_gripper` simulates the descent, closure, lift and hold at once, and
    :meth:`lift` and :meth:`open_gripper` step the cell's clock and state to the lift and the
    end of that run. The clock is simulated (``EPOCH_NS`` + ``clock_ns``).
    """

    def __init__(self, config: TwinConfig, *, clock_ns: int = 0) -> None:
        self.config = config
        self.spec = config.object_spec()
        self._collision_cache = config.object_catalog().cache_dir()
        self.gripper = GripperGeometry()  # the Cell's gripper: the candidates are checked on it
        self.in_hand = in_hand_camera(config)
        self.scene = realsense("D455", *config.scene_resolution)
        self.clock_ns = clock_ns
        self._static, _ = kin.tf_tree(kin.HOME_Q_RAD, _stamp(0))
        self.tcp_from_camera = self._tcp_from_camera()
        self._episode = 0
        self._placement = kin.default_placement()
        self._q = np.asarray(kin.HOME_Q_RAD, dtype=np.float64)
        self._reset_trial()

    def _tcp_from_camera(self) -> FloatArray:
        hop = next(t for t in self._static if t.child == wk.FRAME_IN_HAND_OPTICAL)
        return matrix_from_tq(hop.translation, hop.rotation_xyzw)

    def _reset_trial(self) -> None:
        self._trial = 0
        self._actual: FloatArray | None = None
        self._targets: list[FloatArray] = []
        self._execution: GraspExecution | None = None
        self._at_lift = False
        self._start_ns = 0
        self._camera_rng: np.random.Generator | None = None

    def static_tf(self) -> list[Transform]:
        """Mounts and cameras, from the kinematic tree at home."""
        return list(self._static)

    def read_tf(self) -> list[Transform]:
        """The links at the current joint state, stamped now."""
        return _tf_at(self._q, self.now_ns())

    def now_ns(self) -> int:
        """The simulated clock."""
        return _stamp(self.clock_ns)

    def begin_episode(self, episode: int) -> None:
        """Place the object of the episode; the arm is at home."""
        self._episode = episode
        self._placement = placement_of(self.config, episode)
        self._q = np.asarray(kin.HOME_Q_RAD, dtype=np.float64)

    def object_truth(self) -> FloatArray:
        """The episode's ``link_base_from_object`` (physics and cameras use it)."""
        return self._placement

    def scene_cloud(self) -> Capture:
        """The D455 render of the table and the object (coloured), seeded per episode."""
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, STREAM_CAMERA, self._episode, 1 << 20])
        meshes, colours = grasp_scene_meshes(self.spec.mesh, self._placement)
        frame = render_frame(self.scene, kin.world_from_d455(), meshes, rng, colours=colours)
        return Capture(frame.points, wk.FRAME_SCENE_OPTICAL, self.now_ns(), rgb=frame.rgb)

    def begin_trial(self, episode: int, trial: int) -> FloatArray:
        """Put the object back with the trial's small error; its pose is the trial's truth."""
        self._reset_trial()
        self._trial = trial
        self._start_ns = self.now_ns()
        self._actual = replaced_pose(self.config, self._placement, episode, trial)
        self._camera_rng = np.random.default_rng([self.config.seed, STREAM_CAMERA, episode, trial])
        return self._actual

    def move_to(self, q_rad: FloatArray, base_from_tcp: FloatArray) -> None:
        """Take a target (SAFE, then GRASP): the simulation runs when the gripper closes."""
        self._q = np.asarray(q_rad, dtype=np.float64)
        self._targets.append(np.asarray(base_from_tcp, dtype=np.float64))

    def close_gripper(self) -> None:
        """Simulate descent from SAFE to GRASP, closure, lift and hold in one MuJoCo run."""
        if self._actual is None or len(self._targets) != 2:
            msg = "the twin closes the gripper after begin_trial and moves to SAFE and GRASP"
            raise RuntimeError(msg)
        safe, grasp = self._targets
        self._execution = execute_grasp(
            self.spec,
            base_from_object=self._actual,
            base_from_tcp_safe=safe,
            base_from_tcp_grasp=grasp,
            params=self.config.physics,
            table_z_m=kin.TABLE_Z_M,
            collision_cache=self._collision_cache,
        )
        self.clock_ns = self._start_ns - EPOCH_NS + self._execution.sim_time_ns_at_grasp

    def _executed(self) -> GraspExecution:
        if self._execution is None:
            msg = "the twin has not closed the gripper in this trial"
            raise RuntimeError(msg)
        return self._execution

    def lift(self) -> None:
        """The lift of the simulated run: the arm where the physics put the TCP."""
        execution = self._executed()
        q_grasp = self._q  # the arm closed the gripper at GRASP
        result = kin.ik(execution.base_from_tcp_at_lift, q_grasp)
        self._q = np.asarray(result.q if result.success else q_grasp, dtype=np.float64)
        self._at_lift = True
        self.clock_ns = self._start_ns - EPOCH_NS + execution.sim_time_ns_at_lift

    def open_gripper(self) -> None:
        """Release after the hold: the end of the simulated run."""
        self.clock_ns = self._start_ns - EPOCH_NS + self._executed().sim_time_ns_end

    def in_hand_cloud(self) -> Capture:
        """Depth-only D415 render at grasp or lift (the stability pipeline uses no colour)."""
        execution = self._executed()
        if self._camera_rng is None:
            msg = "the twin looks in hand only within a trial"
            raise RuntimeError(msg)
        if self._at_lift:
            base_from_tcp = execution.base_from_tcp_at_lift
            base_from_obj = execution.base_from_object_at_lift
            opening_m = execution.opening_m_at_lift
        else:
            base_from_tcp = execution.base_from_tcp_at_grasp
            base_from_obj = execution.base_from_object_at_grasp
            opening_m = execution.opening_m_at_grasp
        meshes, _ = grasp_scene_meshes(
            self.spec.mesh,
            base_from_obj,
            table_z_m=kin.TABLE_Z_M,
            gripper=self.gripper,
            base_from_tcp=base_from_tcp,
            opening_m=opening_m,
        )
        frame = render_frame(
            self.in_hand, base_from_tcp @ self.tcp_from_camera, meshes, self._camera_rng
        )
        return Capture(frame.points, wk.FRAME_IN_HAND_OPTICAL, self.now_ns())

    def trial_truth(self, base_from_object_est: FloatArray) -> dict[str, float]:
        """The true CoM in the perceived frame, and the physics' pitch and dz (NaN if not run).

        The CoM is given in the frame the candidates were placed in (the perceived one): a pose
        perceived turned by 180 degrees would otherwise flip the sign of the CoM's truth.
        """
        com_x, com_y = _com_in_perceived_frame(
            self.spec.com_m, self._placement, base_from_object_est
        )
        pitch, dz = math.nan, math.nan
        if self._execution is not None:
            pitch = float(self._execution.pitch_in_hand_deg)
            dz = true_delta_z_m(pitch, self._execution.slip_in_tcp_m)
        return {
            "com_x_obj_true_m": com_x,
            "com_y_obj_true_m": com_y,
            "pitch_true_deg": pitch,
            "dz_true_m": dz,
        }

    def end_trial(self, end_ns: int) -> None:
        """Re-placing the object and moving home take :data:`TRIAL_GAP_NS` of simulated time."""
        self._reset_trial()
        self.clock_ns = end_ns - EPOCH_NS + TRIAL_GAP_NS


def knowledge_of(config: TwinConfig) -> ObjectKnowledge:
    """The object's mesh and the perception database, from the STL bytes the session attaches
    (the replay rebuilds the same database from them)."""
    spec = config.object_spec()
    meshes = perception_meshes(
        spec, distractors=config.distractors, catalog=config.object_catalog()
    )
    return ObjectKnowledge.from_stl_bytes(spec.mesh, meshes, config.perception, config.seed)


def with_object_friction(config: TwinConfig) -> TwinConfig:
    """The config with the catalogue entry's friction defaults in its physics (recorded)."""
    friction = config.object_catalog().entry(config.object_id).friction
    if not friction:
        return config
    values: dict[str, Any] = {f"friction_{k}": float(v) for k, v in friction.items()}
    physics = dataclasses.replace(config.physics, **values)
    return dataclasses.replace(config, physics=physics)


def run_twin_session(
    config: TwinConfig,
    out: str | Path,
    *,
    overwrite: bool = False,
    resume: bool = False,
    progress: DoneTotalLabelProgress | None = None,
) -> TwinSession:
    """Record one twin session into ``out`` (a new session directory) and return what it did.

    With ``resume`` the episodes are appended to the session at ``out`` (same object,
    calibration and constants; the seed may differ): they are numbered after its last
    episode and stamped after its last message, and their learner starts afresh.
    """
    first_episode, clock_ns = 0, 0
    # a session killed before its first trial finished has nothing to continue after
    if resume and Path(out).is_dir() and any(Path(out).glob("trial_*.mcap")):
        previous = open_session(out)
        episodes = previous.trials["episode"].drop_nulls()
        first_episode = int(episodes.max()) + 1 if len(episodes) else 0  # type: ignore[arg-type]
        end_ns = int(previous.info()["end_ns"])
        clock_ns = max(0, end_ns - EPOCH_NS + TRIAL_GAP_NS)
    config = with_object_friction(config)
    spec = config.object_spec()
    object_info = describe(spec)
    object_info["object_id"] = spec.object_id
    object_info["source"] = "twin ground truth"
    object_info["catalog_entry"] = object_record(spec, config.object_catalog())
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
        meshes = perception_meshes(
            spec, distractors=config.distractors, catalog=config.object_catalog()
        )
        for object_id, stl in meshes.items():
            recorder.attach_mesh(object_id, stl)
        loop = EpisodeProtocol(
            config.settings(),
            TwinCell(config, clock_ns=clock_ns),
            recorder,
            knowledge_of(config),
            total_trials=config.episodes * (config.trials + config.validate),
            progress=progress,
        )
        candidates: list[GraspCandidate] = []
        for episode in range(first_episode, first_episode + config.episodes):
            candidates = loop.episode(episode, config.trials, config.validate)
        path = recorder.path
    best = select_best(config.strategy, loop.logs)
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
