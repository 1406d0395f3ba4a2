"""Record a session on the real cell (``record --cell xarm``), or plan one without moving.

:func:`run_lab_session` connects to the arm (one line naming the address when nothing answers,
before anything is written), opens both cameras, prepares the arm, and runs the episode
protocol into a new session directory: the twin's format (topics, TF tree, candidates,
actions, outcomes, constants) with the truth columns empty. Ctrl-C and a lost connection stop
the arm (the SDK's ``emergency_stop``) before the recorder closes the trial as aborted; every
finished trial is kept. :func:`plan_lab_session` (``--dry-run``) reads the arm's state and the
scene camera, plans every candidate and checks every motion against the limits, and moves
nothing.
"""

from __future__ import annotations

import dataclasses
import math
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.analysis.perception.scene import (
    perceive_scene,
    scene_base_from_camera,
)
from comgrasp.catalog import ObjectSpec
from comgrasp.catalog.spec import stl_bytes
from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.dataset.reward_constants import RewardConstants
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.stability_params import StabilityParams
from comgrasp.dataset.tf_buffer import TfBuffer
from comgrasp.grasping.candidates import candidate_matrix
from comgrasp.grasping.geometry import principal_axes
from comgrasp.grasping.validation import plan_candidates
from comgrasp.lab.lab_file import CameraSettings, LabConfig
from comgrasp.lab.objects import lab_object, lab_object_record
from comgrasp.lab.realsense_stream import RealSenseStream
from comgrasp.lab.xarm_cell import XArmCell, lab_static_tf, pose_text
from comgrasp.lab.xarm_driver import (
    ArmFault,
    Confirm,
    MotionRefused,
    XArmDriver,
    connect_arm,
)
from comgrasp.progress_types import DoneTotalLabelProgress
from comgrasp.protocol.cell import TrialAborted
from comgrasp.protocol.episode import (
    STREAM_CANDIDATES,
    EpisodeProtocol,
    ObjectKnowledge,
    ProtocolSettings,
    TrialLog,
    select_best,
)
from comgrasp.protocol.policy_params import EpsilonSchedule
from comgrasp.recorder import SessionRecorder
from comgrasp.robot import kinematics as kin

ArmFactory = Callable[..., Any]

#: Exploration of a lab session: the twin's (start random, decay slowly; seed 5.2.1).
LAB_POLICY = EpsilonSchedule(epsilon=1.0, epsilon_decay=0.95, epsilon_min=0.1)


@dataclass(frozen=True)
class LabResult:
    """What a lab session did: where it went, its trials, why it stopped."""

    path: Path
    trials: tuple[TrialLog, ...]
    aborted: tuple[tuple[int, str], ...]
    best: Any
    stopped_by: str  # "done", "Ctrl-C" or the fault's one line
    warnings: tuple[str, ...]


def _settings(config: LabConfig, spec: ObjectSpec) -> ProtocolSettings:
    return ProtocolSettings(
        object_id=spec.object_id,
        strategy=config.session.strategy,
        seed=config.session.seed,
        policy=LAB_POLICY,
        qlearning=QLearningParams(),
        reward=RewardConstants(),
        stability=StabilityParams(),
        perception=PerceptionParams(),
    )


def _knowledge(spec: ObjectSpec, settings: ProtocolSettings) -> ObjectKnowledge:
    """The object's mesh and a database of it alone (the lab knows what lies on the table)."""
    stls = {spec.object_id: stl_bytes(spec.mesh, spec.object_id)}  # the bytes the session attaches
    return ObjectKnowledge.from_stl_bytes(spec.mesh, stls, settings.perception, settings.seed)


def lab_config_record(config: LabConfig, settings: ProtocolSettings) -> dict[str, Any]:
    """The ``comgrasp.config`` of a lab session: the constants, the seed, the lab's settings."""
    s = config.session
    about = {
        "object_id": settings.object_id,
        "strategy": s.strategy,
        "trials": s.trials,
        "validate": s.validate,
        "episodes": s.episodes,
        "policy": dataclasses.asdict(settings.policy),
    }
    lab = {
        "perception": {
            "params": settings.perception.to_dict(),
            "order": "pruned",
            "distractors": False,
            "database": [settings.object_id],
        },
        "lab": config.as_dict(),
    }
    constants = SessionConfig(s.seed, settings.stability, settings.reward, settings.qlearning)
    return constants.record("xarm", about=about, sources=lab)


