"""Opening a session's trial files: the directory listing checked against metadata.yaml.

A finished file whose ``trials.jsonl`` line still matches its size is listed from that line
and opened only when used; any other file is opened through its own summary (or salvaged).
What does not add up (a listed file missing, a file not listed) is reported, never fatal. A
trial-named symbolic link (it may lead into another session) and a file this process may not
read are each reported in one line and left out, never read.
"""

from __future__ import annotations

import os
from pathlib import Path

from comgrasp.errors import NO_SESSION, SessionError
from comgrasp.storage import layout
from comgrasp.storage.mcap_records import MAGIC
from comgrasp.storage.metadata_yaml import listed_files
from comgrasp.storage.trial_file import DeferredTrialFile, TrialFile
from comgrasp.storage.trial_index import read_trial_index


def open_trial_file(path: Path) -> TrialFile:
    """One trial ``.mcap`` named alone; SessionError if it is no MCAP file at all."""
    _refuse_foreign_file(path)
    return TrialFile(path, trial=layout.trial_number(path.name))


def open_trial_files(
    directory: Path, missing: list[tuple[Path, str]] | None = None
) -> tuple[list[TrialFile], list[str]]:
    """The trial files of a session directory in trial order, and the listing's problems.

    ``missing`` (if given) gets (path, reason) of every trial file that metadata.yaml or
    trials.jsonl lists but the directory lacks: a trial the session recorded and lost.
    """
    if not directory.is_dir():
        raise SessionError(NO_SESSION, path=directory)
    listed, problems = listed_files(directory)
    try:
        on_disk, links = layout.scan_trial_files(directory)
    except OSError as err:
        raise SessionError(f"cannot list the directory: {err.strerror}", path=directory) from None
    names = {p.name for p in on_disk}
    refused_names = {p.name for p in links}
    meta = layout.METADATA_FILE
    lost: dict[str, list[str]] = {}
    if listed is not None:
        for name in listed:
            if not layout.is_trial_file(name, partial=False):  # a changed byte, not a trial
                problems.append(f"{directory / meta}: lists {name!r}, not a trial file name")
            elif name not in names and name not in refused_names:
                problems.append(f"{directory / name}: listed in {meta} but missing")
                lost.setdefault(name, []).append(meta)
        for p in on_disk:
            if p.name not in listed and not layout.is_partial(p.name):
                problems.append(f"{p}: not listed in {meta} (unlisted trial file)")
    # each left out in one line: a link (it may lead into another session), an unreadable file;
    # its trial is one the session recorded and cannot read: missing as well
    readable = [p for p in on_disk if os.access(p, os.R_OK)]
    left_out = [(p, layout.refusal(p)) for p in links]
    left_out += [(p, unreadable(p)) for p in sorted(set(on_disk) - set(readable))]
    problems.extend(line for _, line in left_out)
    on_disk = readable
    index = read_trial_index(directory, problems)
    for name in index:
        if name not in names and layout.is_trial_file(name, partial=False):
            if name not in lost and name not in refused_names:
                problems.append(
                    f"{directory / name}: listed in {layout.TRIAL_INDEX_FILE} but missing"
                )
            lost.setdefault(name, []).append(layout.TRIAL_INDEX_FILE)
    if missing is not None:
        for name in sorted(lost):
            if name in refused_names:
                continue
            missing.append(
                (directory / name, f"file missing (listed in {' and '.join(lost[name])})")
            )
        for p, line in left_out:
            missing.append((p, line.removeprefix(f"{p}: ")))
        missing.sort(key=lambda item: item[0].name)
    if not on_disk:
        why = f" it may read ({left_out[0][1]})" if left_out else ""
        raise SessionError(f"no trial files (trial_NNNNNN.mcap){why}", path=directory)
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


def unreadable(path: Path) -> str:
    """The problem line of a trial file this process may not read (left out, not fatal)."""
    return f"{path}: cannot read file (permission denied); not read"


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


__all__ = ["open_trial_file", "open_trial_files", "unreadable"]
