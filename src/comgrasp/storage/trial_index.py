"""``trials.jsonl``: the listing index beside metadata.yaml, one sealed JSON line per trial file.

Each line names a finished trial file, its size and its ``comgrasp.trial`` record, and is
appended once the file is durable, so a reader lists trials without opening every file. A
line carries its own CRC (:mod:`comgrasp.checksum`); a reader skips a changed line (the file
is then read from its own CRC-checked record) and a crash mid-append tears at most the last
line. The file is only ever appended to; a resumed recording first ends a torn last line with
a newline (:func:`~comgrasp.storage.durable.end_torn_line`), so the torn bytes stay, on a line
of their own, and the reader names that line as a problem and keeps every other. It is read a
line at a time, each line no longer than :data:`MAX_LINE_BYTES` (a longer one is named and
skipped, never read whole).
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Final

from comgrasp.checksum import crc_problem, sealed
from comgrasp.storage.layout import TRIAL_INDEX_FILE

#: What an unreadable line raises while it is parsed.
UNREADABLE = (ValueError, KeyError, TypeError, AttributeError)
#: Longest line read: a line holds one trial record, some 1.5 kB.
MAX_LINE_BYTES: Final = 1024 * 1024
#: Most bytes of lines kept while listing (the records of some 40,000 trials); files beyond
#: are read from their own records.
MAX_KEPT_BYTES: Final = 64 * 1024 * 1024
_SKIP_BYTES: Final = 1024 * 1024
#: An index file up to this size is read in one go (some 2,500 trials' lines).
_WHOLE_BYTES: Final = 4 * 1024 * 1024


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
    raw = json.loads(line.decode("utf-8") if isinstance(line, bytes) else line)
    entry = IndexEntry(str(raw["file"]), int(raw["size"]), str(raw["record"]))
    return entry, crc_problem(raw)


def iter_lines(
    path: Path, *, limit: int = MAX_LINE_BYTES
) -> Iterator[tuple[int, bytes | None, bool, int]]:
    """(number, line without its newline, whether a newline ended it, its size) of each line
    of an index file, read a line at a time (a small file in one read); a line over
    ``limit`` bytes comes as None (it is passed over in pieces, never held). OSError passes
    through."""
    with path.open("rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        if size <= _WHOLE_BYTES:
            data = stream.read(size + 1)
            if len(data) <= size:  # else it grew meanwhile: read it a line at a time
                yield from _split(data, limit)
                return
            stream.seek(0)
        number = 0
        while True:
            line = stream.readline(limit + 1)
            if not line:
                return
            number += 1
            whole = line.endswith(b"\n")
            if whole or len(line) <= limit:
                content = line[:-1] if whole else line
                yield number, content, whole, len(content)
                continue
            size, whole = _skip_line(stream)
            yield number, None, whole, len(line) + size


def _split(data: bytes, limit: int) -> Iterator[tuple[int, bytes | None, bool, int]]:
    """:func:`iter_lines` of a file read whole."""
    lines = data.split(b"\n")
    last = lines.pop()  # what follows the last newline: nothing, unless the tail is torn
    for number, line in enumerate(lines, 1):
        yield number, line if len(line) <= limit else None, True, len(line)
    if last:
        yield len(lines) + 1, last if len(last) <= limit else None, False, len(last)


def _skip_line(stream: BinaryIO) -> tuple[int, bool]:
    """Pass over the rest of a line in pieces: (its bytes, not counting the newline; whether
    a newline ended it). The stream is left at the next line."""
    size = 0
    while True:
        piece = stream.read(_SKIP_BYTES)
        if not piece:
            return size, False
        end = piece.find(b"\n")
        if end >= 0:
            stream.seek(end + 1 - len(piece), os.SEEK_CUR)
            return size + end, True
        size += len(piece)


def line_limit_problem(path: Path, number: int, size: int) -> str:
    """The one wording of an over-long line: file, line, size and the limit."""
    return (
        f"{path}: line {number}: {size} bytes, over the {MAX_LINE_BYTES}-byte limit of one "
        "line; skipped"
    )


def read_trial_index(
    directory: Path,
    problems: list[str] | None = None,
    *,
    names: Collection[str] | None = None,
) -> dict[str, IndexEntry]:
    """File name -> entry of the intact lines of a session's index (empty without one); a
    torn, unreadable or changed line, or one over the line limit, is left out and, given
    ``problems``, named there (its trial is then read from its own file). With ``names``, only
    lines of those files are kept."""
    path = directory / TRIAL_INDEX_FILE
    note = problems.append if problems is not None else lambda line: None
    out: dict[str, IndexEntry] = {}
    kept = 0
    try:
        for number, line, whole, size in iter_lines(path):
            if line is None:
                note(line_limit_problem(path, number, size))
                continue
            if not line:
                continue
            try:
                entry, problem = parse_line(line)
            except UNREADABLE:
                # a crash mid-append tears only the last line (no newline after it)
                what = "unreadable line" if whole else "torn last line (cut by a crash mid-append)"
                note(f"{path}: line {number}: {what}; that trial read from its file")
                continue
            if names is not None and entry.file not in names:
                continue
            if problem is None:
                kept += size
                if kept > MAX_KEPT_BYTES:
                    note(
                        f"{path}: lines past line {number - 1} are over the "
                        f"{MAX_KEPT_BYTES}-byte limit kept; those trials read from their files"
                    )
                    break
                out[entry.file] = entry
            else:  # a changed line: the file is read from its own record
                note(f"{path}: line {number}: {problem}; that trial read from its file")
    except FileNotFoundError:
        return {}
    except OSError as err:
        note(f"{path}: unreadable ({err.strerror}); trials read from their files")
        return out
    return out


__all__ = [
    "MAX_LINE_BYTES",
    "UNREADABLE",
    "IndexEntry",
    "entry_line",
    "iter_lines",
    "line_limit_problem",
    "parse_line",
    "read_trial_index",
]
