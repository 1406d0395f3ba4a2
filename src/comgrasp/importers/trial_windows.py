"""Trial windows on a bag's clock: from a boundaries table, from trial events, and which
window each message falls into.

Pure: the boundaries come in as text (the bag importer reads the file), events as decoded
messages; the path is only named in errors.
"""

from __future__ import annotations

import csv
import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

from comgrasp import wellknown as wk
from comgrasp.errors import ImportDataError
from comgrasp.recorder.trial_vocabulary import BEGIN_EVENTS, END_EVENTS, canonical_event

_REQUIRED: Final = ("start_ns", "end_ns", "episode", "trial")


@dataclass(frozen=True)
class TrialWindow:
    """One trial's span on the bag clock, with what the boundaries say about it."""

    start_ns: int
    end_ns: int
    episode: int = 0
    phase: str = wk.PHASE_TRAIN
    action: int | None = None
    state_key: str = ""
    aborted: bool = False

    def __post_init__(self) -> None:
        if self.start_ns < 0 or self.end_ns < self.start_ns:
            msg = f"trial window [{self.start_ns}, {self.end_ns}] ns is empty or negative"
            raise ValueError(msg)
        if self.episode < 0:
            msg = f"episode must be >= 0, got {self.episode}"
            raise ValueError(msg)
        if self.phase not in (wk.PHASE_TRAIN, wk.PHASE_VALIDATE):
            msg = f"phase must be train or validate, got {self.phase!r}"
            raise ValueError(msg)


def parse_boundaries(text: str, *, path: Path) -> list[TrialWindow]:
    """Trial windows of a CSV text with ``start_ns, end_ns, episode, trial[, phase, action,
    state_key]`` (header required), sorted by start; overlaps are an error naming ``path``."""
    reader = csv.DictReader(text.splitlines())
    header = [h.strip().lower() for h in reader.fieldnames or []]
    for col in _REQUIRED:
        if col not in header:
            raise ImportDataError("missing required column", path=path, line=1, column=col)
    windows: list[tuple[int, int, TrialWindow]] = []
    for line, raw in enumerate(reader, start=2):
        row = {str(k).strip().lower(): (v or "").strip() for k, v in raw.items() if k is not None}
        if not any(row.values()):
            continue
        values: dict[str, int] = {}
        for col in _REQUIRED:
            try:
                values[col] = int(row[col])
            except ValueError:
                raise ImportDataError(
                    f"not an integer: {row[col]!r}", path=path, line=line, column=col
                ) from None
        action: int | None = None
        if row.get("action"):
            try:
                action = int(row["action"])
            except ValueError:
                raise ImportDataError(
                    f"not an integer: {row['action']!r}", path=path, line=line, column="action"
                ) from None
        try:
            window = TrialWindow(
                start_ns=values["start_ns"],
                end_ns=values["end_ns"],
                episode=values["episode"],
                phase=row.get("phase") or wk.PHASE_TRAIN,
                action=action,
                state_key=row.get("state_key", ""),
            )
        except ValueError as err:
            raise ImportDataError(str(err), path=path, line=line) from None
        windows.append((window.start_ns, line, window))
    windows.sort(key=lambda w: (w[0], w[1]))
    for (_, _, a), (_, line, b) in itertools.pairwise(windows):
        if b.start_ns < a.end_ns:
            msg = f"trial window starts at {b.start_ns} ns, before the previous ends ({a.end_ns})"
            raise ImportDataError(msg, path=path, line=line, column="start_ns")
    if not windows:
        raise ImportDataError("no trial boundaries", path=path)
    return [w for _, _, w in windows]


def _event_name(msg: Any) -> str:
    """The canonical event of a TrialEvent-like or std_msgs/String message (the lab file's
    vocabulary, :mod:`comgrasp.recorder.trial_vocabulary`)."""
    for attr in ("event", "data"):
        value = getattr(msg, attr, None)
        if isinstance(value, str):
            return canonical_event(value)
    return ""


def windows_from_events(events: Sequence[tuple[int, Any]], *, where: str) -> list[TrialWindow]:
    """Trial windows from (bag time ns, message) of a trial-event topic (begin ... end pairs)."""
    out: list[TrialWindow] = []
    begin: tuple[int, Any] | None = None
    for stamp, msg in events:
        name = _event_name(msg)
        if name in BEGIN_EVENTS:
            if begin is not None:
                msg_text = f"{where}: trial begin at {stamp} ns while a trial is open"
                raise ImportDataError(msg_text)
            begin = (stamp, msg)
        elif name in END_EVENTS:
            if begin is None:
                raise ImportDataError(f"{where}: trial end at {stamp} ns without a begin")
            phase = str(getattr(begin[1], "phase", "") or wk.PHASE_TRAIN)
            out.append(
                TrialWindow(
                    start_ns=begin[0],
                    end_ns=stamp,
                    episode=int(getattr(begin[1], "episode", 0) or 0),
                    phase=phase if phase in (wk.PHASE_TRAIN, wk.PHASE_VALIDATE) else wk.PHASE_TRAIN,
                    aborted=name == wk.EVENT_TRIAL_ABORTED,
                )
            )
            begin = None
    if begin is not None:
        raise ImportDataError(f"{where}: the last trial (begun at {begin[0]} ns) never ends")
    if not out:
        raise ImportDataError(f"{where}: no trial begin/end events")
    return out


#: ("begin" | "close", window): what the importer does as the bag's clock passes a window
Step = tuple[Literal["begin", "close"], TrialWindow]


class WindowCursor:
    """Walks sorted trial windows along the bag's time order of messages.

    A message at ``stamp`` closes the open window it is past and opens every window it has
    reached; a window no message falls into is opened and closed on the way, so every window
    becomes a trial.
    """

    def __init__(self, windows: Sequence[TrialWindow]) -> None:
        self.windows = list(windows)
        #: windows begun so far (the trial count)
        self.begun = 0
        self.open: TrialWindow | None = None

    @property
    def exhausted(self) -> bool:
        """True once every window is closed: later messages have no trial to go into."""
        return self.open is None and self.begun >= len(self.windows)

    def advance(self, stamp: int) -> list[Step]:
        """Steps before a message at ``stamp`` (bag time ns) is placed."""
        steps: list[Step] = []
        if self.open is not None and stamp > self.open.end_ns:
            steps.append(self._close())
        while self.open is None and self.begun < len(self.windows):
            w = self.windows[self.begun]
            if stamp < w.start_ns:
                break
            steps.append(self._begin(w))
            if stamp > w.end_ns:  # a window without messages of its own
                steps.append(self._close())
        return steps

    def finish(self) -> list[Step]:
        """Steps after the last message: close the open window, run through the rest."""
        steps: list[Step] = []
        if self.open is not None:
            steps.append(self._close())
        while self.begun < len(self.windows):
            steps.append(self._begin(self.windows[self.begun]))
            steps.append(self._close())
        return steps

    def _begin(self, w: TrialWindow) -> Step:
        self.open = w
        self.begun += 1
        return ("begin", w)

    def _close(self) -> Step:
        w = self.open
        assert w is not None
        self.open = None
        return ("close", w)


__all__ = ["Step", "TrialWindow", "WindowCursor", "parse_boundaries", "windows_from_events"]
