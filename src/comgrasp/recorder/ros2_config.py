"""The lab file of ``comgrasp record --ros2``: which topics to record, with which QoS, and how
trials are delimited (docs/ros2-lab-guide.md shows a complete example).

Parsing is pure (dict in, frozen dataclasses out), so it is tested without ROS 2.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal

import yaml

from comgrasp import wellknown as wk
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.errors import RecorderError, ReplayError

Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile", "transient_local"]
Boundaries = Literal["events", "rule"]
Assign = Literal["auto", "id", "stamp"]
Compression = Literal["none", "lz4", "zstd"]

#: Compression of ``record --ros2`` unless the lab file names one: ``none`` keeps up with
#: two D415 cameras on two cores (zstd does not keep up with one: bench/ros2_load.py), and
#: float clouds compress by only 10-30 % anyway.
DEFAULT_COMPRESSION: Final[Compression] = "none"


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
#: Roles whose messages carry the lab's (episode, trial) ids.
KEYED_ROLES: Final = frozenset({"action", "outcome", "trial_event"})
#: Parts a trial the lab ended must have (when their role is recorded) to count as complete.
REQUIRED_PARTS: Final = ("action", "outcome")
#: The trial protocol: only these count as activity for ``trials.idle_timeout_s`` (/tf and
#: other streams go on when the grasp executor has died).
PROTOCOL_ROLES: Final = frozenset({"trial_event", "action", "outcome", "candidates", *CLOUD_ROLES})
#: Small messages the trial structure depends on: never dropped for ``max_cache_mb``.
ESSENTIAL_ROLES: Final = frozenset(
    {"trial_event", "action", "outcome", "candidates", "object_pose", "detection", "tf_static"}
)


@dataclass(frozen=True, slots=True)
class TopicSub:
    """One subscription: lab topic name, role, and the QoS the recorder requests."""

    role: str
    topic: str
    reliability: Reliability
    durability: Durability
    depth: int

    #: Type of an extra topic (``topics_extra``); roles take theirs from :data:`ROLES`.
    typename: str = ""

    def __post_init__(self) -> None:
        if self.role not in ROLES and not self.role.startswith(EXTRA_ROLE_PREFIX):
            msg = f"unknown role {self.role!r}; known: {', '.join(ROLES)}"
            raise ValueError(msg)
        if self.role.startswith(EXTRA_ROLE_PREFIX) and not self.typename:
            msg = f"extra topic {self.topic}: its type is needed"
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
        """The role's session topic and type (an extra topic keeps its name)."""
        if self.role in ROLES:
            return ROLES[self.role]
        return RoleSpec(self.topic, self.typename, self.reliability, self.durability, self.depth)

    @property
    def extra(self) -> bool:
        """True for a topic recorded beside the fixed roles (``topics_extra``)."""
        return self.role.startswith(EXTRA_ROLE_PREFIX)

    def describe(self) -> str:
        """``reliable transient_local depth 100``: the QoS asked for, as subscribe lines say."""
        return f"{self.reliability} {self.durability} depth {self.depth}"


#: Role name of an extra topic: this prefix and the topic name.
EXTRA_ROLE_PREFIX: Final = "extra:"


