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

A rosbag2 bag may store no definition at all (sqlite3 bags before rosbag2's schema 4). Its
messages were serialized with the definitions of the distribution that recorded them, which
differ between distributions for some types (``sensor_msgs/msg/Range`` gained ``variance``
in Iron). :func:`ros2_distributions` lists the distributions the installed rosbags knows and
:func:`misfit` says whether one definition reads a recorded message exactly: every byte
consumed, nothing read past the end, at most the zero padding CDR serializers add to reach a
multiple of four.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from functools import cache
from typing import Any, Final

from rosbags.interfaces import MessageDefinitionFormat
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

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


#: The CDR encapsulation headers rosbag2 payloads start with (plain CDR, big or little endian).
_CDR_HEADERS: Final = (b"\x00\x00", b"\x00\x01")


def ros2_distributions() -> tuple[Stores, ...]:
    """The ROS 2 distributions whose message definitions the installed rosbags carries, oldest
    first (its ``Stores`` order; ``LATEST`` is an alias of the newest and left out)."""
    return tuple(s for s in Stores if s.value.startswith("ros2_"))


def distribution_label(store: Stores) -> str:
    """``ROS 2 Humble`` for ``Stores.ROS2_HUMBLE``: how a note names a distribution."""
    return "ROS 2 " + store.value.removeprefix("ros2_").title()


@cache
def distribution_store(store: Stores) -> Typestore:
    """rosbags' typestore of one distribution, built once (read only: never registered into)."""
    return get_typestore(store)


def misfit(store: Typestore, typename: str, raw: bytes | memoryview) -> str | None:
    """Why ``store``'s definition of ``typename`` does not read the CDR message ``raw`` exactly
    (None when it does).

    rosbags' own check accepts up to three bytes left over whatever they hold; here a
    message fits only when the deserializer's end position is the payload's end, or the
    payload is padded with zeros from there to a multiple of four bytes.
    """
    data = memoryview(raw).cast("B")
    if len(data) < 4 or bytes(data[:2]) not in _CDR_HEADERS:
        return "not a CDR payload"
    msgdef = store.get_msgdef(typename)
    read = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
    try:
        _, end = read(data[4:], 0, msgdef.cls, store)
    except Exception as err:  # generated code raises struct, numpy and decoding errors
        text = " ".join(str(err).split())
        return f"does not deserialize ({text[:80] or type(err).__name__})"
    left = len(data) - 4 - int(end)
    if left < 0:
        return f"reads {-left} bytes past the end"
    padding = left < 4 and len(data) % 4 == 0 and not any(data[len(data) - left :])
    if left and not padding:
        return f"leaves {left} bytes unread"
    return None


def sample_misfit(store: Typestore, typename: str, sample: Sequence[bytes]) -> str | None:
    """The first message of ``sample`` that ``store``'s definition does not fit, and why."""
    for k, raw in enumerate(sample):
        why = misfit(store, typename, raw)
        if why is not None:
            return f"message {k + 1} of {len(sample)} {why}"
    return None


__all__ = [
    "DELIMITER",
    "DefinitionError",
    "definition_types",
    "distribution_label",
    "distribution_store",
    "has_parts",
    "interface_types",
    "misfit",
    "ros2_distributions",
    "sample_misfit",
]
