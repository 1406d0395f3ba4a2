"""What the recorder may delete or replace: only a session it wrote, never anyone else's files.

``record --overwrite`` replaces a session directory, and the recorder's work directories
(``<out>.incoming``, ``<out>.replaced``) are removed when done. A directory qualifies only
when every entry in it is one the recorder writes (and its ``metadata.yaml``, if any, is a
rosbag2 one); anything else there is the user's and the command is refused.
"""

from __future__ import annotations

from pathlib import Path

from comgrasp.errors import RecorderError
from comgrasp.storage.layout import METADATA_FILE, is_session_entry
from comgrasp.storage.metadata_yaml import SessionIndex, listing_of_scan
from comgrasp.storage.trial_file import scan_file


def foreign_entries(path: Path) -> list[str]:
    """Entries of a directory that the recorder did not write (empty: the directory is ours)."""
    if path.is_symlink() or not path.is_dir():
        return [path.name]
    foreign = []
    for entry in sorted(path.iterdir(), key=lambda p: p.name):
        if entry.is_symlink() or not entry.is_file() or not is_session_entry(entry.name):
            foreign.append(entry.name)
    meta = path / METADATA_FILE
    if meta.is_file():
        try:
            head = meta.read_text(encoding="utf-8", errors="replace")[:4096]
        except OSError:
            head = ""
        if "rosbag2_bagfile_information" not in head:
            foreign.append(f"{METADATA_FILE} (not a session's)")
    return foreign


def refuse_unless_ours(path: Path, *, what: str) -> None:
    """RecorderError unless ``path`` is a directory holding only what the recorder writes."""
    foreign = foreign_entries(path)
    if foreign:
        shown = ", ".join(foreign[:5]) + (
            f" and {len(foreign) - 5} more" if len(foreign) > 5 else ""
        )
        msg = f"{path}: not a comgrasp session directory (it holds {shown}); refusing to {what} it"
        raise RecorderError(msg)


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


__all__ = ["adopt_finished_file", "foreign_entries", "refuse_unless_ours"]
