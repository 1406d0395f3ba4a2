"""The Fast DDS shared-memory segments the recorder creates, and their removal after a crash.

Each Fast DDS participant maps a segment file in /dev/shm (``fastdds_<16 hex>``, with its
lock file ``..._el``, on which the live owner holds an ``flock``). A clean exit removes them;
a kill, a crash or a teardown given up (``os._exit``) leaves them, and /dev/shm is memory
(a 512 MiB segment per abnormal exit of a large-data publisher). The recorder notes the
segments its participant created in a ledger file (one per process) and removes them when it
ends; a ledger whose process is gone is swept at the next start, segment by segment, and
only where no process holds the segment's lock. Segments of other processes are never
touched (the lab's own nodes: docs/ros2-lab-guide.md, "Shared memory left behind").
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

#: Where Fast DDS keeps its segments on Linux.
SHM_DIR: Final = Path("/dev/shm")
#: A participant's own segment and lock (port segments are shared by every participant).
_SEGMENT: Final = re.compile(r"fastdds_[0-9a-f]{16}(_el)?")


def _ledgers_dir() -> Path:
    return Path(tempfile.gettempdir()) / "comgrasp-ros2-shm"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _lock_free(shm_dir: Path, segment: str) -> bool:
    """True when no process holds the segment's lock file (its owner has ended)."""
    lock = shm_dir / (segment.removesuffix("_el") + "_el")
    try:
        with lock.open("rb") as f:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            fcntl.flock(f, fcntl.LOCK_UN)
    except FileNotFoundError:
        return True
    except OSError:
        return False
    return True


def participant_segments(shm_dir: Path = SHM_DIR) -> set[str]:
    """Names of the per-participant Fast DDS segments (and locks) now in ``shm_dir``."""
    if not shm_dir.is_dir():
        return set()
    return {p.name for p in shm_dir.iterdir() if _SEGMENT.fullmatch(p.name)}


def _remove(shm_dir: Path, names: set[str]) -> tuple[int, int]:
    """Remove the segments of ``names`` whose lock is free: (files removed, bytes)."""
    files = size = 0
    for name in sorted(names):
        if not _lock_free(shm_dir, name):
            continue
        path = shm_dir / name
        with contextlib.suppress(OSError):
            nbytes = path.stat().st_size
            path.unlink()
            files += 1
            size += nbytes
    return files, size


@dataclass
class SegmentLedger:
    """The segments this process created, kept in a ledger file until they are removed."""

    shm_dir: Path = SHM_DIR
    ledgers: Path = field(default_factory=_ledgers_dir)
    before: set[str] = field(default_factory=set)
    mine: set[str] = field(default_factory=set)

    @property
    def path(self) -> Path:
        """This process's ledger file."""
        return self.ledgers / f"{os.getpid()}.json"

    def sweep(self, say: Callable[[str], None]) -> int:
        """Remove what recorders that did not exit cleanly left (their ledgers name it);
        returns the bytes freed. Then note the segments present before ours exist."""
        freed = 0
        for ledger in sorted(self.ledgers.glob("*.json")) if self.ledgers.is_dir() else []:
            try:
                entry = json.loads(ledger.read_text(encoding="utf-8"))
                pid, names = int(entry["pid"]), {str(n) for n in entry["segments"]}
            except (OSError, ValueError, KeyError, TypeError):
                continue  # not ours to judge: left as it is
            if pid == os.getpid() or _alive(pid):
                continue
            files, size = _remove(self.shm_dir, names & participant_segments(self.shm_dir))
            if files:
                say(
                    f"removed {files} Fast DDS shared-memory file(s) ({size / 2**20:.0f} MiB) "
                    f"left by an earlier recorder (pid {pid}) that did not exit cleanly"
                )
            freed += size
            with contextlib.suppress(OSError):
                ledger.unlink()
        self.before = participant_segments(self.shm_dir)
        return freed

    def claim(self) -> None:
        """Note the segments created since :meth:`sweep` as this process's (after the
        participant exists), in the ledger file."""
        self.mine = participant_segments(self.shm_dir) - self.before
        if not self.mine:
            return
        self.ledgers.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        text = json.dumps({"pid": os.getpid(), "segments": sorted(self.mine)})
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(self.path)

    def release(self) -> int:
        """After the participant is destroyed: remove what it left (a clean teardown left
        nothing) and the ledger; returns the files removed."""
        files, _ = _remove(self.shm_dir, self.mine & participant_segments(self.shm_dir))
        with contextlib.suppress(OSError):
            self.path.unlink()
        return files


__all__ = ["SHM_DIR", "SegmentLedger", "participant_segments"]
