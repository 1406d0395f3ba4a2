"""Where a recording goes: a new session directory, a replacement, or a resumed session.

A new recording gets an empty directory, marked as the session of its fingerprint
(:func:`~comgrasp.storage.ownership.write_session_mark`). One that replaces a session
(``overwrite``) is written into a sibling work directory and moved in once it holds a trial
(:meth:`~comgrasp.recorder.writer.BackgroundWriter`); only a session comgrasp wrote is ever
replaced or deleted (:mod:`~comgrasp.storage.ownership`). A resumed
session must carry the same fingerprint; its trial indexes are never reused, a finished file
that metadata.yaml missed is listed, and a crashed trial's ``.partial`` is set aside as
``.partial.orphan`` (kept for salvage).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path

from comgrasp.errors import RecorderError
from comgrasp.storage import layout
from comgrasp.storage.durable import atomic_write_text
from comgrasp.storage.fingerprint import FINGERPRINT_PARTS
from comgrasp.storage.layout import METADATA_FILE
from comgrasp.storage.metadata_yaml import CUSTOM_FINGERPRINT, SessionIndex, read_index
from comgrasp.storage.ownership import (
    adopt_finished_file,
    refuse_unless_ours,
    write_session_mark,
)


def open_for_recording(
    path: Path,
    *,
    overwrite: bool,
    resume: bool,
    custom_data: Mapping[str, str],
    digests: Mapping[str, str],
) -> tuple[Path, SessionIndex, int]:
    """The directory to write into, its metadata.yaml contents, and the next trial index.

    metadata.yaml (with ``custom_data``) is written now unless the directory has one, then
    the session mark (a resumed session recorded before marks existed gets one too).
    """
    work_dir, index, next_trial = _prepare(
        path, overwrite=overwrite, resume=resume, digests=digests
    )
    index.custom_data.update(custom_data)
    if not (work_dir / METADATA_FILE).exists():
        atomic_write_text(work_dir / METADATA_FILE, index.render())
    write_session_mark(work_dir, digests["session"])
    return work_dir, index, next_trial


def _prepare(
    path: Path, overwrite: bool, resume: bool, digests: Mapping[str, str]
) -> tuple[Path, SessionIndex, int]:
    if path.exists() and not path.is_dir():
        msg = f"{path}: exists and is not a session directory"
        raise RecorderError(msg)
    exists = path.is_dir() and any(path.iterdir())
    if not exists:
        path.mkdir(parents=True, exist_ok=True)
        return path, SessionIndex(), 0
    if resume:
        return _resume(path, digests)
    if overwrite:
        # only what we wrote is ever deleted: the session, and our own work directories
        refuse_unless_ours(path, what="replace")
        incoming = layout.incoming_dir(path)
        for work in (incoming, layout.replaced_dir(path)):
            if work.exists() or work.is_symlink():
                refuse_unless_ours(work, what="delete")
        if incoming.exists():
            shutil.rmtree(incoming)
        incoming.mkdir()
        return incoming, SessionIndex(), 0
    msg = (
        f"{path}: a session (or other files) already exists there; refusing to overwrite it "
        "(--overwrite / overwrite=True replaces it, --resume / resume=True appends trials)"
    )
    raise RecorderError(msg)


def _resume(path: Path, digests: Mapping[str, str]) -> tuple[Path, SessionIndex, int]:
    meta = path / METADATA_FILE
    if not meta.is_file():
        msg = f"{path}: cannot resume, no {METADATA_FILE} (not a comgrasp session)"
        raise RecorderError(msg)
    index = read_index(meta)
    stored = index.custom_data
    if CUSTOM_FINGERPRINT not in stored:
        msg = f"{meta}: cannot resume, no {CUSTOM_FINGERPRINT} in custom_data"
        raise RecorderError(msg)
    differs = [
        part
        for part in FINGERPRINT_PARTS
        if stored.get(f"{CUSTOM_FINGERPRINT}.{part}") != digests[part]
    ]
    if differs or stored[CUSTOM_FINGERPRINT] != digests["session"]:
        what = ", ".join(differs) or "fingerprint"
        msg = (
            f"{path}: cannot resume, the session was recorded with another {what} "
            f"(fingerprint {stored[CUSTOM_FINGERPRINT][:12]}, "
            f"now {digests['session'][:12]})"
        )
        raise RecorderError(msg)
    indices = []
    for info in index.files:
        number = layout.trial_number(info.path)
        if number is None or layout.is_partial(info.path):
            msg = f"{meta}: unexpected file name {info.path!r}"
            raise RecorderError(msg)
        indices.append(number)
    listed = {info.path for info in index.files}
    for name in sorted(p.name for p in path.iterdir()):
        number = layout.trial_number(name, orphans=True)
        if number is None:
            continue
        # a file on disk counts even if metadata.yaml missed it (a crash between the
        # rename and the index update): its index is never reused
        indices.append(number)
        if layout.is_trial_file(name, partial=False) and name not in listed:
            adopt_finished_file(path / name, index)
    next_trial = max(indices) + 1 if indices else 0
    for name in sorted(p.name for p in path.iterdir()):
        if layout.is_partial(name):  # left by a crash: kept for salvage, out of the way
            stale = path / name
            orphan = stale.with_name(layout.orphan_name(stale.name))
            if not orphan.exists():
                stale.rename(orphan)
    return path, index, next_trial


__all__ = ["open_for_recording"]
