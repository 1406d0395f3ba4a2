"""xArm6 kinematics: modified-DH forward kinematics, numeric IK and the TF tree of the cell.

UFactory publishes the xArm6 in modified D-H form (millimetres, radians); this module keeps
those numbers verbatim inside and speaks metres outside. The TCP of the xArm Gripper, the
in-hand D415 and the scene D455 complete the tree that the recorder writes on ``/tf_static``
and ``/tf``. Link frames ``link1`` .. ``link6`` are the modified-DH frames (they coincide with
UFactory's URDF frames except ``link2``, which DH turns by the joint-2 offset about its z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.array_checks import matrix4
from comgrasp.records import Transform
from comgrasp.transforms import invert, look_at, matrix_from_tq, rpy_matrix, tq_from_matrix

FloatArray = NDArray[np.float64]

#: Modified D-H rows (alpha_{i-1} rad, a_{i-1} mm, d_i mm, theta offset rad), UFactory's table.
DH_ROWS_MM: Final = (
    (0.0, 0.0, 267.0, 0.0),
    (-math.pi / 2.0, 0.0, 0.0, -1.3849179),
    (0.0, 289.48866, 0.0, 1.3849179),
    (-math.pi / 2.0, 77.5, 342.5, 0.0),
    (math.pi / 2.0, 0.0, 0.0, 0.0),
    (-math.pi / 2.0, 76.0, 97.0, 0.0),
)

#: Joint limits (rad), lower and upper, of joints 1..6 (UFactory's xArm6 specification).
JOINT_LIMITS_RAD: Final = np.array(
    [
        [-2.0 * math.pi, 2.0 * math.pi],
        [-2.059488, 2.094395],
        [-3.927231, 0.191986],
        [-2.0 * math.pi, 2.0 * math.pi],
        [-1.692969, math.pi],
        [-2.0 * math.pi, 2.0 * math.pi],
    ],
    dtype=np.float64,
)
JOINT_LIMITS_RAD.setflags(write=False)

#: Names of the six link frames, as in UFactory's URDF.
LINK_FRAMES: Final = ("link1", "link2", "link3", "link4", "link5", "link6")

#: link_eef -> link_tcp of the xArm Gripper: 172 mm along the flange z (UFactory's gripper TCP
#: offset, as used by their ROS description of the xArm Gripper).
TCP_OFFSET_M: Final = 0.172

#: Maximum reach of the xArm6 (UFactory specification: 700 mm), from link_base.
REACH_M: Final = 0.700

#: Table top height in link_base: the arm is mounted on the table.
TABLE_Z_M: Final = 0.0

#: In-hand D415 optical frame in link_tcp: on a bracket at the flange, 70 mm to the side of
#: the palm along the pads' width (TCP x), 190 mm behind the TCP, looking along the approach
#: direction (optical z = TCP z, x = TCP x, y = TCP y). The top face of a 28 mm bar grasped at
#: mid height lies about 0.18 m in front of it: inside the stability ROI (0.157 .. 0.27 m).
TCP_FROM_D415: Final = np.array(
    [
        [1.0, 0.0, 0.0, 0.070],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, -0.190],
        [0.0, 0.0, 0.0, 1.0],
    ],
    dtype=np.float64,
)
TCP_FROM_D415.setflags(write=False)

#: A repeatable home configuration (rad): TCP 0.37 m in front of the base, 0.20 m up, pointing down.
HOME_Q_RAD: Final = np.array([0.0, -0.35, -0.75, 0.0, 1.1, 0.0], dtype=np.float64)
HOME_Q_RAD.setflags(write=False)


def joint_limits() -> FloatArray:
    """Joint limits (6, 2) in rad: a copy the caller may change."""
    return np.array(JOINT_LIMITS_RAD, dtype=np.float64)


def _check_q(q: FloatArray | list[float] | tuple[float, ...]) -> FloatArray:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        msg = f"joint vector must be 6 finite angles (rad), got {arr!r}"
        raise ValueError(msg)
    return arr


def _dh_hop(alpha: float, a_m: float, d_m: float, theta: float) -> FloatArray:
    """Modified DH: Rx(alpha) Tx(a) Rz(theta) Tz(d)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    ct, st = math.cos(theta), math.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a_m],
            [st * ca, ct * ca, -sa, -sa * d_m],
            [st * sa, ct * sa, ca, ca * d_m],
            [0.0, 0.0, 0.0, 1.0],
        ],
        dtype=np.float64,
    )


