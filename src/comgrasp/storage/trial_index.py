"""``trials.jsonl``: the listing index beside metadata.yaml, one sealed JSON line per trial file.

Each line names a finished trial file, its size and its ``comgrasp.trial`` record, and is
appended once the file is durable, so a reader lists trials without opening every file. A
line carries its own CRC (:mod:`comgrasp.checksum`); a reader skips a changed line (the file
is then read from its own CRC-checked record) and a crash mid-append tears at most the last
line. The file is only ever appended to; a resumed recording first ends a torn last line with
a newline (:func:`~comgrasp.storage.durable.end_torn_line`), so the torn bytes stay, on a line
of their own, and the reader names that line as a problem and keeps every other.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from comgrasp.checksum import crc_problem, sealed
from comgrasp.storage.layout import TRIAL_INDEX_FILE

#: What an unreadable line raises while it is parsed.
UNREADABLE = (ValueError, KeyError, TypeError, AttributeError)


@dataclass(frozen=True, slots=True)
class IndexEntry:
    """One line: a finished trial file, its size in bytes, its trial record's JSON."""

    file: str
    size: int
    record: str


def entry_line(file: str, size: int, record: str) -> str:
    """The sealed JSON line (no newline) listing one finished trial file."""
    entry = sealed({"file": file, "size": size, "record": record})
    return json.dumps(entry, sort_keys=True, allow_nan=True)


def parse_line(line: str | bytes) -> tuple[IndexEntry, str | None]:
    """A line's entry and its CRC problem (None when intact); one of UNREADABLE if unreadable."""
    raw = json.loads(line)
    entry = IndexEntry(str(raw["file"]), int(raw["size"]), str(raw["record"]))
    return entry, crc_problem(raw)


def read_trial_index(directory: Path, problems: list[str] | None = None) -> dict[str, IndexEntry]:
    """File name -> entry of the intact lines of a session's index (empty without one); a
    torn, unreadable or changed line is left out and, given ``problems``, named there (its
    trial is then read from its own file)."""
    path = directory / TRIAL_INDEX_FILE
    note = problems.append if problems is not None else lambda line: None
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return {}
    except OSError as err:
        note(f"{path}: unreadable ({err.strerror}); trials read from their files")
        return {}
    out: dict[str, IndexEntry] = {}
    lines = text.split("\n")  # a last element that is not empty lacks its newline: torn
    for number, line in enumerate(lines, start=1):
        if not line:
            continue
        try:
            entry, problem = parse_line(line)
        except UNREADABLE:
            torn = number == len(lines)
            what = "torn last line (cut by a crash mid-append)" if torn else "unreadable line"
            note(f"{path}: line {number}: {what}; that trial read from its file")
            continue
        if problem is None:
            out[entry.file] = entry
        elif problems is not None:  # a changed line: the file is read from its own record
            problems.append(f"{path}: line {number}: {problem}; that trial read from its file")
    return out


__all__ = ["UNREADABLE", "IndexEntry", "entry_line", "parse_line", "read_trial_index"]