@dataclass(frozen=True, slots=True)
class ExtraTopics:
    """Topics recorded beside the fixed roles (``/joint_states``, ``camera_info``, a second
    camera, ``/rosout``): by exact name or by regular expression, like ``ros2 bag record
    --topics`` / ``--regex``. Their messages are written as received into the trial open
    when they arrive (between trials: into the next one)."""

    names: tuple[str, ...] = ()
    regex: str = ""
    #: Types by topic for names that are not yet published at start-up.
    types: Mapping[str, str] = field(default_factory=dict)
    reliability: Reliability = "best_effort"
    durability: Durability = "volatile"
    depth: int = 100

    def __post_init__(self) -> None:
        for name in self.names:
            if not name.startswith("/"):
                msg = f"topics_extra: topic names must be absolute, got {name!r}"
                raise ValueError(msg)
        if self.regex:
            try:
                re.compile(self.regex)
            except re.error as err:
                msg = f"topics_extra.regex: {err}"
                raise ValueError(msg) from None
        if self.depth < 1:
            msg = f"topics_extra.depth must be >= 1, got {self.depth}"
            raise ValueError(msg)

    def wants(self, topic: str) -> bool:
        """True when ``topic`` is named or matches the pattern."""
        return topic in self.names or bool(self.regex and re.fullmatch(self.regex, topic))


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
    #: A trial without any trial-protocol message (events, action, outcome, candidates,
    #: clouds) for this long is closed as aborted: a lab node died mid-trial (/tf goes on).
    idle_timeout_s: float = 30.0
    #: Phase of rule-delimited trials (events carry their own).
    phase: str = wk.PHASE_TRAIN
    #: How actions, outcomes and milestone events find their trial: ``id`` by the
    #: (episode, trial) they carry, ``stamp`` by their header stamp, ``auto`` by id where the
    #: lab's ids match its trial events (and stay unique), by stamp otherwise.
    assign: Assign = "auto"
    #: A trial the lab ended without its action or outcome stays open this long after the
    #: end for them (a learning node publishing its outcome after the executor's trial_end);
    #: then it is recorded as ``incomplete``.
    outcome_grace_s: float = 2.0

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
        if self.assign not in ("auto", "id", "stamp"):
            msg = f"trials.assign must be auto, id or stamp, got {self.assign!r}"
            raise ValueError(msg)
        if not self.outcome_grace_s >= 0:
            msg = f"trials.outcome_grace_s must be >= 0, got {self.outcome_grace_s}"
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
    compression: Compression = DEFAULT_COMPRESSION
    node_name: str = "comgrasp_recorder"
    domain_id: int | None = None
    #: Use the Fast DDS large-data profile (shared memory for MB clouds) unless one is set.
    fastdds_large_data: bool = True
    #: Received messages not yet handed to the session writer (rosbag2's max_cache_size):
    #: beyond this, clouds, /tf and extra topics are dropped and counted, never silently.
    max_cache_mb: float = 512.0
    #: The open trial's ``.partial`` file is flushed at least this often, so that a kill of
    #: the recorder loses at most this much (plus ``trials.reorder_s``) of the trial.
    flush_interval_s: float = 0.5
    #: At start-up, wait up to this long for the publishers of every topic (QoS adapted to
    #: what they offer, mismatches named) before subscribing.
    discovery_s: float = 2.0
    extra_topics: ExtraTopics = field(default_factory=ExtraTopics)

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
        if self.compression not in wk.COMPRESSIONS:
            msg = f"compression must be none, lz4 or zstd, got {self.compression!r}"
            raise ValueError(msg)
        if not self.max_cache_mb > 0:
            msg = f"max_cache_mb must be > 0, got {self.max_cache_mb}"
            raise ValueError(msg)
        if not self.flush_interval_s > 0:
            msg = f"flush_interval_s must be > 0, got {self.flush_interval_s}"
            raise ValueError(msg)
        if not self.discovery_s >= 0:
            msg = f"ros.discovery_s must be >= 0, got {self.discovery_s}"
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


_TOP_KEYS: Final = frozenset(
    {
        "session",
        "topics",
        "topics_extra",
        "qos_overrides",
        "trials",
        "compression",
        "max_cache_mb",
        "flush_interval_s",
        "ros",
    }
)
_QOS_KEYS: Final = frozenset({"reliability", "durability", "depth", "history"})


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


def _extra_topics(value: Any) -> ExtraTopics:
    if value is None:
        return ExtraTopics()
    if isinstance(value, list | tuple):
        value = {"names": list(value)}
    entry = _mapping(value, "topics_extra")
    known = {"names", "regex", "types", "reliability", "durability", "depth"}
    if set(entry) - known:
        msg = f"topics_extra: unknown keys {sorted(set(entry) - known)}; known: {sorted(known)}"
        raise ValueError(msg)
    names = entry.get("names") or []
    if not isinstance(names, list | tuple):
        msg = "topics_extra.names must be a list of topic names"
        raise ValueError(msg)
    return ExtraTopics(
        names=tuple(str(n) for n in names),
        regex=str(entry.get("regex") or ""),
        types={
            str(k): str(v) for k, v in _mapping(entry.get("types"), "topics_extra.types").items()
        },
        reliability=entry.get("reliability", "best_effort"),
        durability=entry.get("durability", "volatile"),
        depth=int(entry.get("depth", 100)),
    )


