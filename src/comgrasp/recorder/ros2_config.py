"""The lab file of ``comgrasp record --ros2``: which topics to record, with which QoS, and how
trials are delimited (docs/ros2-lab-guide.md shows a complete example).

Parsing is pure (dict in, frozen dataclasses out), so it is tested without ROS 2.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import yaml

from comgrasp import wellknown as wk
from comgrasp.errors import RecorderError

Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile", "transient_local"]
Boundaries = Literal["events", "rule"]


@dataclass(frozen=True, slots=True)
class RoleSpec:
    """What a role is: the session topic it is recorded under, its type and its default QoS."""

    session_topic: str
    typename: str
    reliability: Reliability
    durability: Durability
    depth: int


_SENSOR: Final = ("best_effort", "volatile", 10)

#: Every role the bridge knows, with the session topic it lands on (comgrasp.wellknown).
#: Clouds: sensor-data QoS (best effort matches reliable and best-effort publishers);
#: /tf_static: transient local like tf2's static listener; the rest reliable, with queues deep
#: enough (1000) to ride out a stall of the recorder's process of several seconds.
ROLES: Final[Mapping[str, RoleSpec]] = {
    "tf": RoleSpec(wk.TOPIC_TF, wk.TYPE_TFMESSAGE, "reliable", "volatile", 1000),
    "tf_static": RoleSpec(
        wk.TOPIC_TF_STATIC, wk.TYPE_TFMESSAGE, "reliable", "transient_local", 100
    ),
    "cloud_grasp": RoleSpec(wk.TOPIC_CLOUD_GRASP, wk.TYPE_POINTCLOUD2, *_SENSOR),
    "cloud_lift": RoleSpec(wk.TOPIC_CLOUD_LIFT, wk.TYPE_POINTCLOUD2, *_SENSOR),
    "cloud_scene": RoleSpec(wk.TOPIC_CLOUD_SCENE, wk.TYPE_POINTCLOUD2, *_SENSOR),
    "object_pose": RoleSpec(wk.TOPIC_OBJECT_POSE, wk.TYPE_POSE_STAMPED, "reliable", "volatile", 10),
    "trial_event": RoleSpec(
        wk.TOPIC_TRIAL_EVENT, wk.TYPE_TRIAL_EVENT, "reliable", "volatile", 1000
    ),
    # perception's detection result as JSON text (no header: stamped with the source's clock)
    "detection": RoleSpec(wk.TOPIC_DETECTION, wk.TYPE_STRING, "reliable", "volatile", 10),
    "candidates": RoleSpec(
        wk.TOPIC_CANDIDATES, wk.TYPE_CANDIDATE_ARRAY, "reliable", "volatile", 10
    ),
    "action": RoleSpec(wk.TOPIC_ACTION, wk.TYPE_ACTION, "reliable", "volatile", 1000),
    "outcome": RoleSpec(wk.TOPIC_OUTCOME, wk.TYPE_OUTCOME, "reliable", "volatile", 1000),
}

CLOUD_ROLES: Final = frozenset({"cloud_grasp", "cloud_lift", "cloud_scene"})
#: Roles that belong inside a trial: held until the next trial opens when none is open.
IN_TRIAL_ROLES: Final = frozenset({"action", "outcome"})


@dataclass(frozen=True, slots=True)
class TopicSub:
    """One subscription: lab topic name, role, and the QoS the recorder requests."""

    role: str
    topic: str
    reliability: Reliability
    durability: Durability
    depth: int

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            msg = f"unknown role {self.role!r}; known: {', '.join(ROLES)}"
            raise ValueError(msg)
        if not self.topic.startswith("/"):
            msg = f"topic of {self.role} must be absolute (start with /), got {self.topic!r}"
            raise ValueError(msg)
        if self.reliability not in ("reliable", "best_effort"):
            msg = f"{self.role}: reliability must be reliable or best_effort"
            raise ValueError(msg)
        if self.durability not in ("volatile", "transient_local"):
            msg = f"{self.role}: durability must be volatile or transient_local"
            raise ValueError(msg)
        if self.depth < 1:
            msg = f"{self.role}: depth must be >= 1, got {self.depth}"
            raise ValueError(msg)

    @property
    def spec(self) -> RoleSpec:
        """The role's session topic and type."""
        return ROLES[self.role]


