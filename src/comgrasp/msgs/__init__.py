"""ROS 2 message definitions of comgrasp and a rosbags typestore that knows them.

The ``.msg`` files beside this module are the single source of truth: the session files
embed their text as ``ros2msg`` schemas and ``ros/comgrasp_msgs`` is generated from them.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import TYPE_CHECKING

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

PACKAGE = "comgrasp_msgs"

#: The ROS 2 distribution whose standard definitions the typestore carries (the session
#: format's, docs/session-format.md).
DISTRIBUTION = Stores.ROS2_HUMBLE

#: Our message names, in dependency order.
MESSAGE_NAMES: tuple[str, ...] = (
    "TrialEvent",
    "GraspCandidate",
    "GraspCandidateArray",
    "GraspAction",
    "GraspOutcome",
)


def msg_text(name: str) -> str:
    """Return the ``.msg`` text of one of our messages, e.g. ``msg_text("GraspOutcome")``."""
    if name not in MESSAGE_NAMES:
        msg = f"unknown comgrasp message {name!r}; known: {', '.join(MESSAGE_NAMES)}"
        raise ValueError(msg)
    return resources.files(__package__).joinpath(f"{name}.msg").read_text(encoding="utf-8")


@cache
def typestore() -> Typestore:
    """A ROS 2 Humble typestore with the comgrasp types registered (cached, do not mutate)."""
    store = get_typestore(DISTRIBUTION)
    types = {}
    for name in MESSAGE_NAMES:
        types.update(get_types_from_msg(msg_text(name), f"{PACKAGE}/msg/{name}"))
    store.register(types)
    return store


def schema_text(typename: str) -> str:
    """The ``ros2msg`` schema text of a type with its dependencies, as rosbag2 embeds it."""
    text, _ = typestore().generate_msgdef(typename, ros_version=2)
    return text


__all__ = ["DISTRIBUTION", "MESSAGE_NAMES", "PACKAGE", "msg_text", "schema_text", "typestore"]
