"""Trial windows of a bag: the boundaries table, trial events and the cursor that places each
message (pure: text and decoded messages in, windows and steps out)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from comgrasp.errors import ImportDataError
from comgrasp.importers.trial_windows import (
    TrialWindow,
    WindowCursor,
    parse_boundaries,
    windows_from_events,
)

CSV = Path("b.csv")


def test_boundaries_text_sorted_with_action_phase_and_state() -> None:
    text = (
        "start_ns,end_ns,episode,trial,phase,action,state_key\n"
        "30,40,1,1,validate,,\n"
        "\n"
        "0,10,0,0,,2,bar|yaw=0\n"
    )
    a, b = parse_boundaries(text, path=CSV)
    assert a == TrialWindow(0, 10, episode=0, action=2, state_key="bar|yaw=0")
    assert b == TrialWindow(30, 40, episode=1, phase="validate")


@pytest.mark.parametrize(
    ("text", "line", "column", "reason"),
    [
        ("start_ns,end_ns,episode\n0,1,0\n", 1, "trial", "missing required column"),
        ("start_ns,end_ns,episode,trial\n0,x,0,0\n", 2, "end_ns", "not an integer"),
        ("start_ns,end_ns,episode,trial,action\n0,1,0,0,a\n", 2, "action", "not an integer"),
        ("start_ns,end_ns,episode,trial\n5,1,0,0\n", 2, None, "empty or negative"),
        ("start_ns,end_ns,episode,trial\n0,9,0,0\n5,12,0,1\n", 3, "start_ns", "before the"),
        ("start_ns,end_ns,episode,trial\n\n", None, None, "no trial boundaries"),
    ],
)
def test_bad_boundaries_name_file_line_and_column(
    text: str, line: int | None, column: str | None, reason: str
) -> None:
    with pytest.raises(ImportDataError, match=reason) as err:
        parse_boundaries(text, path=CSV)
    assert (err.value.path, err.value.line, err.value.column) == (CSV, line, column)


def _event(name: str, **kw: object) -> SimpleNamespace:
    return SimpleNamespace(event=name, **kw)


def test_windows_from_events_pairs_begin_and_end() -> None:
    events = [
        (1, _event("trial_begin", episode=2, phase="validate")),
        (2, SimpleNamespace(data="other")),
        (3, _event("trial_aborted")),
        (5, SimpleNamespace(data=" START ")),
        (6, SimpleNamespace(data="stop")),
    ]
    a, b = windows_from_events(events, where="bag: /ev")
    assert a == TrialWindow(1, 3, episode=2, phase="validate", aborted=True)
    assert b == TrialWindow(5, 6)


@pytest.mark.parametrize(
    ("names", "reason"),
    [
        (["begin", "begin"], "while a trial is open"),
        (["end"], "without a begin"),
        (["begin"], "never ends"),
        (["other"], "no trial begin/end events"),
    ],
)
def test_bad_events_say_where_and_why(names: list[str], reason: str) -> None:
    events = [(k, _event(name)) for k, name in enumerate(names)]
    with pytest.raises(ImportDataError, match=f"^bag: /ev: .*{reason}"):
        windows_from_events(events, where="bag: /ev")


def test_cursor_places_messages_and_runs_through_empty_windows() -> None:
    w0, w1, w2, w3 = (TrialWindow(s, s + 10) for s in (0, 20, 40, 60))
    cursor = WindowCursor([w0, w1, w2, w3])
    assert cursor.advance(0) == [("begin", w0)]
    assert cursor.advance(10) == []  # the end is inside the window
    assert cursor.open == w0
    assert cursor.advance(15) == [("close", w0)]  # between windows: no trial open
    assert cursor.open is None and not cursor.exhausted
    # a message past a whole window opens and closes it on the way
    assert cursor.advance(45) == [("begin", w1), ("close", w1), ("begin", w2)]
    assert cursor.begun == 3
    assert cursor.finish() == [("close", w2), ("begin", w3), ("close", w3)]
    assert cursor.exhausted and cursor.begun == 4


def test_cursor_is_exhausted_past_the_last_window() -> None:
    w = TrialWindow(0, 10)
    cursor = WindowCursor([w])
    assert cursor.advance(11) == [("begin", w), ("close", w)]
    assert cursor.exhausted
    assert cursor.advance(12) == [] and cursor.finish() == []
