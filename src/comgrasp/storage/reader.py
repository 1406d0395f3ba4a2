"""Opening a session's trial files: the directory listing checked against metadata.yaml.

A finished file whose ``trials.jsonl`` line still matches its size is listed from that line
and opened only when used; any other file is opened through its own summary (or salvaged).
What does not add up (a listed file missing, a file not listed) is reported, never fatal.
"""

from __future__ import annotations

from pathlib import Path

from comgrasp.errors import SessionError
from comgrasp.storage import layout
from comgrasp.storage.mcap_records import MAGIC
from comgrasp.storage.metadata_yaml import listed_files
from comgrasp.storage.trial_file import DeferredTrialFile, TrialFile
from comgrasp.storage.trial_index import read_trial_index


def open_trial_file(path: Path) -> TrialFile:
    """One trial ``.mcap`` named alone; SessionError if it is no MCAP file at all."""
    _refuse_foreign_file(path)
    return TrialFile(path, trial=layout.trial_number(path.name))


def open_trial_files(directory: Path) -> tuple[list[TrialFile], list[str]]:
    """The trial files of a session directory in trial order, and the listing's problems."""
    if not directory.is_dir():
        raise SessionError("no such session directory or trial file", path=directory)
    listed, problems = listed_files(directory)
    on_disk = layout.list_trial_files(directory)
    names = {p.name for p in on_disk}
    meta = layout.METADATA_FILE
    if listed is not None:
        for name in listed:
            if name not in names:
                problems.append(f"{directory / name}: listed in {meta} but missing")
        for p in on_disk:
            if p.name not in listed and not layout.is_partial(p.name):
                problems.append(f"{p}: not listed in {meta} (unlisted trial file)")
    if not on_disk:
        raise SessionError("no trial files (trial_NNNNNN.mcap)", path=directory)
    index = read_trial_index(directory, problems, names=names)
    files: list[TrialFile] = []
    for p in on_disk:
        trial = layout.trial_number(p.name)
        entry = index.get(p.name)
        if entry is not None and entry.record and p.stat().st_size == entry.size:
            files.append(DeferredTrialFile(p, trial=trial, record_json=entry.record))
        else:  # not indexed, or changed since: read its own summary (or salvage it)
            files.append(TrialFile(p, trial=trial))
    files.sort(key=lambda tf: (tf.trial if tf.trial is not None else -1, tf.partial))
    return files, problems


def _refuse_foreign_file(path: Path) -> None:
    """A file named alone must at least begin with the MCAP magic, so a stray picture, text or
    a ``.mcap`` holding no MCAP at all is refused, not "salvaged" into an empty row; inside a
    session directory such a file is listed with its problem instead. A ``.partial`` (cut
    before its header was flushed) is salvaged whatever its state."""
    if layout.is_partial(path.name):
        return
    try:
        with path.open("rb") as f:
            head = f.read(len(MAGIC))
    except OSError as err:
        raise SessionError(f"cannot read file: {err.strerror}", path=path) from None
    if head == MAGIC:
        return
    if path.name.endswith(".mcap"):
        raise SessionError("not an MCAP file (no MCAP magic) nor a session", path=path)
    raise SessionError(
        "not a session: expected a session directory, a trial .mcap file or a trial table "
        "(.parquet/.csv)",
        path=path,
    )


__all__ = ["open_trial_file", "open_trial_files"]
