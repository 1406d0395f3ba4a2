"""YAML from files others may have written, parsed in bounded time and memory.

``yaml.safe_load`` expands aliases: a few hundred bytes of nested ``*a`` references (an
"alias bomb") build billions of nodes. The files comgrasp reads (rosbag2 ``metadata.yaml``,
topic maps, bridge configs) never need aliases, so a document holding one is refused after
one linear pass over its events, and oversized files are refused before parsing.
"""

from __future__ import annotations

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


def load_file(path: Path) -> Any:
    """The document in a YAML file, size and aliases checked first (OSError passes through)."""
    size = path.stat().st_size
    if size > MAX_YAML_BYTES:
        msg = f"YAML file of {size} bytes exceeds the {MAX_YAML_BYTES}-byte limit"
        raise UnsafeYamlError(msg)
    return loads(path.read_text(encoding="utf-8"))


__all__ = ["MAX_YAML_BYTES", "UnsafeYamlError", "load_file", "loads"]
