"""Decoded ROS 2 messages (rosbags or rclpy objects alike) -> comgrasp's records.

The inverse of the recorder's message building: the session reader, the ROS 2 bridge and the
bag importer read TF, poses, candidates, actions and outcomes through these functions.

By default a message must carry every field of our ``comgrasp_msgs`` type. The bag importer
also reads a lab's own action and outcome types and ROS 1 era TF, so it asks for more
(keyword options, off by default): ``partial`` fills a field the message lacks with NaN /
empty / False instead of failing; ``episode`` / ``trial`` / ``phase`` take the ids from the
bag's trial windows; ``fallback_ns`` stamps a message whose header stamp is missing or unset
with the bag's receive time; ``strip_slash`` drops ROS 1's leading ``/`` of frame ids.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import fields
from typing import Any, Final, get_type_hints

import numpy as np

from comgrasp.records import ActionRecord, GraspCandidate, OutcomeRecord, Pose, Transform

_NS_PER_S: Final = 1_000_000_000
_NAN3: Final = (math.nan, math.nan, math.nan)


def stamp_ns(header: Any, *, fallback: int | None = None) -> int:
    """Nanoseconds of a ``std_msgs/Header`` stamp.

    With ``fallback``, a missing header or stamp, or a stamp that is not positive (never set),
    gives ``fallback`` instead of an error; ``nsec`` (ROS 1's name) is read where ``nanosec``
    is absent.
    """
    if fallback is None:
        return int(header.stamp.sec) * _NS_PER_S + int(header.stamp.nanosec)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return fallback
    nanosec = getattr(stamp, "nanosec", getattr(stamp, "nsec", 0))
    ns = int(stamp.sec) * _NS_PER_S + int(nanosec)
    return ns if ns > 0 else fallback


def bare_frame(frame_id: str) -> str:
    """A frame id without the leading ``/`` that ROS 1 allowed and tf2 forbids."""
    return frame_id.lstrip("/")


def transforms_of(
    msg: Any, *, fallback_ns: int | None = None, strip_slash: bool = False
) -> list[Transform]:
    """``Transform`` records of a ``tf2_msgs/msg/TFMessage`` (or ROS 1 ``tf/tfMessage``).

    ``fallback_ns`` and ``strip_slash`` as in the module docstring (see :func:`stamp_ns`,
    :func:`bare_frame`).
    """
    frame: Callable[[str], str] = bare_frame if strip_slash else str
    out = []
    for ts in msg.transforms:
        t, r = ts.transform.translation, ts.transform.rotation
        out.append(
            Transform(
                parent=frame(str(ts.header.frame_id)),
                child=frame(str(ts.child_frame_id)),
                translation=(float(t.x), float(t.y), float(t.z)),
                rotation_xyzw=(float(r.x), float(r.y), float(r.z), float(r.w)),
                stamp_ns=stamp_ns(ts.header, fallback=fallback_ns),
            )
        )
    return out


def pose_of(msg: Any) -> Pose:
    """``Pose`` of a ``geometry_msgs/msg/Pose``."""
    p, q = msg.position, msg.orientation
    return Pose(
        (float(p.x), float(p.y), float(p.z)), (float(q.x), float(q.y), float(q.z), float(q.w))
    )


#: How a message field becomes a record field of each declared type: a ``comgrasp_msgs``
#: message holds the fields of its record (``comgrasp.records``) under the same names.
_RECORD_FIELD_OF_TYPE: Final[dict[Any, Callable[[Any], Any]]] = {
    int: int,
    float: float,
    bool: bool,
    str: str,
    Pose: pose_of,
}


def _field_readers(record_type: type) -> tuple[tuple[str, Callable[[Any], Any]], ...]:
    hints = get_type_hints(record_type)
    return tuple((f.name, _RECORD_FIELD_OF_TYPE[hints[f.name]]) for f in fields(record_type))


_CANDIDATE_FIELDS: Final = _field_readers(GraspCandidate)


def candidates_of(msg: Any) -> list[GraspCandidate]:
    """``GraspCandidate`` records of a ``comgrasp_msgs/msg/GraspCandidateArray``."""
    return [
        GraspCandidate(**{name: make(getattr(c, name)) for name, make in _CANDIDATE_FIELDS})
        for c in msg.candidates
    ]


Field = Callable[[str, Any], Any]


def _fields(msg: Any, partial: bool) -> Field:
    """``field(name, default)``: the message's field; its default only when ``partial``."""
    if partial:
        return lambda name, default: getattr(msg, name, default)
    return lambda name, _default: getattr(msg, name)


def action_of(
    msg: Any,
    *,
    episode: int | None = None,
    trial: int | None = None,
    phase: str | None = None,
    partial: bool = False,
) -> ActionRecord:
    """``ActionRecord`` of a ``comgrasp_msgs/msg/GraspAction`` (options: module docstring).

    ``action`` is required even when ``partial``: an action message without it says nothing.
    """
    f = _fields(msg, partial)
    return ActionRecord(
        episode=int(msg.episode) if episode is None else episode,
        trial=int(msg.trial) if trial is None else trial,
        phase=str(msg.phase) if phase is None else phase,
        state_key=str(f("state_key", "")),
        action=int(msg.action),
        epsilon=float(f("epsilon", math.nan)),
        explored=bool(f("explored", False)),
        q_values=tuple(float(v) for v in np.asarray(f("q_values", ()), dtype=np.float64)),
    )


def _xyz(point: Any) -> tuple[float, float, float]:
    if point is None:  # a partial message without this axis: not measured
        return _NAN3
    return (float(point.x), float(point.y), float(point.z))


def outcome_of(
    msg: Any, *, episode: int | None = None, trial: int | None = None, partial: bool = False
) -> OutcomeRecord:
    """``OutcomeRecord`` of a ``comgrasp_msgs/msg/GraspOutcome`` (options: module docstring).

    ``action`` is required even when ``partial``; there a missing ``n_lift`` reads 0 and a
    missing ``valid`` True (a lab's type that neither counts lift points nor validates).
    """
    f = _fields(msg, partial)
    nan = math.nan
    return OutcomeRecord(
        episode=int(msg.episode) if episode is None else episode,
        trial=int(msg.trial) if trial is None else trial,
        action=int(msg.action),
        delta_theta_deg=float(f("delta_theta_deg", nan)),
        delta_z_m=float(f("delta_z_m", nan)),
        theta_deg=float(f("theta_deg", nan)),
        z_m=float(f("z_m", nan)),
        n_lift=int(f("n_lift", 0)),
        valid=bool(f("valid", True)),
        drop=bool(f("drop", False)),
        stable=bool(f("stable", False)),
        regime=str(f("regime", "")),
        reward=float(f("reward", nan)),
        q_before=float(f("q_before", nan)),
        q_after=float(f("q_after", nan)),
        flag=str(f("flag", "")),
        grasp_axis_start=_xyz(f("grasp_axis_start", None)),
        grasp_axis_end=_xyz(f("grasp_axis_end", None)),
        lift_axis_start=_xyz(f("lift_axis_start", None)),
        lift_axis_end=_xyz(f("lift_axis_end", None)),
    )


__all__ = [
    "action_of",
    "bare_frame",
    "candidates_of",
    "outcome_of",
    "pose_of",
    "stamp_ns",
    "transforms_of",
]