def link_hops(q: FloatArray | list[float] | tuple[float, ...]) -> list[FloatArray]:
    """The six ``link{i-1}_from_link{i}`` transforms (metres) of joint angles ``q`` (rad)."""
    qv = _check_q(q)
    return [
        _dh_hop(alpha, a_mm / 1000.0, d_mm / 1000.0, float(qv[i]) + offset)
        for i, (alpha, a_mm, d_mm, offset) in enumerate(DH_ROWS_MM)
    ]


def fk(q: FloatArray | list[float] | tuple[float, ...]) -> list[FloatArray]:
    """``link_base_from_link1`` .. ``link_base_from_link6`` (4 x 4, metres) at ``q`` (rad)."""
    frames: list[FloatArray] = []
    current = np.eye(4, dtype=np.float64)
    for hop in link_hops(q):
        current = current @ hop
        frames.append(current)
    return frames


def base_from_eef(q: FloatArray | list[float] | tuple[float, ...]) -> FloatArray:
    """``link_base_from_link_eef``: the flange (link_eef coincides with link6)."""
    return fk(q)[-1]


def eef_from_tcp() -> FloatArray:
    """``link_eef_from_link_tcp`` of the xArm Gripper (pure translation along the flange z)."""
    m = np.eye(4, dtype=np.float64)
    m[2, 3] = TCP_OFFSET_M
    return m


def base_from_tcp(q: FloatArray | list[float] | tuple[float, ...]) -> FloatArray:
    """``link_base_from_link_tcp`` at ``q`` (rad)."""
    return base_from_eef(q) @ eef_from_tcp()


def tcp_from_d415() -> FloatArray:
    """``link_tcp_from_d415_color_optical_frame`` (a copy)."""
    return np.array(TCP_FROM_D415, dtype=np.float64)


#: Scene D455 optical frame in world: 0.75 m in front of the base at 0.60 m, looking back and
#: down at the placement area (about 0.68 m away: beyond the D455's 0.52 m min-Z at 1280x720).
WORLD_FROM_D455: Final = look_at(np.array([0.75, 0.0, 0.60]), np.array([0.40, 0.0, 0.02]))
WORLD_FROM_D455.setflags(write=False)


def world_from_d455() -> FloatArray:
    """``world_from_d455_color_optical_frame`` (a copy)."""
    return np.array(WORLD_FROM_D455, dtype=np.float64)


def default_placement(
    *, x_m: float = 0.40, y_m: float = 0.0, yaw_rad: float = 0.0, table_z_m: float = TABLE_Z_M
) -> FloatArray:
    """``link_base_from_object`` of an object lying on the table in front of the base."""
    for name, value in (("x_m", x_m), ("y_m", y_m), ("yaw_rad", yaw_rad), ("table_z_m", table_z_m)):
        if not math.isfinite(value):
            msg = f"placement {name} must be finite, got {value}"
            raise ValueError(msg)
    m = np.eye(4, dtype=np.float64)
    m[:3, :3] = rpy_matrix(0.0, 0.0, yaw_rad)
    m[:3, 3] = (x_m, y_m, table_z_m)
    return m


