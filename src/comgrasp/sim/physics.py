"""Grasp-and-lift physics of the twin in MuJoCo: approach, close, lift, hold.

The object is a free body with its true mass, CoM and inertia; the gripper is a palm welded to
a mocap target (the arm, assumed ideal) with two coupled slide-joint fingers pushed by
force-limited motors. Whether a grasp pitches, slips or drops comes out of the contact dynamics
(gravity torque about the grasp line against the pads' friction), never from a formula.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from comgrasp.array_checks import matrix4
from comgrasp.catalog.spec import COLLISION_BOXES
from comgrasp.sim.collision import convex_pieces
from comgrasp.sim.mjcf import collision_boxes, scene_xml
from comgrasp.sim.objects import ObjectSpec
from comgrasp.sim.physics_params import PhysicsParams
from comgrasp.transforms import invert, matrix_from_quat, quat_from_matrix

FloatArray = NDArray[np.float64]

_STALL_SPEED_MPS = 2e-3  # finger speed below which the jaws count as stalled
_STALL_STEPS = 10  # consecutive slow steps that end the closing phase
_MIN_CLOSE_S = 0.05


@dataclass(frozen=True)
class TrajectorySample:
    """Poses at one instant of the simulated trial (for /tf and for views)."""

    stamp_ns: int  # simulated time since the start of the trial
    base_from_tcp: FloatArray  # (4, 4) commanded TCP pose
    base_from_object: FloatArray  # (4, 4) simulated object pose
    opening_m: float  # distance between the pads


@dataclass(frozen=True)
class GraspExecution:
    """Outcome of one simulated grasp-and-lift: poses at grasp and at lift, and ground truth.

    ``base_from_tcp_*`` are the commanded (arm) poses; ``object_in_tcp_*`` equal
    ``invert(base_from_tcp_*) @ base_from_object_*``. ``pitch_in_hand_deg`` is the signed
    rotation phi of the object about the TCP y axis (the grasp line) from grasp to lift; the
    stability pipeline reads it as delta-theta = -phi (docs/stability.md, step 7). ``slip_m``
    is the displacement, relative to the TCP, of the object point that sat at the TCP at grasp.
    """

    base_from_object_at_grasp: FloatArray
    base_from_object_at_lift: FloatArray
    base_from_tcp_at_grasp: FloatArray
    base_from_tcp_at_lift: FloatArray
    object_in_tcp_at_grasp: FloatArray
    object_in_tcp_at_lift: FloatArray
    opening_m_at_grasp: float
    opening_m_at_lift: float
    pitch_in_hand_deg: float
    slip_m: float
    slip_in_tcp_m: FloatArray  # (3,)
    object_rise_m: float  # rise of the object's CoM from grasp to lift
    dropped: bool
    contact_lost: bool
    object_moved_at_approach_m: float  # CoM displacement caused by the approach (a collision)
    sim_time_ns_at_grasp: int
    sim_time_ns_at_lift: int
    sim_time_ns_end: int
    trajectory: tuple[TrajectorySample, ...]


def _check_pose(name: str, matrix: FloatArray) -> FloatArray:
    m = matrix4(matrix, name)
    rotation = m[:3, :3]
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6):
        msg = f"{name} has a rotation part that is not orthonormal"
        raise ValueError(msg)
    return m


@lru_cache(maxsize=32)
def _compiled(xml: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(xml)


def clear_model_cache() -> None:
    """Forget the compiled models (results never depend on the cache; tests check that)."""
    _compiled.cache_clear()


def build_model(
    spec: ObjectSpec,
    params: PhysicsParams,
    *,
    table_z_m: float = 0.0,
    collision_cache: Path | None = None,
) -> mujoco.MjModel:
    """Compiled MuJoCo model of the grasp scene for ``spec`` (cached by its MJCF text).

    The object collides as voxel boxes (``spec.collision`` ``boxes``, the built-ins) or as
    convex pieces (``convex``: cached in ``collision_cache``, beside the catalogue).
    """
    hulls: tuple[NDArray[np.float64], ...] = ()
    if spec.collision == COLLISION_BOXES:
        boxes = collision_boxes(spec.mesh, pitch_m=params.voxel_pitch_m)
    else:
        boxes, hulls = (), convex_pieces(spec, collision_cache)
    xml = scene_xml(spec, params, boxes=boxes, hulls=hulls, table_z_m=table_z_m)
    try:
        return _compiled(xml)
    except ValueError as err:  # MuJoCo reports compile errors as ValueError
        msg = f"{spec.object_id}: MuJoCo rejected the grasp scene: {err}"
        raise ValueError(msg) from None


def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _slerp(q0: FloatArray, q1: FloatArray, s: float) -> FloatArray:
    """Spherical interpolation of unit quaternions (x, y, z, w)."""
    dot = float(q0 @ q1)
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + s * (q1 - q0)
        return np.asarray(q / np.linalg.norm(q), dtype=np.float64)
    theta = math.acos(dot)
    q = (math.sin((1.0 - s) * theta) * q0 + math.sin(s * theta) * q1) / math.sin(theta)
    return np.asarray(q, dtype=np.float64)


class _Scene:
    """Runtime handles of one MjModel/MjData pair."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        named = mujoco.mj_name2id
        obj = mujoco.mjtObj
        self.object_body = named(model, obj.mjOBJ_BODY, "object")
        self.palm_body = named(model, obj.mjOBJ_BODY, "palm")
        self.mocap = int(model.body_mocapid[named(model, obj.mjOBJ_BODY, "tcp_target")])
        self.object_qpos = int(model.jnt_qposadr[named(model, obj.mjOBJ_JOINT, "object")])
        self.palm_qpos = int(model.jnt_qposadr[named(model, obj.mjOBJ_JOINT, "palm")])
        self.finger_qpos = [
            int(model.jnt_qposadr[named(model, obj.mjOBJ_JOINT, name)])
            for name in ("finger_left", "finger_right")
        ]
        self.finger_dof = [
            int(model.jnt_dofadr[named(model, obj.mjOBJ_JOINT, name)])
            for name in ("finger_left", "finger_right")
        ]
        self.finger_geoms = {
            named(model, obj.mjOBJ_GEOM, name) for name in ("finger_left", "finger_right")
        }
        self.object_geoms = {
            g for g in range(model.ngeom) if int(model.geom_bodyid[g]) == self.object_body
        }

    def set_target(self, base_from_tcp: FloatArray) -> None:
        x, y, z, w = quat_from_matrix(base_from_tcp[:3, :3])
        self.data.mocap_pos[self.mocap] = base_from_tcp[:3, 3]
        self.data.mocap_quat[self.mocap] = (w, x, y, z)

    def object_pose(self) -> FloatArray:
        m = np.eye(4, dtype=np.float64)
        m[:3, :3] = np.asarray(self.data.xmat[self.object_body], dtype=np.float64).reshape(3, 3)
        m[:3, 3] = self.data.xpos[self.object_body]
        return m

    def object_com(self) -> FloatArray:
        return np.array(self.data.xipos[self.object_body], dtype=np.float64)

    def opening_m(self, stroke_m: float) -> float:
        q = self.data.qpos
        opening = float(stroke_m - q[self.finger_qpos[0]] - q[self.finger_qpos[1]])
        return min(max(opening, 0.0), stroke_m)  # joint limits are soft in MuJoCo

    def finger_speed(self) -> float:
        return float(max(abs(self.data.qvel[d]) for d in self.finger_dof))

    def fingers_touch_object(self) -> bool:
        for c in range(self.data.ncon):
            contact = self.data.contact[c]
            pair = {int(contact.geom1), int(contact.geom2)}
            if pair & self.finger_geoms and pair & self.object_geoms:
                return True
        return False