@dataclass(frozen=True, slots=True)
class TrialRule:
    """How trials are delimited.

    ``events``: the lab publishes ``comgrasp_msgs/msg/TrialEvent`` (episode_begin, trial_begin,
    grasp_closed, lift_done, trial_end, trial_aborted, episode_end). ``rule``: for stacks that
    publish none, a message on ``begin_on`` opens a trial (e.g. the in-hand cloud taken when
    the gripper closed) and one on ``end_on`` closes it (e.g. the outcome after the lift).
    """

    boundaries: Boundaries = "events"
    begin_on: str = "cloud_grasp"
    end_on: str = "outcome"
    #: After the closing message, keep collecting messages stamped before it until none came
    #: for this long (topics are not ordered against each other).
    settle_s: float = 0.5
    #: Every message is held this long after it arrives and handed on in stamp order, so the
    #: next trial's first message cannot overtake this trial's end on another topic.
    reorder_s: float = 0.5
    #: A trial with no message at all for this long is closed as aborted (lab node crashed).
    idle_timeout_s: float = 30.0
    #: Phase of rule-delimited trials (events carry their own).
    phase: str = wk.PHASE_TRAIN

    def __post_init__(self) -> None:
        if self.boundaries not in ("events", "rule"):
            msg = f"trials.boundaries must be events or rule, got {self.boundaries!r}"
            raise ValueError(msg)
        for name in ("begin_on", "end_on"):
            role = getattr(self, name)
            if role not in ROLES or role in ("trial_event", "tf_static"):
                msg = f"trials.{name} must be a message role (e.g. cloud_grasp), got {role!r}"
                raise ValueError(msg)
        if self.boundaries == "rule" and self.begin_on == self.end_on:
            msg = "trials.begin_on and trials.end_on must differ"
            raise ValueError(msg)
        if not self.settle_s >= 0:
            msg = f"trials.settle_s must be >= 0, got {self.settle_s}"
            raise ValueError(msg)
        if not self.reorder_s >= 0:
            msg = f"trials.reorder_s must be >= 0, got {self.reorder_s}"
            raise ValueError(msg)
        if not self.idle_timeout_s > 0:
            msg = f"trials.idle_timeout_s must be > 0, got {self.idle_timeout_s}"
            raise ValueError(msg)
        if self.phase not in (wk.PHASE_TRAIN, wk.PHASE_VALIDATE):
            msg = f"trials.phase must be train or validate, got {self.phase!r}"
            raise ValueError(msg)


@dataclass(frozen=True, slots=True)
class LabConfig:
    """Everything ``record --ros2`` needs besides the output directory."""

    topics: tuple[TopicSub, ...]
    trials: TrialRule = field(default_factory=TrialRule)
    session_config: Mapping[str, Any] = field(default_factory=dict)
    object_info: Mapping[str, Any] = field(default_factory=dict)
    calibration: Mapping[str, Any] = field(default_factory=dict)
    session_name: str | None = None
    compression: Literal["none", "lz4", "zstd"] = "zstd"
    node_name: str = "comgrasp_recorder"
    domain_id: int | None = None
    #: Use the Fast DDS large-data profile (shared memory for MB clouds) unless one is set.
    fastdds_large_data: bool = True

    def __post_init__(self) -> None:
        roles = [t.role for t in self.topics]
        if len(set(roles)) != len(roles):
            msg = f"a role is configured twice: {roles}"
            raise ValueError(msg)
        if not self.topics:
            msg = "no topic to record"
            raise ValueError(msg)
        if self.trials.boundaries == "events" and "trial_event" not in roles:
            msg = "trials.boundaries is events but the trial_event topic is disabled"
            raise ValueError(msg)
        if self.trials.boundaries == "rule":
            for name in ("begin_on", "end_on"):
                if getattr(self.trials, name) not in roles:
                    msg = f"trials.{name} is {getattr(self.trials, name)} but it is not recorded"
                    raise ValueError(msg)
        if self.compression not in ("none", "lz4", "zstd"):
            msg = f"compression must be none, lz4 or zstd, got {self.compression!r}"
            raise ValueError(msg)
        if self.domain_id is not None and not 0 <= self.domain_id <= 232:
            msg = f"ros.domain_id must be in 0..232, got {self.domain_id}"
            raise ValueError(msg)

    def role_of(self, topic: str) -> str:
        """The role subscribed on a lab topic (KeyError if none)."""
        for sub in self.topics:
            if sub.topic == topic:
                return sub.role
        raise KeyError(topic)