def object_info(spec: ObjectSpec, catalog_entry: dict[str, Any]) -> dict[str, Any]:
    """What the session says of its object: geometry, the axis and the catalogue entry it
    used (the lab's stated mass and CoM or slots); no truth columns (nothing measured)."""
    lo, hi = spec.mesh.bounds
    axes = principal_axes(
        np.asarray(spec.mesh.vertices, dtype=np.float64),
        np.asarray(spec.mesh.faces, dtype=np.int64),
    )
    return {
        "object_id": spec.object_id,
        "description": spec.description,
        "dimensions_m": [float(v) for v in (hi - lo)],
        "bounds_m": [[float(v) for v in lo], [float(v) for v in hi]],
        "centroid_m": [float(v) for v in axes.centroid],
        "major_axis": [float(v) for v in axes.major_axis],
        "mesh": f"mesh/{spec.object_id}.stl",
        "source": "lab catalogue entry (its CoM is what the session measures)",
        "catalog_entry": catalog_entry,
    }


def _camera_record(stream: RealSenseStream, settings: CameraSettings) -> dict[str, Any]:
    return {
        "model": settings.model,
        "serial": stream.serial,
        "depth_unit_m": stream.depth_unit_m,
        "intrinsics": stream.intrinsics.as_dict(),
        "frame": "depth optical (named by the session's optical frame)",
    }


def open_camera(settings: CameraSettings, name: str) -> RealSenseStream:
    """The live camera by serial, or the recording the lab file names (played back)."""
    return RealSenseStream(
        settings.stream, serial=settings.serial, recording=settings.recording, name=name
    )


@contextmanager
def stop_on_interrupt(driver: XArmDriver) -> Iterator[None]:
    """Ctrl-C stops the arm first, then goes on to the handler before (the recorder's)."""
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum: int, frame: FrameType | None) -> None:
        driver.stop()
        if callable(previous):
            previous(signum, frame)
        else:
            raise KeyboardInterrupt

    installed = False
    try:
        signal.signal(signal.SIGINT, handler)
        installed = True
    except ValueError:  # not the main thread: no signals to catch here
        pass
    try:
        yield
    finally:  # unless the handler before already put back its own (the recorder on SIGINT)
        if installed and signal.getsignal(signal.SIGINT) is handler:
            signal.signal(signal.SIGINT, previous)


def _connected_cell(
    config: LabConfig,
    stack: ExitStack,
    arm_factory: ArmFactory | None,
    confirm: Confirm | None,
    api: Any = None,
) -> tuple[XArmDriver, RealSenseStream, RealSenseStream]:
    if api is None:
        api = connect_arm(config.address, arm_factory, timeout_s=config.connect_timeout_s)
    driver = XArmDriver(api, config.limits, config.gripper, address=config.address, confirm=confirm)
    stack.callback(driver.disconnect)
    in_hand = stack.enter_context(open_camera(config.in_hand, "in-hand D415"))
    scene = stack.enter_context(open_camera(config.scene, "scene D455"))
    return driver, in_hand, scene


def run_lab_session(
    config: LabConfig,
    out: str | Path,
    *,
    arm_factory: ArmFactory | None = None,
    confirm: Confirm | None = None,
    operator: Callable[[str], None] | None = None,
    overwrite: bool = False,
    progress: DoneTotalLabelProgress | None = None,
    api: Any = None,
) -> LabResult:
    """Record one session on the cell; a fault before the first trial leaves no session.

    ``api``: an ``XArmAPI`` already connected (:func:`connect_arm`), else one is connected.
    """
    spec = lab_object(config)
    settings = _settings(config, spec)
    knowledge = _knowledge(spec, settings)
    s = config.session
    with ExitStack() as stack:
        driver, in_hand, scene = _connected_cell(config, stack, arm_factory, confirm, api)
        driver.prepare()
        cell = XArmCell(config, driver, in_hand, scene, operator=operator)
        # the first motion (confirmed by the operator) before anything is written: a "no"
        # leaves no session behind
        cell.home("home before the session")
        calibration = {
            "robot": {"model": "xArm6", "dh_rows_mm": [list(r) for r in kin.DH_ROWS_MM]},
            "tcp_offset_m": kin.TCP_OFFSET_M,
            "in_hand_camera": _camera_record(in_hand, config.in_hand),
            "scene_camera": _camera_record(scene, config.scene),
            "hand_eye": config.hand_eye.as_dict(),
            "scene_calibration": config.scene_camera.as_dict(),
        }
        stopped_by = "done"
        recorder = SessionRecorder(
            out,
            config=lab_config_record(config, settings),
            object_info=object_info(spec, lab_object_record(config, spec)),
            calibration=calibration,
            session_info={"source": "xarm", "created_ns": time.time_ns()},
            compression=s.compression,  # type: ignore[arg-type]
            overwrite=overwrite,
        )
        with recorder, stop_on_interrupt(driver):
            recorder.attach_mesh(spec.object_id, stl_bytes(spec.mesh, spec.object_id))
            loop = EpisodeProtocol(
                settings,
                cell,
                recorder,
                knowledge,
                total_trials=s.episodes * (s.trials + s.validate),
                progress=progress,
            )
            try:
                for episode in range(s.episodes):
                    loop.episode(episode, s.trials, s.validate)
            except KeyboardInterrupt:
                driver.stop()
                stopped_by = "Ctrl-C"
            except TrialAborted as fault:  # recorded as aborted by the protocol
                driver.stop()
                stopped_by = fault.reason
            path = recorder.path
        if stopped_by == "done":
            cell.home("home at the end of the session")
    return LabResult(
        path=Path(path),
        trials=tuple(loop.logs),
        aborted=tuple(loop.aborted),
        best=select_best(s.strategy, loop.logs),
        stopped_by=stopped_by,
        warnings=tuple(driver.warnings),
    )


