"""Durable file-system steps: fsync a file or directory, replace a file atomically, append."""

from __future__ import annotations

import os
from pathlib import Path


def fsync_dir(path: Path) -> None:
    """fsync a directory so renames in it survive a power loss (no-op where unsupported)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_text(path: Path, text: str) -> None:
    """Replace ``path`` with ``text``: write a temp file, fsync, rename over, fsync the dir."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8", newline="\n") as stream:
        stream.write(text)
        stream.flush()
        os.fsync(stream.fileno())
    tmp.replace(path)
    fsync_dir(path.parent)


def append_line_durably(path: Path, line: str) -> None:
    """Append one newline-terminated line and fsync; a crash can only tear the last line."""
    with open(path, "a", encoding="utf-8", newline="\n") as stream:
        stream.write(line.rstrip("\n") + "\n")
        stream.flush()
        os.fsync(stream.fileno())


def end_torn_line(path: Path) -> bool:
    """End a last line that a crash cut mid-append (no newline) with one; True if it did.

    Run before the first append of a resumed session, so the next line is one of its own
    instead of being joined to the torn bytes. Those bytes are kept, never cut away (a reader
    names that line as torn): nothing written is ever dropped silently.
    """
    try:
        fd = os.open(path, os.O_RDWR | os.O_APPEND | os.O_CLOEXEC)
    except FileNotFoundError:
        return False
    try:
        size = os.fstat(fd).st_size
        if size == 0 or os.pread(fd, 1, size - 1) == b"\n":
            return False
        os.write(fd, b"\n")
        os.fsync(fd)
        return True
    finally:
        os.close(fd)