# Inverse kinematics -----------------------------------------------------------------------


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`ik`: joint angles (rad) and how well they reach the target."""

    q: FloatArray  # (6,)
    success: bool
    position_error_m: float
    rotation_error_rad: float
    reason: str = ""  # empty on success


@dataclass(frozen=True)
class IKParams:
    """Settings of the damped-least-squares IK (deterministic: fixed seeds, no RNG)."""

    max_iterations: int = 150
    damping: float = 0.02
    position_tolerance_m: float = 1e-4
    rotation_tolerance_rad: float = 1e-3
    max_step_rad: float = 0.3

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            msg = f"max_iterations must be >= 1, got {self.max_iterations}"
            raise ValueError(msg)
        for name in ("damping", "position_tolerance_m", "rotation_tolerance_rad", "max_step_rad"):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                msg = f"{name} must be positive, got {value}"
                raise ValueError(msg)


#: Extra start configurations tried after the caller's seed (elbow-up, pointing down).
_EXTRA_SEEDS: Final = (
    (0.0, -0.35, -0.75, 0.0, 1.1, 0.0),
    (0.0, 0.2, -1.2, 0.0, 1.0, 0.0),
    (0.0, -0.6, -0.3, 0.0, 0.9, 0.0),
    (0.0, 0.5, -1.6, 0.0, 1.1, 0.0),
)


def _rotation_error(rotation_target: FloatArray, rotation: FloatArray) -> FloatArray:
    """Rotation vector (base axes) taking ``rotation`` to ``rotation_target``."""
    r = rotation_target @ rotation.T
    cos_angle = max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0))
    angle = math.acos(cos_angle)
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]], dtype=np.float64)
    if angle < 1e-9:
        return 0.5 * axis
    if math.pi - angle < 1e-6:
        # near pi: axis from the symmetric part
        sym = (r + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(sym)))
        v = sym[:, k] / math.sqrt(max(sym[k, k], 1e-12))
        return angle * v / float(np.linalg.norm(v))
    return angle * axis / (2.0 * math.sin(angle))


def _jacobian(frames: list[FloatArray], p_tcp: FloatArray) -> FloatArray:
    """Geometric Jacobian (6 x 6) of the TCP: linear rows then angular rows, base axes."""
    z = np.array([f[:3, 2] for f in frames]).T  # (3, 6) joint axes
    r = p_tcp[:, None] - np.array([f[:3, 3] for f in frames]).T  # (3, 6) lever arms
    jac = np.empty((6, 6), dtype=np.float64)
    # z x r, written out: numpy's cross is slow on 3-vectors
    jac[0] = z[1] * r[2] - z[2] * r[1]
    jac[1] = z[2] * r[0] - z[0] * r[2]
    jac[2] = z[0] * r[1] - z[1] * r[0]
    jac[3:] = z
    return jac


def _solve_from(
    target: FloatArray, q0: FloatArray, limits: FloatArray, params: IKParams
) -> tuple[FloatArray, float, float]:
    q = np.clip(q0, limits[:, 0], limits[:, 1])
    tcp = eef_from_tcp()
    p_err = math.inf
    r_err = math.inf
    for _ in range(params.max_iterations):
        frames = fk(q)
        pose = frames[-1] @ tcp
        e_p = target[:3, 3] - pose[:3, 3]
        e_r = _rotation_error(target[:3, :3], pose[:3, :3])
        p_err = float(np.linalg.norm(e_p))
        r_err = float(np.linalg.norm(e_r))
        if p_err <= params.position_tolerance_m and r_err <= params.rotation_tolerance_rad:
            break
        jac = _jacobian(frames, pose[:3, 3])
        err = np.concatenate([e_p, e_r])
        lam2 = params.damping**2
        dq = jac.T @ np.linalg.solve(jac @ jac.T + lam2 * np.eye(6), err)
        step = float(np.max(np.abs(dq)))
        if step > params.max_step_rad:
            dq *= params.max_step_rad / step
        q = np.clip(q + dq, limits[:, 0], limits[:, 1])
    return q, p_err, r_err


def ik(
    base_from_tcp_target: FloatArray,
    q_seed: FloatArray | list[float] | tuple[float, ...] | None = None,
    *,
    params: IKParams | None = None,
    limits: FloatArray | None = None,
) -> IKResult:
    """Joint angles (rad, within limits) placing link_tcp at ``base_from_tcp_target``.

    Damped least squares from ``q_seed`` (default: the home pose), then from a few fixed
    start configurations; the first solution within tolerance wins, so the answer is
    deterministic and stays on the seed's branch where it can.
    """
    target = matrix4(base_from_tcp_target, "IK target")
    p = params if params is not None else IKParams()
    lim = joint_limits() if limits is None else np.asarray(limits, dtype=np.float64)
    if lim.shape != (6, 2) or np.any(lim[:, 0] > lim[:, 1]):
        msg = f"joint limits must be (6, 2) with lower <= upper, got {lim!r}"
        raise ValueError(msg)
    seeds = [HOME_Q_RAD if q_seed is None else _check_q(q_seed)]
    # joint 1 pointing at the target keeps the extra seeds on the front branch
    yaw = math.atan2(float(target[1, 3]), float(target[0, 3]))
    seeds += [np.array(s, dtype=np.float64) + np.array([yaw, 0, 0, 0, 0, 0]) for s in _EXTRA_SEEDS]
    best: tuple[FloatArray, float, float] | None = None
    for seed in seeds:
        q, p_err, r_err = _solve_from(target, seed, lim, p)
        if p_err <= p.position_tolerance_m and r_err <= p.rotation_tolerance_rad:
            return IKResult(q=q, success=True, position_error_m=p_err, rotation_error_rad=r_err)
        if best is None or p_err + 0.1 * r_err < best[1] + 0.1 * best[2]:
            best = (q, p_err, r_err)
    assert best is not None
    q, p_err, r_err = best
    return IKResult(
        q=q,
        success=False,
        position_error_m=p_err,
        rotation_error_rad=r_err,
        reason=(
            f"no solution within joint limits from {len(seeds)} seeds "
            f"(best: {p_err * 1000.0:.1f} mm, {math.degrees(r_err):.2f} deg)"
        ),
    )


# TF tree ------------------------------------------------------------------------------------


def _transform(parent: str, child: str, matrix: FloatArray, stamp_ns: int) -> Transform:
    t, qt = tq_from_matrix(matrix)
    return Transform(parent=parent, child=child, translation=t, rotation_xyzw=qt, stamp_ns=stamp_ns)


def tf_tree(
    q: FloatArray | list[float] | tuple[float, ...],
    stamp_ns: int,
    *,
    world_from_base: FloatArray | None = None,
) -> tuple[list[Transform], list[Transform]]:
    """Static and dynamic transforms of the cell at joint angles ``q`` (rad).

    Static: world -> link_base, link6 -> link_eef, link_eef -> link_tcp, link_tcp -> D415
    optical (one hop), world -> D455 optical. Dynamic: link_base -> link1 -> ... -> link6.
    """
    if stamp_ns < 0:
        msg = f"stamp_ns must be >= 0, got {stamp_ns}"
        raise ValueError(msg)
    wfb = (
        np.eye(4)
        if world_from_base is None
        else matrix4(world_from_base, "world_from_base", finite=False)
    )
    static = [
        _transform(wk.FRAME_WORLD, wk.FRAME_BASE, wfb, stamp_ns),
        _transform(LINK_FRAMES[-1], wk.FRAME_EEF, np.eye(4), stamp_ns),
        _transform(wk.FRAME_EEF, wk.FRAME_TCP, eef_from_tcp(), stamp_ns),
        _transform(wk.FRAME_TCP, wk.FRAME_IN_HAND_OPTICAL, tcp_from_d415(), stamp_ns),
        _transform(wk.FRAME_WORLD, wk.FRAME_SCENE_OPTICAL, world_from_d455(), stamp_ns),
    ]
    parents = (wk.FRAME_BASE, *LINK_FRAMES[:-1])
    dynamic = [
        _transform(parent, child, hop, stamp_ns)
        for parent, child, hop in zip(parents, LINK_FRAMES, link_hops(q), strict=True)
    ]
    return static, dynamic


def compose_chain(transforms: list[Transform], target: str, source: str) -> FloatArray:
    """``target_from_source`` from a list of transforms (tests and tools; tree, no cycles)."""
    parent_of = {t.child: t for t in transforms}

    def to_root(frame: str) -> list[str]:
        path = [frame]
        while path[-1] in parent_of:
            path.append(parent_of[path[-1]].parent)
        return path

    up_s, up_t = to_root(source), to_root(target)
    common = next((f for f in up_s if f in up_t), None)
    if common is None:
        msg = f"frames {target!r} and {source!r} are not connected"
        raise ValueError(msg)

    def root_from(frame: str) -> FloatArray:
        m = np.eye(4, dtype=np.float64)
        while frame != common:
            t = parent_of[frame]
            m = matrix_from_tq(t.translation, t.rotation_xyzw) @ m
            frame = t.parent
        return m

    return invert(root_from(target)) @ root_from(source)


__all__ = [
    "DH_ROWS_MM",
    "HOME_Q_RAD",
    "JOINT_LIMITS_RAD",
    "LINK_FRAMES",
    "REACH_M",
    "TABLE_Z_M",
    "TCP_OFFSET_M",
    "IKParams",
    "IKResult",
    "base_from_eef",
    "base_from_tcp",
    "compose_chain",
    "default_placement",
    "eef_from_tcp",
    "fk",
    "ik",
    "joint_limits",
    "link_hops",
    "look_at",
    "tcp_from_d415",
    "tf_tree",
    "world_from_d455",
]
