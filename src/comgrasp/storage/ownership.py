"""What the recorder may delete or replace: only a session it wrote, never anyone else's files.

``record --overwrite`` (and ``import ... --overwrite``) replaces a session directory, and the
recorder's work directories (``<out>.incoming``, ``<out>.replaced``) are removed when done.
Names prove nothing (a user's folder may hold a ``metadata.yaml`` and a ``trial_000000.mcap``),
so a directory qualifies only when every entry in it is one the recorder writes and

- it holds nothing but (at most) a lock file: made and locked by a recording cut short before
  anything was written into it; or
- it carries the session mark (:data:`~comgrasp.storage.layout.OWNER_FILE`, written when the
  session is created, :func:`write_session_mark`) naming the fingerprint its
  ``metadata.yaml`` records; or
- it has no mark, having been recorded before marks existed, and passes every check
  ``comgrasp doctor`` makes: its ``metadata.yaml`` is a rosbag2 one with comgrasp's
  fingerprint in its custom data, every trial file is intact, and the listing (files, counts,
  times, topics, QoS, custom data) is exactly what the trial files' own records give.

Anything else is the user's: the command is refused, with the path and the reason.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from comgrasp import safe_yaml
from comgrasp.errors import RecorderError, SessionError
from comgrasp.owner_mark import KIND_SESSION, read_mark, session_mark, write_mark
from comgrasp.storage.layout import (
    LOCK_FILE,
    METADATA_FILE,
    OWNER_FILE,
    is_session_entry,
    list_trial_files,
)
from comgrasp.storage.metadata_yaml import CUSTOM_FINGERPRINT, SessionIndex, listing_of_scan
from comgrasp.storage.trial_file import scan_file


def foreign_entries(path: Path) -> list[str]:
    """Entries of a directory that the recorder does not write (empty: the names are ours)."""
    if path.is_symlink() or not path.is_dir():
        return [path.name]
    foreign = []
    for entry in sorted(path.iterdir(), key=lambda p: p.name):
        if entry.is_symlink() or not entry.is_file() or not is_session_entry(entry.name):
            foreign.append(entry.name)
    return foreign


def _bag_information(path: Path) -> tuple[dict[str, Any] | None, str]:
    """The rosbag2 bag information of ``metadata.yaml`` (None and why when it has none)."""
    meta = path / METADATA_FILE
    if not meta.is_file():
        return None, f"no {METADATA_FILE}"
    try:
        doc = safe_yaml.load_file(meta)
    except Exception:  # unreadable, aliases, YAML syntax: not a session's
        return None, f"its {METADATA_FILE} is not a rosbag2 one"
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        return None, f"its {METADATA_FILE} is not a rosbag2 one"
    return info, ""


def _fingerprint(info: dict[str, Any]) -> str:
    """The comgrasp fingerprint bag information records (empty when none)."""
    custom = info.get("custom_data")
    if not isinstance(custom, dict) or CUSTOM_FINGERPRINT not in custom:
        return ""
    return str(custom[CUSTOM_FINGERPRINT])


def _marked_problem(path: Path) -> str | None:
    """Why a directory's session mark does not make it ours (None: it does)."""
    mark, why = read_mark(path / OWNER_FILE)
    if mark is None:
        return why
    if mark.kind != KIND_SESSION:
        return f"{OWNER_FILE} marks a comgrasp {mark.kind}, not a session"
    if not (path / METADATA_FILE).exists():
        return None  # cut short between creating the directory and writing metadata.yaml
    info, why = _bag_information(path)
    if info is None:
        return why
    if _fingerprint(info) != mark.basis:
        return f"{OWNER_FILE} is the mark of another session than its {METADATA_FILE}'s"
    return None


#: The entries of a bag information block that say which files it lists.
_LISTING_KEYS = ("relative_file_paths", "files", "message_count", "topics_with_message_count")


def _unmarked_problem(path: Path) -> str | None:
    """Why a directory without a mark is not a session comgrasp recorded (None: it is)."""
    info, why = _bag_information(path)
    if info is None:
        return f"no {OWNER_FILE}, and {why}"
    if not _fingerprint(info):
        return (
            f"no {OWNER_FILE}, and its {METADATA_FILE} was not written by comgrasp: "
            f"no {CUSTOM_FINGERPRINT} in its custom data"
        )
    if not list_trial_files(path):  # created, no trial finished: it must list no file
        empty = safe_yaml.loads(SessionIndex().render())["rosbag2_bagfile_information"]
        if all(info.get(k) == empty.get(k) for k in _LISTING_KEYS):
            return None
        return f"no {OWNER_FILE}, and its {METADATA_FILE} lists trial files it does not hold"
    from comgrasp.storage.doctor import check_session  # scans every record: only for these

    try:
        report = check_session(path)
    except SessionError as err:
        return f"no {OWNER_FILE}, and {err.reason}"
    if not report.ok:
        first = report.all_problems()[0].replace(f"{path}/", "").replace(f"{path}: ", "")
        return (
            f"no {OWNER_FILE}, and its {METADATA_FILE} and trial files do not agree as a "
            f"recording's do: {first}"
        )
    return None


def not_our_session(path: Path) -> str | None:
    """Why ``path`` is not a session directory comgrasp wrote (None: it is; see the module)."""
    foreign = foreign_entries(path)
    if foreign:
        shown = ", ".join(foreign[:5]) + (
            f" and {len(foreign) - 5} more" if len(foreign) > 5 else ""
        )
        return f"it holds {shown}"
    if all(entry.name == LOCK_FILE for entry in path.iterdir()):
        return None  # made, locked, never written into (a crash before its mark): nothing to lose
    mark = path / OWNER_FILE
    if mark.exists() or mark.is_symlink():
        return _marked_problem(path)
    return _unmarked_problem(path)


def refuse_unless_ours(path: Path, *, what: str) -> None:
    """RecorderError unless ``path`` is a session directory comgrasp wrote (see the module)."""
    why = not_our_session(path)
    if why is not None:
        msg = f"{path}: not a comgrasp session directory ({why}); refusing to {what} it"
        raise RecorderError(msg)


def write_session_mark(path: Path, fingerprint: str) -> None:
    """Mark ``path`` as the session of ``fingerprint`` (kept when there is one already)."""
    target = path / OWNER_FILE
    mark, _ = read_mark(target)
    if mark is None or mark.basis != fingerprint:
        write_mark(target, session_mark(fingerprint))


def adopt_finished_file(file: Path, index: SessionIndex) -> bool:
    """List a finished trial file that metadata.yaml missed (crash before its update).

    Only a file that passes every check is listed; False leaves it as it is (unlisted, and
    its trial index is still never reused).
    """
    scan = scan_file(file)
    if not scan.ok:
        return False
    index.add_file(*listing_of_scan(file.name, scan))
    return True


__all__ = [
    "adopt_finished_file",
    "foreign_entries",
    "not_our_session",
    "refuse_unless_ours",
    "write_session_mark",
]