def _yaml_file(path: Path, what: str) -> Any:
    """The document of a YAML file; a one-line ValueError naming the file and ``what`` it is."""
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as err:
        msg = f"{path}: cannot read the {what}: {err.strerror or err}"
        raise ValueError(msg) from None
    except yaml.YAMLError as err:
        msg = f"{path}: the {what} is not valid YAML: {err}"
        raise ValueError(msg) from None


def read_qos_overrides(path: Path) -> dict[str, dict[str, Any]]:
    """A QoS override file as ``ros2 bag record --qos-profile-overrides-path`` takes it:
    ``{topic or role: {reliability, durability, depth, history}}``; ValueError names it."""
    data = _yaml_file(path, "qos_overrides file")
    out: dict[str, dict[str, Any]] = {}
    for key, value in _mapping(data, f"qos_overrides ({path})").items():
        entry = dict(_mapping(value, f"qos_overrides {key}"))
        if set(entry) - _QOS_KEYS:
            msg = f"qos_overrides {key}: unknown keys {sorted(set(entry) - _QOS_KEYS)}"
            raise ValueError(msg)
        if entry.pop("history", "keep_last") != "keep_last":
            msg = f"qos_overrides {key}: only history keep_last is supported"
            raise ValueError(msg)
        out[str(key)] = entry
    return out


def _apply_overrides(
    subs: list[TopicSub | None], overrides: Mapping[str, Mapping[str, Any]]
) -> list[TopicSub | None]:
    by_name = {s.topic: s for s in subs if s is not None} | {
        s.role: s for s in subs if s is not None
    }
    unknown = sorted(set(overrides) - set(by_name))
    if unknown:
        msg = f"qos_overrides: no recorded role or topic {unknown}"
        raise ValueError(msg)
    out: list[TopicSub | None] = []
    for sub in subs:
        if sub is None:
            out.append(None)
            continue
        entry = {**overrides.get(sub.topic, {}), **overrides.get(sub.role, {})}
        out.append(
            TopicSub(
                role=sub.role,
                topic=sub.topic,
                reliability=entry.get("reliability", sub.reliability),
                durability=entry.get("durability", sub.durability),
                depth=int(entry.get("depth", sub.depth)),
            )
        )
    return out


def catalog_object(obj: Mapping[str, Any], catalog: Any, base_dir: Path | None) -> dict[str, Any]:
    """``session.object: {entry: NAME, filled: [...]}``: the object record of a catalogue entry
    (the same ``comgrasp.object`` a twin session has, with ``catalog_entry``); other keys of
    ``obj`` are kept. ``catalog`` is ``session.catalog`` (relative to the lab file), else
    ``$COMGRASP_OBJECTS``, else the built-ins."""
    # the catalogue brings trimesh (about 1.5 s to import): only when a mesh is looked up
    from comgrasp.catalog import object_record, open_catalog
    from comgrasp.catalog.describe import describe  # (as above)

    folder = None if catalog is None else Path(str(catalog))
    if folder is not None and not folder.is_absolute() and base_dir is not None:
        folder = base_dir / folder
    cat = open_catalog(folder)
    filled = obj.get("filled")
    if filled is not None and not isinstance(filled, list):
        msg = "session.object.filled must be a list of slot names"
        raise ValueError(msg)
    spec = cat.spec(str(obj["entry"]), None if filled is None else [str(f) for f in filled])
    info = describe(spec)
    info["catalog_entry"] = object_record(spec, cat)
    info.update({k: v for k, v in obj.items() if k not in ("entry", "filled")})
    return info


