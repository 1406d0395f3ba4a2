"""The topic map of a bag import: which of the lab's topics play which part in a session.

A YAML file (every key optional)::

    grasp_cloud: /d415/grasp/points     # in-hand cloud right after closing
    lift_cloud: /d415/lift/points       # in-hand cloud at the lift pose
    in_hand_cloud: /d415/depth/points   # or one in-hand stream: first cloud of a trial = grasp,
                                        # last = lift
    scene_cloud: /d455/depth/points
    tf: /tf
    tf_static: /tf_static
    trial_events: /grasp/events         # TrialEvent-like (field ``event``) or std_msgs/String
    action: /grasp/action               # messages with GraspAction's fields
    outcome: /grasp/outcome             # messages with GraspOutcome's fields
    boundaries: trials.csv              # start_ns,end_ns,episode,trial[,phase,action,state_key]
    object_id: bar_a
    strategy: major-axis
    copy_unmapped: true                 # copy every other topic through (default true)
    exclude: [/rosout]                  # topics left out

Relative ``boundaries`` paths are relative to the map file. Without events and boundaries the
whole bag is one trial.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Final

import yaml

from comgrasp import safe_yaml
from comgrasp import wellknown as wk
from comgrasp.errors import ImportDataError

_TOPIC_KEYS: Final = (
    "grasp_cloud",
    "lift_cloud",
    "in_hand_cloud",
    "scene_cloud",
    "tf",
    "tf_static",
    "trial_events",
    "action",
    "outcome",
)


@dataclass(frozen=True)
class TopicMap:
    """Bag topic per session role (None: absent), trial boundaries and copy rules."""

    grasp_cloud: str | None = None
    lift_cloud: str | None = None
    in_hand_cloud: str | None = None
    scene_cloud: str | None = None
    tf: str | None = "/tf"
    tf_static: str | None = "/tf_static"
    trial_events: str | None = None
    action: str | None = None
    outcome: str | None = None
    boundaries: Path | None = None
    object_id: str | None = None
    strategy: str | None = None
    copy_unmapped: bool = True
    exclude: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        for key in _TOPIC_KEYS:
            topic = getattr(self, key)
            if topic is not None and (not isinstance(topic, str) or not topic.strip()):
                msg = f"{key} must be a topic name, got {topic!r}"
                raise ValueError(msg)
        if self.in_hand_cloud is not None and (self.grasp_cloud or self.lift_cloud):
            msg = "in_hand_cloud excludes grasp_cloud / lift_cloud"
            raise ValueError(msg)
        if self.strategy not in (None, wk.STRATEGY_MAJOR_AXIS, wk.STRATEGY_GRID):
            msg = f"strategy must be major-axis or grid, got {self.strategy!r}"
            raise ValueError(msg)
        if self.trial_events is not None and self.boundaries is not None:
            msg = "give trial_events or boundaries, not both"
            raise ValueError(msg)

    def role_of(self) -> dict[str, str]:
        """Bag topic -> role name, for the mapped topics."""
        out: dict[str, str] = {}
        for key in _TOPIC_KEYS:
            topic = getattr(self, key)
            if topic is not None:
                out[topic] = key
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (what the session config records under ``topic_map``)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Path):
                value = value.name
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out


def topic_map_from_mapping(data: Mapping[str, Any], *, base: Path | None = None) -> TopicMap:
    """Build a TopicMap from a parsed YAML mapping; unknown keys raise ValueError."""
    known = {f.name for f in fields(TopicMap)}
    unknown = sorted(set(data) - known)
    if unknown:
        msg = f"unknown key(s) {unknown}; known: {sorted(known)}"
        raise ValueError(msg)
    values = dict(data)
    if values.get("boundaries") is not None:
        p = Path(str(values["boundaries"]))
        values["boundaries"] = p if p.is_absolute() or base is None else base / p
    if "exclude" in values:
        excl = values["exclude"] or []
        if not isinstance(excl, list | tuple) or not all(isinstance(t, str) for t in excl):
            msg = f"exclude must be a list of topics, got {excl!r}"
            raise ValueError(msg)
        values["exclude"] = tuple(excl)
    if "copy_unmapped" in values and not isinstance(values["copy_unmapped"], bool):
        msg = f"copy_unmapped must be true or false, got {values['copy_unmapped']!r}"
        raise ValueError(msg)
    return TopicMap(**values)


def load_topic_map(path: str | Path) -> TopicMap:
    """Read a topic map YAML file; ImportDataError names the file and what is wrong."""
    p = Path(path)
    try:
        data = safe_yaml.load_file(p)
    except OSError as err:
        raise ImportDataError(f"cannot read: {err.strerror}", path=p) from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = None if mark is None else int(mark.line) + 1
        raise ImportDataError(f"not valid YAML: {err}", path=p, line=line) from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ImportDataError("a topic map must be a YAML mapping", path=p)
    try:
        return topic_map_from_mapping(data, base=p.parent)
    except (TypeError, ValueError) as err:
        raise ImportDataError(str(err), path=p) from None


__all__ = ["TopicMap", "load_topic_map", "topic_map_from_mapping"]
