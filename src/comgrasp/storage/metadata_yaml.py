"""The rosbag2 ``metadata.yaml`` of a session: what it lists and how it is written and read.

Written as rosbag2 bag information version 6 (per-file info and ``custom_data``), which
``ros2 bag info`` (Humble and later) and rosbags read. Only finished trial files are listed.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import yaml

from comgrasp import safe_yaml
from comgrasp import wellknown as wk
from comgrasp.errors import RecorderError
from comgrasp.storage.fingerprint import FINGERPRINT_PARTS
from comgrasp.storage.layout import METADATA_FILE

#: rosbag2 bag information version written.
ROSBAG2_VERSION = 6
#: Largest metadata.yaml read: a listed trial file takes some 300 bytes, so this lists over
#: 25,000 (a YAML parse takes many times a file's size in memory, so none larger is parsed).
MAX_METADATA_BYTES: Final = 8 * 1024 * 1024

#: Keys of custom_data: what ``ros2 bag info`` users see, and what resume and doctor check.
CUSTOM_FORMAT_VERSION = "comgrasp.format_version"
CUSTOM_SOFTWARE_VERSION = "comgrasp.software_version"
CUSTOM_SESSION = "comgrasp.session"
CUSTOM_FINGERPRINT = "comgrasp.fingerprint"

#: Offered QoS of latched topics (keep last 1, reliable, transient local), rosbag2 v4-v8 text.
LATCHED_QOS = yaml.safe_dump(
    [
        {
            "history": 1,
            "depth": 1,
            "reliability": 1,
            "durability": 1,
            "deadline": {"sec": 0, "nsec": 0},
            "lifespan": {"sec": 0, "nsec": 0},
            "liveliness": 1,
            "liveliness_lease_duration": {"sec": 0, "nsec": 0},
            "avoid_ros_namespace_conventions": False,
        }
    ],
    default_flow_style=False,
    sort_keys=True,
).strip()


def custom_data(
    *,
    format_version: Any,
    software_version: Any,
    session: Any,
    fingerprint: Any,
    digests: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The comgrasp entries of custom_data: format, software, session name, fingerprint and,
    given the digests (:func:`~comgrasp.storage.fingerprint.fingerprint_parts`), each part's."""
    data = {
        CUSTOM_FORMAT_VERSION: format_version,
        CUSTOM_SOFTWARE_VERSION: software_version,
        CUSTOM_SESSION: session,
        CUSTOM_FINGERPRINT: fingerprint,
    }
    if digests is not None:
        for part in FINGERPRINT_PARTS:
            data[f"{CUSTOM_FINGERPRINT}.{part}"] = digests[part]
    return data


def offered_qos(topic: str, latched: bool) -> str:
    """QoS text of a topic: transient local for /tf_static and latched topics, else none."""
    return LATCHED_QOS if latched or topic == wk.TOPIC_TF_STATIC else ""


@dataclass(slots=True)
class TopicInfo:
    """One topic of the session: its type, QoS text and message count."""

    name: str
    typename: str
    qos: str
    message_count: int = 0


@dataclass(frozen=True, slots=True)
class FileInfo:
    """One finished trial file as listed in metadata.yaml."""

    path: str
    starting_time_ns: int
    duration_ns: int
    message_count: int

    def __post_init__(self) -> None:
        if self.duration_ns < 0 or self.message_count < 0:
            msg = f"{self.path}: negative duration or message count"
            raise ValueError(msg)


def listing_of_scan(
    name: str, scan: Any, *, default_qos: bool = False
) -> tuple[FileInfo, dict[str, tuple[str, str, int]]]:
    """The metadata.yaml entry of a scanned trial file (``storage.mcap_scan.ScanResult``):
    its span and count, and per topic (type, offered QoS, messages), as the writer lists it.

    A channel without offered QoS is listed with none, or with :func:`offered_qos`'s default
    for an unlatched topic when ``default_qos`` (doctor's recovered copies).
    """
    counts: dict[str, tuple[str, str, int]] = {}
    for cid, n_channel in scan.channel_counts.items():  # in order of first appearance
        channel = scan.channels[cid]
        schema = scan.schemas.get(channel.schema_id)
        fallback = offered_qos(channel.topic, False) if default_qos else ""
        qos = channel.metadata.get("offered_qos_profiles", fallback)
        typename, _, n = counts.get(channel.topic, (schema.name if schema else "", qos, 0))
        counts[channel.topic] = (typename, qos, n + n_channel)
    span = scan.time_range_ns()
    start, last = span if span is not None else (0, 0)
    return FileInfo(name, start, last - start, scan.message_total), counts


