"""Message types from the definitions a bag embeds, services and actions included.

rosbags' ``get_types_from_msg`` reads one ``.msg`` text. Bags hold more than that: rosbag2
records service introspection topics (``pkg/srv/Name_Event``) and action topics whose
embedded definition is the ``.srv`` / ``.action`` text itself, parts separated by ``---``
lines, and rosbags files ``pkg/srv/Name`` under ``pkg/srv/msg/Name``, so that a bag's
``pkg/srv/Name_Event`` is never found under its own name. Here each part is
parsed as the message rosbag2 generates for it (``Name_Request`` / ``Name_Response``, or
``Name_Goal`` / ``Name_Result`` / ``Name_Feedback``) and a service event is assembled the way
``rosidl`` defines it: ``service_msgs/msg/ServiceEventInfo info``, ``Name_Request[<=1]
request``, ``Name_Response[<=1] response``.
"""

from __future__ import annotations

import re
from functools import cache
from typing import Any, Final

from rosbags.interfaces import MessageDefinitionFormat
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

#: rosbag2's delimiter between the definitions of a ros2msg / ros2idl schema.
DELIMITER: Final = "=" * 80
_SEPARATOR = re.compile(r"^\s*---\s*$", re.MULTILINE)
_INTERFACE = re.compile(r"^(?P<pkg>[A-Za-z]\w*)/(?P<kind>srv|action)/(?P<name>[A-Za-z]\w*?)$")
_PARTS: Final = {"srv": ("Request", "Response"), "action": ("Goal", "Result", "Feedback")}
_EVENT_INFO: Final = "service_msgs/msg/ServiceEventInfo"

Typesdict = dict[str, Any]


class DefinitionError(ValueError):
    """A definition that yields no type of the name it is recorded under."""


def _rename(tree: Any, names: dict[str, str]) -> Any:
    """``tree`` (a rosbags typesdict or part of one) with the type names in ``names`` replaced."""
    if isinstance(tree, str):
        return names.get(tree, tree)
    if isinstance(tree, dict):
        return {_rename(k, names): _rename(v, names) for k, v in tree.items()}
    if isinstance(tree, tuple):
        return tuple(_rename(x, names) for x in tree)
    if isinstance(tree, list):
        return [_rename(x, names) for x in tree]
    return tree


def _internal(name: str) -> str:
    """rosbags' spelling of a type name inside a typestore (``pkg/srv/X`` -> ``pkg/srv/msg/X``).

    Nested service types keep that spelling (rosbags writes them back as ``pkg/srv/X`` in a
    generated schema); only the recorded type itself is filed under the bag's own name.
    """
    parent, _, leaf = name.rpartition("/")
    return name if parent.endswith(("/msg", "/action")) else f"{parent}/msg/{leaf}"


def _split(text: str) -> tuple[str, str]:
    """The root definition and the dependency blocks after it (delimiter included)."""
    at = text.find(DELIMITER)
    return (text, "") if at < 0 else (text[:at], text[at:])


@cache
def _event_info_types() -> Typesdict:
    """``ServiceEventInfo`` and what it needs, for bags that do not embed it (a copy)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    return {k: store.fielddefs[k] for k in (_EVENT_INFO, "builtin_interfaces/msg/Time")}


def interface_types(msgtype: str, text: str) -> Typesdict:
    """Types of a ``.srv`` / ``.action`` text recorded as ``msgtype`` (one of its messages)."""
    m = _INTERFACE.match(msgtype)
    kind = m["kind"] if m else ""
    suffixes = (*_PARTS.get(kind, ()), *(("Event",) if kind == "srv" else ()))
    suffix = next((x for x in suffixes if m and m["name"].endswith("_" + x)), None)
    if m is None or suffix is None:
        msg = f"definition holds a '---' separator but {msgtype} is no service or action type"
        raise DefinitionError(msg)
    pkg, name = m["pkg"], m["name"][: -len(suffix) - 1]
    root, deps = _split(text)
    pieces = _SEPARATOR.split(root)
    if len(pieces) != len(_PARTS[kind]):
        msg = f"{kind} definition of {msgtype} has {len(pieces)} parts, not {len(_PARTS[kind])}"
        raise DefinitionError(msg)
    types: Typesdict = {}
    aliases: dict[str, str] = {}
    for part, body in zip(_PARTS[kind], pieces, strict=True):
        # parsed under the package's msg namespace: relative field types resolve as in ROS
        alias = f"{pkg}/msg/{name}_{part}"
        aliases[alias] = _internal(f"{pkg}/{kind}/{name}_{part}")
        types.update(get_types_from_msg(body.strip("\n") + "\n" + deps, alias))
    if msgtype.endswith("_Event"):
        alias = f"{pkg}/msg/{name}_Event"
        aliases[alias] = _internal(msgtype)
        event = (
            f"{_EVENT_INFO} info\n"
            f"{pkg}/msg/{name}_Request[<=1] request\n"
            f"{pkg}/msg/{name}_Response[<=1] response\n"
        )
        types.update(get_types_from_msg(event, alias))
        for key, value in _event_info_types().items():
            types.setdefault(key, value)
    renamed: Typesdict = _rename(types, aliases)
    renamed[msgtype] = renamed.pop(_internal(msgtype))
    return renamed


def has_parts(text: str) -> bool:
    """Whether a ros2msg text is a ``.srv`` / ``.action`` one (``---`` in its root definition)."""
    return _SEPARATOR.search(_split(text)[0]) is not None


def definition_types(msgtype: str, fmt: MessageDefinitionFormat, text: str) -> Typesdict:
    """The types a connection's embedded definition declares; DefinitionError if it yields none
    named ``msgtype`` (rosbags' own parse errors pass through)."""
    if fmt == MessageDefinitionFormat.IDL:
        types: Typesdict = {}
        sep = DELIMITER + "\n"
        if text.startswith(sep + "IDL: "):
            for block in text.split(sep)[1:]:
                types.update(get_types_from_idl(block.split("\n", 1)[1]))
        else:
            types.update(get_types_from_idl(text))
    elif has_parts(text):
        types = interface_types(msgtype, text)
    else:
        types = get_types_from_msg(text, msgtype)
        if (internal := _internal(msgtype)) != msgtype and internal in types:
            types[msgtype] = types.pop(internal)
    if msgtype not in types:
        msg = f"its definition declares {', '.join(sorted(types)) or 'no type'}, not {msgtype}"
        raise DefinitionError(msg)
    return types


__all__ = [
    "DELIMITER",
    "DefinitionError",
    "definition_types",
    "has_parts",
    "interface_types",
]