def execute_grasp(
    spec: ObjectSpec,
    *,
    base_from_object: FloatArray,
    base_from_tcp_safe: FloatArray,
    base_from_tcp_grasp: FloatArray,
    params: PhysicsParams,
    table_z_m: float = 0.0,
    collision_cache: Path | None = None,
) -> GraspExecution:
    """Simulate one grasp: open gripper at SAFE, descend to GRASP, close, lift, hold.

    Deterministic: the same arguments give the same result bit for bit.
    """
    base_from_object = _check_pose("base_from_object", base_from_object)
    safe = _check_pose("base_from_tcp_safe", base_from_tcp_safe)
    grasp = _check_pose("base_from_tcp_grasp", base_from_tcp_grasp)
    if not math.isfinite(table_z_m):
        msg = f"table_z_m must be finite, got {table_z_m}"
        raise ValueError(msg)
    scene = _Scene(build_model(spec, params, table_z_m=table_z_m, collision_cache=collision_cache))
    model, data = scene.model, scene.data
    stroke = params.gripper.stroke_m
    dt = params.timestep_s
    period_steps = max(1, round(1.0 / (params.trajectory_hz * dt)))

    x, y, z, w = quat_from_matrix(base_from_object[:3, :3])
    data.qpos[scene.object_qpos : scene.object_qpos + 3] = base_from_object[:3, 3]
    data.qpos[scene.object_qpos + 3 : scene.object_qpos + 7] = (w, x, y, z)
    x, y, z, w = quat_from_matrix(safe[:3, :3])
    data.qpos[scene.palm_qpos : scene.palm_qpos + 3] = safe[:3, 3]
    data.qpos[scene.palm_qpos + 3 : scene.palm_qpos + 7] = (w, x, y, z)
    scene.set_target(safe)
    data.ctrl[:] = -params.gripper_force_n  # hold the jaws open
    mujoco.mj_forward(model, data)

    trajectory: list[TrajectorySample] = []
    step = 0
    commanded = safe.copy()

    def advance(n: int) -> None:
        nonlocal step
        for _ in range(n):
            mujoco.mj_step(model, data)
            step += 1
            if step % period_steps == 0:
                trajectory.append(
                    TrajectorySample(
                        stamp_ns=round(data.time * 1e9),
                        base_from_tcp=commanded.copy(),
                        base_from_object=scene.object_pose(),
                        opening_m=scene.opening_m(stroke),
                    )
                )

    advance(round(params.settle_s / dt))
    com_before_approach = scene.object_com()

    # Approach SAFE -> GRASP, min-jerk in position, slerp in orientation.
    q_safe = np.asarray(quat_from_matrix(safe[:3, :3]))
    q_grasp = np.asarray(quat_from_matrix(grasp[:3, :3]))
    n_approach = max(1, round(params.approach_s / dt))
    for i in range(1, n_approach + 1):
        s = _min_jerk(i / n_approach)
        commanded = np.eye(4, dtype=np.float64)
        commanded[:3, :3] = matrix_from_quat(_slerp(q_safe, q_grasp, s))
        commanded[:3, 3] = safe[:3, 3] + s * (grasp[:3, 3] - safe[:3, 3])
        scene.set_target(commanded)
        advance(1)
    commanded = grasp.copy()
    scene.set_target(commanded)
    moved_at_approach = float(np.linalg.norm(scene.object_com() - com_before_approach))

    # Close until the jaws stall (or the time runs out).
    data.ctrl[:] = params.gripper_force_n
    slow_steps = 0
    n_close_max = max(1, round(params.close_max_s / dt))
    n_close_min = round(_MIN_CLOSE_S / dt)
    for i in range(n_close_max):
        advance(1)
        slow_steps = slow_steps + 1 if scene.finger_speed() < _STALL_SPEED_MPS else 0
        if i >= n_close_min and slow_steps >= _STALL_STEPS:
            break
    grasp_time_ns = round(data.time * 1e9)
    object_at_grasp = scene.object_pose()
    com_at_grasp = scene.object_com()
    opening_at_grasp = scene.opening_m(stroke)

    # Lift along world z with a min-jerk profile, then hold.
    lift = grasp.copy()
    lift[2, 3] += params.lift_height_m
    n_lift = max(1, round(params.lift_s / dt))
    for i in range(1, n_lift + 1):
        commanded = grasp.copy()
        commanded[2, 3] += params.lift_height_m * _min_jerk(i / n_lift)
        scene.set_target(commanded)
        advance(1)
    commanded = lift.copy()
    scene.set_target(commanded)
    advance(round(params.hold_s / dt))
    lift_time_ns = round(data.time * 1e9)
    object_at_lift = scene.object_pose()
    com_at_lift = scene.object_com()
    opening_at_lift = scene.opening_m(stroke)
    contact_lost = not scene.fingers_touch_object()

    if not np.all(np.isfinite(object_at_lift)):
        msg = f"{spec.object_id}: the simulation diverged (non-finite object pose)"
        raise ValueError(msg)

    tcp_from_object_grasp = invert(grasp) @ object_at_grasp
    tcp_from_object_lift = invert(lift) @ object_at_lift
    relative = tcp_from_object_lift[:3, :3] @ tcp_from_object_grasp[:3, :3].T
    pitch_deg = math.degrees(math.atan2(float(relative[0, 2]), float(relative[2, 2])))
    # The object point that sat at the TCP origin at grasp, seen from the TCP at lift.
    grasp_point_in_object = invert(tcp_from_object_grasp)[:3, 3]
    slip = tcp_from_object_lift[:3, :3] @ grasp_point_in_object + tcp_from_object_lift[:3, 3]
    rise = float(com_at_lift[2] - com_at_grasp[2])
    dropped = contact_lost or rise < 0.5 * params.lift_height_m

    return GraspExecution(
        base_from_object_at_grasp=object_at_grasp,
        base_from_object_at_lift=object_at_lift,
        base_from_tcp_at_grasp=grasp.copy(),
        base_from_tcp_at_lift=lift,
        object_in_tcp_at_grasp=tcp_from_object_grasp,
        object_in_tcp_at_lift=tcp_from_object_lift,
        opening_m_at_grasp=opening_at_grasp,
        opening_m_at_lift=opening_at_lift,
        pitch_in_hand_deg=pitch_deg,
        slip_m=float(np.linalg.norm(slip)),
        slip_in_tcp_m=np.asarray(slip, dtype=np.float64),
        object_rise_m=rise,
        dropped=bool(dropped),
        contact_lost=contact_lost,
        object_moved_at_approach_m=moved_at_approach,
        sim_time_ns_at_grasp=grasp_time_ns,
        sim_time_ns_at_lift=lift_time_ns,
        sim_time_ns_end=round(data.time * 1e9),
        trajectory=tuple(trajectory),
    )