@dataclass(frozen=True)
class PlannedTrial:
    """One candidate of a dry run, with the verdict of every motion it would make."""

    index: int
    valid: bool
    reason: str  # why the planner refused it, or the first refused motion, or ""
    motions: tuple[str, ...]


def plan_lab_session(
    config: LabConfig, *, arm_factory: ArmFactory | None = None, api: Any = None
) -> tuple[str, list[PlannedTrial]]:
    """``--dry-run``: read the arm and the scene, plan and check every motion; move nothing.

    Returns a header line (the arm's state, the perception) and one plan per candidate.
    """
    spec = lab_object(config)
    settings = _settings(config, spec)
    knowledge = _knowledge(spec, settings)
    with ExitStack() as stack:
        driver, _, scene = _connected_cell(config, stack, arm_factory, None, api)
        q_now = driver.joints_rad()  # read only: nothing is enabled, nothing moves
        capture = scene.capture()
        stamp = time.time_ns()
    tf = TfBuffer([], lab_static_tf(config, stamp))
    perceived = perceive_scene(
        capture.points,
        base_from_camera=scene_base_from_camera(tf, stamp),
        database=knowledge.database,
        params=settings.perception,
        seed=settings.seed,
        episode=0,
        object_id=settings.object_id,
    )
    now = " ".join(f"{math.degrees(float(v)):.1f}" for v in q_now)
    header = f"arm {config.address}: joints now [{now}] deg; perception: {perceived.reason}"
    if perceived.base_from_object is None:
        return header, []
    checks = plan_candidates(
        settings.strategy,
        knowledge.vertices,
        knowledge.faces,
        perceived.base_from_object,
        rng=np.random.default_rng([settings.seed, STREAM_CANDIDATES, 0]),
        gripper=XArmCell.gripper_geometry(),
    )
    plans = []
    home = config.home_rad()
    for check in checks:
        c = check.candidate
        if not c.is_valid or check.q_safe is None or check.q_grasp is None:
            plans.append(PlannedTrial(c.index, False, c.invalid_reason or "invalid", ()))
            continue
        motions, reason = [], ""
        steps = (
            ("home", home, kin.base_from_tcp(home)),
            ("SAFE", np.asarray(check.q_safe), candidate_matrix(c.safe)),
            ("GRASP", np.asarray(check.q_grasp), candidate_matrix(c.grasp)),
        )
        q_at = q_now
        for name, q, pose in steps:
            try:
                driver.check_target(q, pose, name)
                driver.check_path(q_at, q, name)
                motions.append(f"{name} {pose_text(pose)}")
            except MotionRefused as err:
                reason = reason or err.reason
            q_at = q
        lifted = candidate_matrix(c.grasp)
        lifted[2, 3] += config.lift_m
        why = config.limits.workspace_violation(1000.0 * lifted[:3, 3], "lift")
        if why is None:
            motions.append(f"lift {1000 * config.lift_m:.0f} mm to {pose_text(lifted)}")
        else:
            reason = reason or f"lift refused: {why}"
        plans.append(PlannedTrial(c.index, not reason, reason, tuple(motions)))
    return header, plans


__all__ = [
    "LAB_POLICY",
    "ArmFault",
    "LabResult",
    "PlannedTrial",
    "lab_config_record",
    "object_info",
    "plan_lab_session",
    "run_lab_session",
    "stop_on_interrupt",
]
