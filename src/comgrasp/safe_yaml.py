"""YAML from files others may have written, parsed in bounded time and memory.

``yaml.safe_load`` expands aliases: a few hundred bytes of nested ``*a`` references (an
"alias bomb") build billions of nodes. The files comgrasp reads (rosbag2 ``metadata.yaml``,
topic maps, bridge configs) never need aliases, so a document holding one is refused after
one linear pass over its events, and oversized files are refused before parsing.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Final

import yaml

#: Largest YAML file read (a metadata.yaml of ~100k trial files stays well below).
MAX_YAML_BYTES: Final = 64 * 1024 * 1024

_LOADER: Final[Any] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when present


class UnsafeYamlError(yaml.YAMLError):
    """A YAML document refused before it is built (aliases, size)."""


def loads(text: str) -> Any:
    """The document in ``text``; UnsafeYamlError if it uses aliases (anchors alone are fine)."""
    for event in yaml.parse(text, Loader=_LOADER):
        if isinstance(event, yaml.AliasEvent):
            msg = "YAML aliases are not accepted (unbounded expansion)"
            raise UnsafeYamlError(msg)
    return yaml.load(text, Loader=_LOADER)  # a safe loader, aliases refused above


def load_file(path: Path, *, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """The document in a YAML file, size and aliases checked first (OSError passes through).

    No more than ``max_bytes`` are ever read, even from a file that grows meanwhile.
    """
    return loads(read_text(path, max_bytes=max_bytes))


def read_text(path: Path, *, max_bytes: int = MAX_YAML_BYTES) -> str:
    """A YAML file's text, refused (UnsafeYamlError naming the limit) past ``max_bytes``."""
    with path.open("rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        data = stream.read(size + 1) if size <= max_bytes else b""
        if len(data) > size:  # it grew meanwhile: read on, never past the limit
            data += stream.read(max_bytes + 1 - len(data))
    if size > max_bytes or len(data) > max_bytes:
        msg = f"YAML file of {max(size, len(data))} bytes exceeds the {max_bytes}-byte limit"
        raise UnsafeYamlError(msg)
    return data.decode("utf-8")


__all__ = ["MAX_YAML_BYTES", "UnsafeYamlError", "load_file", "loads", "read_text"]
