"""The session directory layout: every name a session directory holds, and how it is listed.

A session is a rosbag2-style directory (docs/session-format.md): ``metadata.yaml``, one
``trial_NNNNNN.mcap`` per finished trial, the ``trials.jsonl`` listing index, the ownership
mark ``.comgrasp-owner.json``, the unfinished ``trial_NNNNNN.mcap.partial`` after a crash
(renamed ``.partial.orphan`` on resume), and, while a writer holds it (or after a crash), the
``.comgrasp.lock`` file. The recorder, the reader, ``doctor`` and the ownership check all take
these names from here.

Only regular files count as trial files: a trial-named symbolic link may point into another
session, so the listing refuses it (:func:`scan_trial_files`) and every reader reports it.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Final

from comgrasp.owner_mark import MARK_FILE

#: The rosbag2 bag information file.
METADATA_FILE: Final = "metadata.yaml"
#: Listing index beside metadata.yaml: one JSON line per finished trial file (file, size, the
#: ``comgrasp.trial`` record), appended after the file is durable; readers verify the size.
TRIAL_INDEX_FILE: Final = "trials.jsonl"
#: The mark that says comgrasp wrote the session (:mod:`comgrasp.owner_mark`).
OWNER_FILE: Final = MARK_FILE
#: The writers' lock file: whoever writes into the session holds ``flock`` on it (one writer
#: per session, :mod:`~comgrasp.storage.session_lock`); it names the holder's pid.
LOCK_FILE: Final = ".comgrasp.lock"
#: The report ``doctor --recover`` writes into the recovered session.
REPORT_FILE: Final = "doctor_report.json"
#: Suffix of a trial file still being written (or cut by a crash).
PARTIAL_SUFFIX: Final = ".partial"
#: Suffix added to a crashed trial's ``.partial`` file when a session is resumed.
ORPHAN_SUFFIX: Final = ".orphan"
#: Suffix of a file being replaced atomically (``metadata.yaml.tmp``).
TEMP_SUFFIX: Final = ".tmp"
#: Sibling directory a replacing recording (``overwrite``) is written into until it holds a trial.
INCOMING_SUFFIX: Final = ".incoming"
#: Sibling directory the replaced session is moved to until the new one is in place.
REPLACED_SUFFIX: Final = ".replaced"

#: A trial file: finished, unfinished (.partial), or set aside after a crash (.partial.orphan).
_TRIAL_NAME: Final = re.compile(r"^trial_(\d{6,})\.mcap(\.partial(\.orphan)?)?$")
#: What a session directory may hold besides trial files.
_SESSION_FILES: Final = (
    METADATA_FILE,
    METADATA_FILE + TEMP_SUFFIX,
    TRIAL_INDEX_FILE,
    REPORT_FILE,
    OWNER_FILE,
    OWNER_FILE + TEMP_SUFFIX,
    LOCK_FILE,
)
#: The problem a trial-named symbolic link is reported with (it is never read or copied).
SYMLINK_PROBLEM: Final = "is a symbolic link; not read"


def trial_file_name(trial: int) -> str:
    """File name of a finished trial: ``trial_000042.mcap``."""
    return f"trial_{trial:06d}.mcap"


def partial_name(name: str) -> str:
    """The name a trial file has while it is written."""
    return name + PARTIAL_SUFFIX


def orphan_name(name: str) -> str:
    """The name a crashed trial's ``.partial`` file is set aside under."""
    return name + ORPHAN_SUFFIX


def finished_name(name: str) -> str:
    """The finished name of a trial file (``.partial`` dropped)."""
    return name.removesuffix(PARTIAL_SUFFIX)


def incoming_dir(session: Path) -> Path:
    """Where a recording that replaces ``session`` is written until it holds a trial."""
    return session.with_name(session.name + INCOMING_SUFFIX)


def replaced_dir(session: Path) -> Path:
    """Where a replaced session waits while the new one is moved in."""
    return session.with_name(session.name + REPLACED_SUFFIX)


def is_partial(name: str) -> bool:
    """True for an unfinished trial file (``.partial``)."""
    return name.endswith(PARTIAL_SUFFIX)


def trial_number(name: str, *, orphans: bool = False) -> int | None:
    """The trial index in a trial file name (finished or ``.partial``; ``.orphan`` on request)."""
    match = _TRIAL_NAME.match(name)
    if match is None or (match.group(3) and not orphans):
        return None
    return int(match.group(1))


def is_trial_file(name: str, *, partial: bool = True) -> bool:
    """True for a finished trial file name, and for a ``.partial`` one unless told not."""
    match = _TRIAL_NAME.match(name)
    return match is not None and not match.group(3) and (partial or not match.group(2))


def is_session_entry(name: str) -> bool:
    """True for a name the recorder, resume or doctor writes into a session directory."""
    return name in _SESSION_FILES or _TRIAL_NAME.match(name) is not None


def scan_trial_files(directory: Path, *, partial: bool = True) -> tuple[list[Path], list[Path]]:
    """Trial files of a directory in name order (``.partial`` ones too unless told not), and
    the trial-named symbolic links, which are refused: one may lead into another session,
    whose trial it would pass off as one of this session's (see :func:`refusal`).

    The directory listing's d_type tells files apart: no stat per file.
    """
    files: list[Path] = []
    links: list[Path] = []
    with os.scandir(directory) as entries:
        for e in entries:
            if not is_trial_file(e.name, partial=partial):
                continue
            if e.is_symlink():
                links.append(directory / e.name)
            elif e.is_file(follow_symlinks=False):
                files.append(directory / e.name)
    return sorted(files), sorted(links)


def refusal(link: Path) -> str:
    """The problem line of a refused trial-named symbolic link (never read, never copied)."""
    return f"{link}: {SYMLINK_PROBLEM}"


def list_trial_files(directory: Path, *, partial: bool = True) -> list[Path]:
    """Trial files of a directory in name order (``.partial`` ones too unless told not);
    symbolic links are left out (:func:`scan_trial_files` names them)."""
    return scan_trial_files(directory, partial=partial)[0]


def is_session_dir(path: Path) -> bool:
    """True for a directory holding a metadata.yaml or a trial file."""
    if (path / METADATA_FILE).is_file():
        return True
    return any(is_trial_file(p.name) for p in path.iterdir())


__all__ = [
    "INCOMING_SUFFIX",
    "LOCK_FILE",
    "METADATA_FILE",
    "ORPHAN_SUFFIX",
    "OWNER_FILE",
    "PARTIAL_SUFFIX",
    "REPLACED_SUFFIX",
    "REPORT_FILE",
    "SYMLINK_PROBLEM",
    "TEMP_SUFFIX",
    "TRIAL_INDEX_FILE",
    "finished_name",
    "incoming_dir",
    "is_partial",
    "is_session_dir",
    "is_session_entry",
    "is_trial_file",
    "list_trial_files",
    "orphan_name",
    "partial_name",
    "refusal",
    "replaced_dir",
    "scan_trial_files",
    "trial_file_name",
    "trial_number",
]
