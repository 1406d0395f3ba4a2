"""Where a recording goes: a new session directory, a replacement, or a resumed session.

Every recording holds its session's lock (:mod:`~comgrasp.storage.session_lock`) from before
it looks at the directory until it is closed, so one writer at a time decides what the
directory holds and writes it. A missing directory is made with an exclusive ``mkdir``; what a
directory holds is judged only once it is locked, so of two recordings racing on one new
directory one proceeds and the other is refused (naming the holder's pid).

A new recording gets an empty directory, marked (while locked, once its metadata.yaml is
written) as the session of its fingerprint
(:func:`~comgrasp.storage.ownership.write_session_mark`). One that replaces a session
(``overwrite``) is written into a sibling work directory (locked and marked too) and moved in
once it holds a trial (:meth:`~comgrasp.recorder.writer.BackgroundWriter`); only a session
comgrasp wrote is ever replaced or deleted (:mod:`~comgrasp.storage.ownership`). A resumed
session must carry the same fingerprint; its trial indexes are never reused, a finished file
that metadata.yaml missed is listed, a crashed trial's ``.partial`` is set aside as
``.partial.orphan`` (kept for salvage), and a ``trials.jsonl`` line torn by a crash is ended
so the next line is one of its own (the torn one is kept, and reported by the reader).
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import NoReturn

from comgrasp.errors import RecorderError
from comgrasp.storage import layout
from comgrasp.storage.durable import atomic_write_text, end_torn_line
from comgrasp.storage.fingerprint import FINGERPRINT_PARTS
from comgrasp.storage.layout import METADATA_FILE
from comgrasp.storage.metadata_yaml import CUSTOM_FINGERPRINT, SessionIndex, read_index
from comgrasp.storage.ownership import (
    adopt_finished_file,
    refuse_unless_ours,
    write_session_mark,
)
from comgrasp.storage.session_lock import (
    SessionLock,
    busy_message,
    current_holder,
    holds_entries,
    make_directory,
    reason_of,
)


@dataclass
class Recording:
    """Where a recording writes, its metadata.yaml contents, its next trial, and its locks."""

    work_dir: Path
    index: SessionIndex
    next_trial: int
    #: the session's lock, held until the recording is closed
    lock: SessionLock
    #: a replacing recording's work directory's lock (moved into place with it)
    work_lock: SessionLock | None = field(default=None)

    def release(self, work_dir: Path | None = None) -> None:
        """Give the locks back; ``work_dir``: where the work directory lies now."""
        try:
            if self.work_lock is not None:
                self.work_lock.release(moved_to=work_dir)
        finally:
            self.lock.release()


def open_for_recording(
    path: Path,
    *,
    overwrite: bool,
    resume: bool,
    custom_data: Mapping[str, str],
    digests: Mapping[str, str],
) -> Recording:
    """Lock the session and return where to write, metadata.yaml's contents, the next trial.

    metadata.yaml (with ``custom_data``) is written now unless the directory has one, then
    the session mark (a resumed session recorded before marks existed gets one too), both
    while the lock is held. The caller releases the locks (:meth:`Recording.release`) once
    its writer is done; on failure they are released here.
    """
    recording = _prepare(path, overwrite=overwrite, resume=resume, digests=digests)
    try:
        recording.index.custom_data.update(custom_data)
        meta = recording.work_dir / METADATA_FILE
        if not meta.exists():
            try:
                atomic_write_text(meta, recording.index.render())
            except OSError as err:
                raise RecorderError(f"{meta}: cannot write ({reason_of(err)})") from None
        mark = recording.work_dir / layout.OWNER_FILE
        try:
            write_session_mark(recording.work_dir, digests["session"])
        except OSError as err:
            raise RecorderError(f"{mark}: cannot write ({reason_of(err)})") from None
    except BaseException:
        recording.release()
        raise
    return recording


def _prepare(path: Path, overwrite: bool, resume: bool, digests: Mapping[str, str]) -> Recording:
    if (path.exists() or path.is_symlink()) and not path.is_dir():
        msg = f"{path}: exists and is not a session directory"
        raise RecorderError(msg)
    make_directory(path)
    try:
        occupied = holds_entries(path)
    except OSError as err:
        raise RecorderError(f"{path}: cannot list the directory ({reason_of(err)})") from None
    if occupied and overwrite:
        refuse_unless_ours(path, what="replace")  # before a lock file is put into it
    elif occupied and not resume:
        _refuse_existing(path)
    lock = SessionLock.acquire(path)
    try:
        if not holds_entries(path):  # judged under the lock: no other writer decides now
            return Recording(path, SessionIndex(), 0, lock)
        if resume:
            work_dir, index, next_trial = _resume(path, digests)
            return Recording(work_dir, index, next_trial, lock)
        if overwrite:
            incoming, work_lock = _replacing(path)
            return Recording(incoming, SessionIndex(), 0, lock, work_lock)
        _refuse_existing(path)  # a session made meanwhile by a writer now done
    except BaseException:
        lock.release()
        raise


def _refuse_existing(path: Path) -> NoReturn:
    holder = current_holder(path)
    if holder is not None:
        raise RecorderError(busy_message(path, holder))
    msg = (
        f"{path}: a session (or other files) already exists there; refusing to overwrite it "
        "(--overwrite / overwrite=True replaces it, --resume / resume=True appends trials)"
    )
    raise RecorderError(msg)


def _replacing(path: Path) -> tuple[Path, SessionLock]:
    """The locked, empty work directory a replacing recording is written into."""
    # only what we wrote is ever deleted: the session, and our own work directories
    refuse_unless_ours(path, what="replace")
    incoming = layout.incoming_dir(path)
    for work in (incoming, layout.replaced_dir(path)):
        if work.exists() or work.is_symlink():
            refuse_unless_ours(work, what="delete")
    try:
        if incoming.exists():  # left by a crash: the session's lock says no writer is in it
            shutil.rmtree(incoming)
        incoming.mkdir()
    except OSError as err:
        msg = f"{incoming}: cannot create the work directory ({reason_of(err)})"
        raise RecorderError(msg) from None
    return incoming, SessionLock.acquire(incoming)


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
        candidate = path / name
        if candidate.is_symlink():  # never adopted (it may lead into another session)
            continue
        if layout.is_trial_file(name, partial=False) and name not in listed:
            adopt_finished_file(candidate, index)
    next_trial = max(indices) + 1 if indices else 0
    for name in sorted(p.name for p in path.iterdir()):
        if layout.is_partial(name):  # left by a crash: kept for salvage, out of the way
            stale = path / name
            orphan = stale.with_name(layout.orphan_name(stale.name))
            if not orphan.exists():
                stale.rename(orphan)
    # a crash mid-append tore the last line: end it, so the next line is one of its own
    trial_index = path / layout.TRIAL_INDEX_FILE
    try:
        end_torn_line(trial_index)
    except OSError as err:
        raise RecorderError(f"{trial_index}: cannot write ({reason_of(err)})") from None
    return path, index, next_trial


__all__ = ["Recording", "open_for_recording"]