_TOP_KEYS: Final = frozenset({"session", "topics", "trials", "compression", "ros"})


def _mapping(value: Any, where: str) -> Mapping[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        msg = f"{where} must be a mapping, got {type(value).__name__}"
        raise ValueError(msg)
    return value


def _topic_sub(role: str, value: Any) -> TopicSub | None:
    spec = ROLES[role]
    if value is False:
        return None
    if value is None or value is True:
        value = {}
    if isinstance(value, str):
        value = {"topic": value}
    entry = _mapping(value, f"topics.{role}")
    unknown = set(entry) - {"topic", "reliability", "durability", "depth"}
    if unknown:
        msg = f"topics.{role}: unknown keys {sorted(unknown)}"
        raise ValueError(msg)
    return TopicSub(
        role=role,
        topic=str(entry.get("topic", spec.session_topic)),
        reliability=entry.get("reliability", spec.reliability),
        durability=entry.get("durability", spec.durability),
        depth=int(entry.get("depth", spec.depth)),
    )


def lab_config_from_dict(data: Mapping[str, Any]) -> LabConfig:
    """Build a :class:`LabConfig` from the parsed YAML; ValueError says which key is wrong.

    Roles left out of ``topics`` are recorded from their session topic name; a role set to
    ``false`` is not subscribed.
    """
    data = _mapping(data, "the lab file")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        msg = f"unknown top-level keys {sorted(unknown)}; known: {sorted(_TOP_KEYS)}"
        raise ValueError(msg)
    topics_in = _mapping(data.get("topics"), "topics")
    bad_roles = set(topics_in) - set(ROLES)
    if bad_roles:
        msg = f"topics: unknown roles {sorted(bad_roles)}; known: {', '.join(ROLES)}"
        raise ValueError(msg)
    subs = [_topic_sub(role, topics_in.get(role)) for role in ROLES]
    trials_in = dict(_mapping(data.get("trials"), "trials"))
    known_trial = set(TrialRule.__dataclass_fields__)
    if set(trials_in) - known_trial:
        msg = f"trials: unknown keys {sorted(set(trials_in) - known_trial)}"
        raise ValueError(msg)
    for key in ("settle_s", "reorder_s", "idle_timeout_s"):
        if key in trials_in:
            trials_in[key] = float(trials_in[key])
    session = _mapping(data.get("session"), "session")
    known_session = {"name", "config", "object", "calibration"}
    if set(session) - known_session:
        msg = f"session: unknown keys {sorted(set(session) - known_session)}"
        raise ValueError(msg)
    ros = _mapping(data.get("ros"), "ros")
    ros_keys = {"node_name", "domain_id", "fastdds_large_data"}
    if set(ros) - ros_keys:
        msg = f"ros: unknown keys {sorted(set(ros) - ros_keys)}"
        raise ValueError(msg)
    domain = ros.get("domain_id")
    name = session.get("name")
    return LabConfig(
        topics=tuple(s for s in subs if s is not None),
        trials=TrialRule(**trials_in),
        session_config=dict(_mapping(session.get("config"), "session.config")),
        object_info=dict(_mapping(session.get("object"), "session.object")),
        calibration=dict(_mapping(session.get("calibration"), "session.calibration")),
        session_name=None if name is None else str(name),
        compression=data.get("compression", "zstd"),
        node_name=str(ros.get("node_name", "comgrasp_recorder")),
        domain_id=None if domain is None else int(domain),
        fastdds_large_data=bool(ros.get("fastdds_large_data", True)),
    )


def load_lab_config(path: str | Path) -> LabConfig:
    """Read a lab file; RecorderError names the file and the reason."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as err:
        msg = f"{path}: cannot read the lab file: {err.strerror or err}"
        raise RecorderError(msg) from None
    except yaml.YAMLError as err:
        msg = f"{path}: not valid YAML: {err}"
        raise RecorderError(msg) from None
    try:
        return lab_config_from_dict(data if data is not None else {})
    except (ValueError, TypeError) as err:
        msg = f"{path}: {err}"
        raise RecorderError(msg) from None


__all__ = [
    "CLOUD_ROLES",
    "IN_TRIAL_ROLES",
    "ROLES",
    "LabConfig",
    "RoleSpec",
    "TopicSub",
    "TrialRule",
    "lab_config_from_dict",
    "load_lab_config",
]
