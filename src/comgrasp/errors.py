"""One error root for the package, with typed children that name file, trial and reason."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

#: Why a session path is refused when it is neither a trial file nor a directory.
NO_SESSION: Final = "no such session directory or trial file"
#: Why an input path (session, trial table, legacy log) is refused when it does not exist.
NO_SUCH_PATH: Final = "no such file or directory"
#: Why a bag to import is refused when it does not exist.
NO_BAG: Final = "no such bag"


class ComgraspError(Exception):
    """Root of every error comgrasp raises on purpose."""


class SessionError(ComgraspError):
    """A session directory or trial file is missing, truncated, corrupt or inconsistent."""

    def __init__(
        self,
        reason: str,
        *,
        path: str | Path | None = None,
        trial: int | None = None,
        offset: int | None = None,
    ) -> None:
        self.reason = reason
        self.path = Path(path) if path is not None else None
        self.trial = trial
        self.offset = offset
        parts = []
        if self.path is not None:
            parts.append(str(self.path))
        if trial is not None:
            parts.append(f"trial {trial}")
        if offset is not None:
            parts.append(f"offset {offset}")
        where = ", ".join(parts)
        super().__init__(f"{where}: {reason}" if where else reason)


class DamagedFileError(SessionError):
    """A trial file's bytes are damaged (cut short, a corrupt chunk or record, a failed CRC).

    Raised by the storage reader where it finds the damage, so a caller can tell a damaged
    file from an intact one that lacks a message (an aborted trial has no lift cloud).
    """


@dataclass(frozen=True, slots=True)
class DamagedTrial:
    """A trial whose file is missing or damaged: left out of an analysis only when allowed."""

    session: str
    file: Path
    trial: int | None
    reason: str

    def line(self) -> str:
        """``FILE, trial N: reason``: the one line a user is shown."""
        trial = "trial ?" if self.trial is None else f"trial {self.trial}"
        return f"{self.file}, {trial}: {self.reason}"

    def to_json(self) -> dict[str, object]:
        """Plain dict for ``--json`` outputs."""
        return {
            "session": self.session,
            "file": str(self.file),
            "trial": self.trial,
            "reason": self.reason,
        }


class DamagedSessionError(SessionError):
    """Sessions hold trials whose files are missing or damaged, and leaving them out was not
    allowed (``allow_damaged=True``; on the command line ``--allow-damaged``).

    ``damaged`` names each trial (file, trial, reason); computing from the others without
    saying so would give numbers from fewer trials than the user believes.
    """

    def __init__(self, damaged: Sequence[DamagedTrial]) -> None:
        self.damaged = tuple(damaged)
        n = len(self.damaged)
        super().__init__(f"{n} trial(s) with a missing or damaged file")
        lines = "; ".join(d.line() for d in self.damaged)
        self.args = (f"{self.reason}: {lines} (allow_damaged=True leaves them out)",)


class RecorderError(ComgraspError):
    """The recorder was used wrongly (no open trial, existing session, fingerprint mismatch)."""


class ReplayError(ComgraspError):
    """An offline replay could not run (bad parameters, unreadable inputs)."""


class ImportDataError(ComgraspError):
    """An imported log (CSV, bag) is malformed: names file, line and column."""

    def __init__(
        self,
        reason: str,
        *,
        path: str | Path | None = None,
        line: int | None = None,
        column: str | None = None,
    ) -> None:
        self.reason = reason
        self.path = Path(path) if path is not None else None
        self.line = line
        self.column = column
        parts = []
        if self.path is not None:
            parts.append(str(self.path))
        if line is not None:
            parts.append(f"line {line}")
        if column is not None:
            parts.append(f"column {column!r}")
        where = ", ".join(parts)
        super().__init__(f"{where}: {reason}" if where else reason)


class OptionError(ValueError):
    """A refused value of a command's config (``RecordConfig``, ``ComOptions``): ``name`` is
    the field, ``value`` what was given (None: the option as a whole, e.g. an assignment that
    does not parse), ``reason`` why. A ValueError to the library; the CLI spells ``name`` as
    its flag."""

    def __init__(self, name: str, value: object, reason: str) -> None:
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f"{name}: {reason}" if value is None else f"{name} {value!r}: {reason}")
