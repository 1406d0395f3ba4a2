"""Decoded ROS 2 messages (rosbags or rclpy objects alike) -> comgrasp's records.

The inverse of the recorder's message building: the session reader and the ROS 2 bridge read
TF, poses, candidates, actions and outcomes through these functions.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np

from comgrasp.records import ActionRecord, GraspCandidate, OutcomeRecord, Pose, Transform

_NS_PER_S: Final = 1_000_000_000


def stamp_ns(header: Any) -> int:
    """Nanoseconds of a ``std_msgs/Header`` stamp."""
    return int(header.stamp.sec) * _NS_PER_S + int(header.stamp.nanosec)


def transforms_of(msg: Any) -> list[Transform]:
    """``Transform`` records of a ``tf2_msgs/msg/TFMessage``."""
    out = []
    for ts in msg.transforms:
        t, r = ts.transform.translation, ts.transform.rotation
        out.append(
            Transform(
                parent=str(ts.header.frame_id),
                child=str(ts.child_frame_id),
                translation=(float(t.x), float(t.y), float(t.z)),
                rotation_xyzw=(float(r.x), float(r.y), float(r.z), float(r.w)),
                stamp_ns=stamp_ns(ts.header),
            )
        )
    return out


def pose_of(msg: Any) -> Pose:
    """``Pose`` of a ``geometry_msgs/msg/Pose``."""
    p, q = msg.position, msg.orientation
    return Pose(
        (float(p.x), float(p.y), float(p.z)), (float(q.x), float(q.y), float(q.z), float(q.w))
    )


def candidates_of(msg: Any) -> list[GraspCandidate]:
    """``GraspCandidate`` records of a ``comgrasp_msgs/msg/GraspCandidateArray``."""
    return [
        GraspCandidate(
            index=int(c.index),
            safe=pose_of(c.safe),
            grasp=pose_of(c.grasp),
            yaw_rad=float(c.yaw_rad),
            is_valid=bool(c.is_valid),
            invalid_reason=str(c.invalid_reason),
            offset_m=float(c.offset_m),
            cell_i=int(c.cell_i),
            cell_j=int(c.cell_j),
            nx=int(c.nx),
            ny=int(c.ny),
        )
        for c in msg.candidates
    ]


def action_of(msg: Any) -> ActionRecord:
    """``ActionRecord`` of a ``comgrasp_msgs/msg/GraspAction``."""
    return ActionRecord(
        episode=int(msg.episode),
        trial=int(msg.trial),
        phase=str(msg.phase),
        state_key=str(msg.state_key),
        action=int(msg.action),
        epsilon=float(msg.epsilon),
        explored=bool(msg.explored),
        q_values=tuple(float(v) for v in np.asarray(msg.q_values, dtype=np.float64)),
    )


def _xyz(point: Any) -> tuple[float, float, float]:
    return (float(point.x), float(point.y), float(point.z))


def outcome_of(msg: Any) -> OutcomeRecord:
    """``OutcomeRecord`` of a ``comgrasp_msgs/msg/GraspOutcome``."""
    return OutcomeRecord(
        episode=int(msg.episode),
        trial=int(msg.trial),
        action=int(msg.action),
        delta_theta_deg=float(msg.delta_theta_deg),
        delta_z_m=float(msg.delta_z_m),
        theta_deg=float(msg.theta_deg),
        z_m=float(msg.z_m),
        n_lift=int(msg.n_lift),
        valid=bool(msg.valid),
        drop=bool(msg.drop),
        stable=bool(msg.stable),
        regime=str(msg.regime),
        reward=float(msg.reward),
        q_before=float(msg.q_before),
        q_after=float(msg.q_after),
        flag=str(msg.flag),
        grasp_axis_start=_xyz(msg.grasp_axis_start),
        grasp_axis_end=_xyz(msg.grasp_axis_end),
        lift_axis_start=_xyz(msg.lift_axis_start),
        lift_axis_end=_xyz(msg.lift_axis_end),
    )


__all__ = [
    "action_of",
    "candidates_of",
    "outcome_of",
    "pose_of",
    "stamp_ns",
    "transforms_of",
]