def lab_config_from_dict(data: Mapping[str, Any], *, base_dir: Path | None = None) -> LabConfig:
    """Build a :class:`LabConfig` from the parsed YAML; ValueError says which key is wrong.

    Roles left out of ``topics`` are recorded from their session topic name; a role set to
    ``false`` is not subscribed. ``qos_overrides`` (a file, relative to ``base_dir``) sets
    the QoS of roles or topics.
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
    if data.get("qos_overrides"):
        path = Path(str(data["qos_overrides"]))
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        subs = _apply_overrides(subs, read_qos_overrides(path))
    trials_in = dict(_mapping(data.get("trials"), "trials"))
    known_trial = set(TrialRule.__dataclass_fields__)
    if set(trials_in) - known_trial:
        msg = f"trials: unknown keys {sorted(set(trials_in) - known_trial)}"
        raise ValueError(msg)
    for key in ("settle_s", "reorder_s", "idle_timeout_s", "outcome_grace_s"):
        if key in trials_in:
            trials_in[key] = float(trials_in[key])
    session = _mapping(data.get("session"), "session")
    known_session = {"name", "config", "object", "calibration", "catalog"}
    if set(session) - known_session:
        msg = f"session: unknown keys {sorted(set(session) - known_session)}"
        raise ValueError(msg)
    ros = _mapping(data.get("ros"), "ros")
    ros_keys = {"node_name", "domain_id", "fastdds_large_data", "discovery_s"}
    if set(ros) - ros_keys:
        msg = f"ros: unknown keys {sorted(set(ros) - ros_keys)}"
        raise ValueError(msg)
    domain = ros.get("domain_id")
    name = session.get("name")
    object_info = dict(_mapping(session.get("object"), "session.object"))
    session_config = dict(_mapping(session.get("config"), "session.config"))
    if "entry" in object_info:  # the object by catalogue entry, as a twin session has it
        object_info = catalog_object(object_info, session.get("catalog"), base_dir)
        session_config.setdefault("object_id", object_info["object_id"])
    session_config = _config_record(session_config)
    return LabConfig(
        topics=tuple(s for s in subs if s is not None),
        trials=TrialRule(**trials_in),
        session_config=session_config,
        object_info=object_info,
        calibration=dict(_mapping(session.get("calibration"), "session.calibration")),
        session_name=None if name is None else str(name),
        compression=data.get("compression", DEFAULT_COMPRESSION),
        node_name=str(ros.get("node_name", "comgrasp_recorder")),
        domain_id=None if domain is None else int(domain),
        fastdds_large_data=bool(ros.get("fastdds_large_data", True)),
        max_cache_mb=float(data.get("max_cache_mb", 512.0)),
        flush_interval_s=float(data.get("flush_interval_s", 0.5)),
        discovery_s=float(ros.get("discovery_s", 2.0)),
        extra_topics=_extra_topics(data.get("topics_extra")),
    )


def _config_record(given: Mapping[str, Any]) -> dict[str, Any]:
    """The lab file's ``session.config`` as the session records it: through the one config
    writer, its constants checked now (an unknown or wrong one is refused before recording)
    and every constant written, the seed's where the file names none."""
    constants = {"seed", "stability", "reward", "qlearning"}
    try:
        config = SessionConfig.from_mapping(
            {k: v for k, v in given.items() if k in constants}, source="session.config"
        )
    except ReplayError as err:
        raise ValueError(str(err)) from None
    about = {k: v for k, v in given.items() if k not in {*constants, "source", "software_version"}}
    return config.record(str(given.get("source", "ros2")), about=about)


def load_lab_config(path: str | Path) -> LabConfig:
    """Read a lab file; RecorderError names the file and the reason."""
    path = Path(path)
    try:
        data = _yaml_file(path, "lab file")
    except ValueError as err:
        raise RecorderError(str(err)) from None
    try:
        return lab_config_from_dict(data if data is not None else {}, base_dir=path.parent)
    except (ValueError, TypeError) as err:
        msg = f"{path}: {err}"
        raise RecorderError(msg) from None


__all__ = [
    "CLOUD_ROLES",
    "DEFAULT_COMPRESSION",
    "ESSENTIAL_ROLES",
    "EXTRA_ROLE_PREFIX",
    "IN_TRIAL_ROLES",
    "KEYED_ROLES",
    "PROTOCOL_ROLES",
    "REQUIRED_PARTS",
    "ROLES",
    "ExtraTopics",
    "LabConfig",
    "RoleSpec",
    "TopicSub",
    "TrialRule",
    "lab_config_from_dict",
    "load_lab_config",
    "read_qos_overrides",
]
