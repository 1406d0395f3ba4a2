"""Small immutable records shared by the sources (twin, ROS 2 bridge), recorder and analysis.

They are plain Python values; the recorder turns them into ROS 2 messages of
``comgrasp_msgs`` (see ``msgs/``) and the session reader turns messages back into them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]
QuatXYZW = tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class Pose:
    """A pose: position in metres and orientation as a unit quaternion (x, y, z, w)."""

    position: Vec3
    orientation_xyzw: QuatXYZW = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True, slots=True)
class Transform:
    """``parent_from_child``: maps points in ``child`` to ``parent`` (ROS TF convention)."""

    parent: str
    child: str
    translation: Vec3
    rotation_xyzw: QuatXYZW
    stamp_ns: int


@dataclass(frozen=True, slots=True)
class GraspCandidate:
    """One SAFE/GRASP pair in ``link_base`` with its validity (seed 4.1, 4.1.3)."""

    index: int
    safe: Pose
    grasp: Pose
    yaw_rad: float
    is_valid: bool
    invalid_reason: str = ""
    offset_m: float = 0.0
    cell_i: int = -1
    cell_j: int = -1
    nx: int = 0
    ny: int = 0


@dataclass(frozen=True, slots=True)
class ActionRecord:
    """The epsilon-greedy choice of one trial."""

    episode: int
    trial: int
    phase: str
    state_key: str
    action: int
    epsilon: float
    explored: bool
    q_values: tuple[float, ...] = field(default=())


@dataclass(frozen=True, slots=True)
class OutcomeRecord:
    """What one trial measured (stability metrics), earned (reward) and learned (Q)."""

    episode: int
    trial: int
    action: int
    delta_theta_deg: float
    delta_z_m: float
    theta_deg: float
    z_m: float
    n_lift: int
    valid: bool
    drop: bool
    stable: bool
    regime: str
    reward: float
    q_before: float
    q_after: float
    flag: str = ""
    grasp_axis_start: Vec3 = (float("nan"),) * 3
    grasp_axis_end: Vec3 = (float("nan"),) * 3
    lift_axis_start: Vec3 = (float("nan"),) * 3
    lift_axis_end: Vec3 = (float("nan"),) * 3


#: Outcome fields that are columns of the trials table (the axes are not).
OUTCOME_SUMMARY_FIELDS: tuple[str, ...] = (
    "delta_theta_deg",
    "delta_z_m",
    "theta_deg",
    "z_m",
    "n_lift",
    "valid",
    "drop",
    "stable",
    "regime",
    "flag",
    "reward",
    "q_before",
    "q_after",
)

#: Action fields that are columns of the trials table (``q_values`` is a list column).
ACTION_SUMMARY_FIELDS: tuple[str, ...] = ("state_key", "action", "epsilon", "explored")

#: The trials-table columns of the chosen candidate, each with the candidate field it holds.
CANDIDATE_COLUMNS: dict[str, str] = {
    "grasp_offset": "offset_m",
    "cell_i": "cell_i",
    "cell_j": "cell_j",
    "nx": "nx",
    "ny": "ny",
    "is_valid": "is_valid",
    "invalid_reason": "invalid_reason",
}
