"""Rigid transforms as 4 x 4 matrices, and their conversion from/to ROS translation + quaternion.

Every path that turns a recorded TF into a matrix (the twin online, the TF buffer offline)
goes through :func:`matrix_from_tq`, so online and replayed metrics see the same bits.
Names follow ``parent_from_child``: ``p_parent = parent_from_child @ p_child``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from comgrasp import numerics
from comgrasp.array_checks import matrix4

FloatArray = NDArray[np.float64]


def matrix_from_quat(quat_xyzw: Sequence[float] | FloatArray) -> FloatArray:
    """3 x 3 rotation matrix of a quaternion (x, y, z, w); normalises it first."""
    q = np.asarray(quat_xyzw, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        msg = f"quaternion must be 4 finite numbers, got {q!r}"
        raise ValueError(msg)
    norm = numerics.norm(q)
    if norm < 1e-12:
        msg = "quaternion has zero norm"
        raise ValueError(msg)
    x, y, z, w = q / norm
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)],
        ],
        dtype=np.float64,
    )


def quat_from_matrix(rotation: FloatArray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) with w >= 0 of a 3 x 3 rotation matrix."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3):
        msg = f"rotation must be 3 x 3, got shape {r.shape}"
        raise ValueError(msg)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0.0:
        s = 2.0 * np.sqrt(trace + 1.0)
        w, x, y, z = (
            0.25 * s,
            (r[2, 1] - r[1, 2]) / s,
            (r[0, 2] - r[2, 0]) / s,
            (r[1, 0] - r[0, 1]) / s,
        )
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        w, x, y, z = (
            (r[2, 1] - r[1, 2]) / s,
            0.25 * s,
            (r[0, 1] + r[1, 0]) / s,
            (r[0, 2] + r[2, 0]) / s,
        )
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        w, x, y, z = (
            (r[0, 2] - r[2, 0]) / s,
            (r[0, 1] + r[1, 0]) / s,
            0.25 * s,
            (r[1, 2] + r[2, 1]) / s,
        )
    else:
        s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        w, x, y, z = (
            (r[1, 0] - r[0, 1]) / s,
            (r[0, 2] + r[2, 0]) / s,
            (r[1, 2] + r[2, 1]) / s,
            0.25 * s,
        )
    q = np.array([x, y, z, w], dtype=np.float64)
    q /= numerics.norm(q)
    if q[3] < 0.0:
        q = -q
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def matrix_from_tq(
    translation: Sequence[float] | FloatArray, quat_xyzw: Sequence[float] | FloatArray
) -> FloatArray:
    """4 x 4 homogeneous matrix from a translation (m) and a quaternion (x, y, z, w)."""
    t = np.asarray(translation, dtype=np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        msg = f"translation must be 3 finite numbers, got {t!r}"
        raise ValueError(msg)
    m = np.eye(4, dtype=np.float64)
    m[:3, :3] = matrix_from_quat(quat_xyzw)
    m[:3, 3] = t
    return m


def tq_from_matrix(
    matrix: FloatArray,
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """Translation and quaternion (x, y, z, w) of a 4 x 4 rigid transform."""
    m = matrix4(matrix, "transform", noun="matrix", finite=False)
    t = (float(m[0, 3]), float(m[1, 3]), float(m[2, 3]))
    return t, quat_from_matrix(m[:3, :3])


def invert(matrix: FloatArray) -> FloatArray:
    """Inverse of a rigid 4 x 4 transform (transpose rotation, rotate and negate translation)."""
    m = np.asarray(matrix, dtype=np.float64)
    inv = np.eye(4, dtype=np.float64)
    rt = m[:3, :3].T
    inv[:3, :3] = rt
    inv[:3, 3] = -numerics.matvec(rt, m[:3, 3])
    return inv


def rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Rotation of fixed-axis roll, pitch, yaw (R = Rz(yaw) Ry(pitch) Rx(roll)), as tf2's setRPY."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ],
        dtype=np.float64,
    )


def apply(matrix: FloatArray, points: FloatArray) -> FloatArray:
    """Apply a 4 x 4 transform to points of shape (..., 3)."""
    m = np.asarray(matrix, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ m[:3, :3].T + m[:3, 3]


def look_at(
    eye_m: Sequence[float] | FloatArray,
    target_m: Sequence[float] | FloatArray,
    up: Sequence[float] | FloatArray | None = None,
) -> FloatArray:
    """``parent_from_optical`` of a camera at ``eye_m`` aimed at ``target_m``.

    Optical frame: z forward, x right, y down (image rows grow along -up; up defaults to +z).
    """
    eye = np.asarray(eye_m, dtype=np.float64)
    forward = np.asarray(target_m, dtype=np.float64) - eye
    up_v = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    norm = float(np.linalg.norm(forward))
    if norm < 1e-9:
        msg = "look_at needs distinct eye and target points"
        raise ValueError(msg)
    z_axis = forward / norm
    x_axis = np.cross(z_axis, up_v)
    if float(np.linalg.norm(x_axis)) < 1e-9:
        msg = "look_at: viewing direction is parallel to up; pass another up vector"
        raise ValueError(msg)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    m = np.eye(4, dtype=np.float64)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x_axis, y_axis, z_axis, eye
    return m