@dataclass(slots=True)
class SessionIndex:
    """The contents of metadata.yaml, updated after each finished trial."""

    files: list[FileInfo] = field(default_factory=list)
    topics: dict[str, TopicInfo] = field(default_factory=dict)
    custom_data: dict[str, str] = field(default_factory=dict)

    def add_file(self, info: FileInfo, topic_counts: Mapping[str, tuple[str, str, int]]) -> None:
        """Add a finished file and its per-topic (type, qos, count)."""
        self.files.append(info)
        for topic, (typename, qos, count) in topic_counts.items():
            entry = self.topics.get(topic)
            if entry is None:
                entry = self.topics[topic] = TopicInfo(topic, typename, qos)
            entry.message_count += count

    def render(self) -> str:
        """YAML text, deterministic for the same contents."""
        if self.files:
            start = min(f.starting_time_ns for f in self.files)
            end = max(f.starting_time_ns + f.duration_ns for f in self.files)
        else:
            start, end = 0, 0
        info: dict[str, Any] = {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": end - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f.message_count for f in self.files),
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.typename,
                        "serialization_format": wk.MESSAGE_ENCODING,
                        "offered_qos_profiles": t.qos,
                    },
                    "message_count": t.message_count,
                }
                for t in self.topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.path for f in self.files],
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                    "duration": {"nanoseconds": f.duration_ns},
                    "message_count": f.message_count,
                }
                for f in self.files
            ],
            "custom_data": dict(sorted(self.custom_data.items())),
        }
        text: str = yaml.safe_dump(
            {"rosbag2_bagfile_information": info},
            default_flow_style=False,
            sort_keys=False,
            allow_unicode=True,
            width=1000,
        )
        return text


_FILE_LIST = re.compile(r"^( *)relative_file_paths:[ \t]*\n((?:\1- [^\n]*\n)*)", re.MULTILINE)
_EMPTY_FILE_LIST = re.compile(r"^ *relative_file_paths:[ \t]*\[\][ \t]*$", re.MULTILINE)
_PLAIN_NAME = re.compile(r"^[A-Za-z0-9_.\-/]+$")


def _fast_file_list(text: str) -> list[str] | None:
    """``relative_file_paths`` of a block-style metadata.yaml without a YAML parse, or None.

    metadata.yaml grows with every trial; a full YAML parse would dominate listing.
    """
    if "rosbag2_bagfile_information:" not in text:
        return None
    # the key's lines, found by str.find: a regex search would try every offset of the text
    starts = []
    at = text.find("relative_file_paths:")
    while at >= 0:
        line = text.rfind("\n", 0, at) + 1
        if not text[line:at].strip(" "):
            starts.append(line)
        at = text.find("relative_file_paths:", at + 1)
    if any(_EMPTY_FILE_LIST.match(text, line) for line in starts):
        return []
    match = next((m for m in (_FILE_LIST.match(text, line) for line in starts) if m), None)
    if match is None:
        return None
    names = [line.strip()[2:].strip() for line in match.group(2).splitlines()]
    if not names or not all(_PLAIN_NAME.match(n) for n in names):
        return None
    return names


def load_metadata(path: Path) -> Any:
    """A metadata.yaml parsed, no larger than :data:`MAX_METADATA_BYTES` (else
    ``safe_yaml.UnsafeYamlError`` naming the limit; OSError passes through)."""
    return safe_yaml.load_file(path, max_bytes=MAX_METADATA_BYTES)


def listed_files(directory: Path) -> tuple[list[str] | None, list[str]]:
    """Files a session's metadata.yaml lists (None without one) and problems reading it."""
    meta = directory / METADATA_FILE
    if not meta.is_file():
        return None, [f"{directory}: no {METADATA_FILE}"]
    try:
        text = safe_yaml.read_text(meta, max_bytes=MAX_METADATA_BYTES)
    except OSError as err:
        return None, [f"{meta}: unreadable ({err.strerror}); trial files found by name"]
    except UnicodeDecodeError as err:  # one flipped high bit: a problem, never a crash
        return None, [
            f"{meta}: unreadable (not UTF-8 at byte {err.start}); trial files found by name"
        ]
    except safe_yaml.UnsafeYamlError as err:
        return None, [f"{meta}: unreadable ({err}); trial files found by name"]
    fast = _fast_file_list(text)
    if fast is not None:
        return fast, []
    try:
        doc = safe_yaml.loads(text)
        info = doc["rosbag2_bagfile_information"]
        if not isinstance(info, dict):  # cut after its top key, or not a mapping at all
            msg = "rosbag2_bagfile_information is not a mapping"
            raise TypeError(msg)
        return [str(p) for p in info.get("relative_file_paths") or []], []
    except (OSError, yaml.YAMLError, KeyError, TypeError) as err:
        return None, [f"{meta}: unreadable ({type(err).__name__}); trial files found by name"]


def read_index(path: Path) -> SessionIndex:
    """Parse a session's metadata.yaml (for resume); RecorderError naming the file if bad."""
    try:
        doc = load_metadata(path)
        info = doc["rosbag2_bagfile_information"]
        index = SessionIndex(
            custom_data={str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
        )
        for f in info.get("files") or []:
            index.files.append(
                FileInfo(
                    path=str(f["path"]),
                    starting_time_ns=int(f["starting_time"]["nanoseconds_since_epoch"]),
                    duration_ns=int(f["duration"]["nanoseconds"]),
                    message_count=int(f["message_count"]),
                )
            )
        for t in info.get("topics_with_message_count") or []:
            meta = t["topic_metadata"]
            index.topics[str(meta["name"])] = TopicInfo(
                name=str(meta["name"]),
                typename=str(meta["type"]),
                qos=str(meta.get("offered_qos_profiles") or ""),
                message_count=int(t["message_count"]),
            )
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        msg = f"{path}: cannot read session metadata: {err}"
        raise RecorderError(msg) from None
    return index
