"""The damage oracle: no single change to a session makes a reading command silently different.

The contract (docs/session-format.md, "Damaged sessions"): for any one change to a session
(a flipped bit anywhere in any of its files, a cut, a deleted file, an extra file) every
reading command (``info``, ``trials``, ``summary``, ``replay stability``, ``replay learning``,
``com``, ``audit``, ``ablate``, ``report``, and the Python API ``load_trials`` +
``summarize``) prints exactly what it prints for the intact session, or names the changed
file and its trial in a ``problem:`` line and exits non-zero; with ``--allow-damaged`` it
then gives exactly the output of the intact session without the named trials' files, and
says which trials it left out. Never a traceback, never a different number without a note.

One small session (2 episodes, 5 trials, 106 x 60 clouds that the replay measures, an
invalid candidate, a CoM in the object record, an ownership mark) is recorded once; each
command's intact output is computed in-process (tests/damage_oracle.py). Then 1,014 seeded
changes: per trial file 130 bit flips (half at record heads) and 22 cuts (x 5 files); per
text file (metadata.yaml, trials.jsonl) 90 flips of any bit and 16 cuts, and one edit
putting rich markup ``[/x]`` into a printed field; 20 flips and 5 cuts of the mark; each of
the 8 files deleted; 7 extra files (a user's notes, a stale lock, a crash's ``.partial`` and
``metadata.yaml.tmp``, a copied trial file, an orphan, a foreign ``doctor_report.json``).

The cheap commands (info, trials, summary, replay learning, com, audit, the Python API) run
on every change: 7,098 runs. The costly ones on a seeded subset per file kind (10 kinds):
replay stability on 10 per kind (95 changes), ablate (a one-value stability sweep, so it
re-measures) on 6 (60), report on 2 (20; its figures compared by what they draw, not
rasterized). A refused run is re-run with ``--allow-damaged`` for the first change of each
command, file kind and named trials, and for a seeded 10% of the others. Two worker
processes share the work: about 150 s of CPU, 80 s on two idle cores (2 min while other
work shares them).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from comgrasp import wellknown as wk
from comgrasp.storage.trial_file import TrialFile
from damage_oracle import (
    ALLOWED,
    API,
    COMMANDS,
    EDIT,
    FLIP,
    IDENTICAL,
    KIND_DELETED,
    KIND_EXTRA,
    MARK_FILE,
    NAMED,
    TRUNCATE,
    Change,
    Oracle,
    Tally,
    draw_changes,
    mcap_records,
    record_session,
    run_oracle,
)

# about 80 s of 2 cores: CI runs it; a machine busy with other work may need more
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

#: Changes per file kind each costly command runs on.
COSTLY_PER_KIND = {"replay stability": 10, "ablate": 6, "report": 2}
CHEAP = [c.name for c in COMMANDS if not c.costly]


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_session(tmp_path_factory.mktemp("oracle") / "sess")


@pytest.fixture(scope="module")
def pristine(session: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(session.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def tally(
    session: Path, pristine: dict[str, bytes], tmp_path_factory: pytest.TempPathFactory
) -> Tally:
    workers = min(2, os.cpu_count() or 1)
    root = tmp_path_factory.mktemp("oracle-runs")
    return run_oracle(root, session, draw_changes(pristine), COSTLY_PER_KIND, workers=workers)


def test_a_thousand_changes_of_every_file_kind(tally: Tally, pristine: dict[str, bytes]) -> None:
    assert not tally.baseline, tally.baseline  # the intact session runs clean everywhere
    assert sum(tally.cases.values()) >= 1000
    kinds = {*pristine, KIND_DELETED, KIND_EXTRA}
    assert set(tally.cases) == kinds and MARK_FILE in kinds
    assert all(tally.runs_of(name) == sum(tally.cases.values()) for name in CHEAP)
    for name, per_kind in COSTLY_PER_KIND.items():
        assert tally.runs_of(name) >= per_kind * (len(kinds) - 2), name


def test_no_silent_difference_no_traceback_no_hang(tally: Tally) -> None:
    lines = [v.line() for v in tally.failures]
    assert not lines, f"{len(lines)} failures:\n" + "\n".join(lines[:40]) + "\n" + tally.table()


def test_the_oracle_sees_every_kind_of_answer(tally: Tally) -> None:
    """Not vacuous: changes the CRCs cover are named, others (padding the format ignores,
    bytes no command reads, the mark, a stranger's file) change nothing, and every
    command that takes --allow-damaged was checked with it."""
    for name in (*CHEAP, *COSTLY_PER_KIND):
        assert tally.by_command[(name, IDENTICAL)] > 0, name
        named = tally.by_command[(name, NAMED)] + tally.by_command[(name, ALLOWED)]
        assert named > 0, name
        if name != "info":
            assert tally.by_command[(name, ALLOWED)] > 0, name
    assert tally.runs[(MARK_FILE, IDENTICAL)] == sum(
        n for (kind, _), n in tally.runs.items() if kind == MARK_FILE
    )


# The cases the oracle first found, each kept as a quick check -------------------------------


@pytest.fixture(scope="module")
def oracle(session: Path, tmp_path_factory: pytest.TempPathFactory) -> Oracle:
    names = ("info", "summary", "trials", API, "replay stability")
    picked = [c for c in COMMANDS if c.name in names]
    return Oracle(tmp_path_factory.mktemp("oracle-cases"), session, picked, allowed_share=1.0)


def _candidates_chunk_byte(path: Path) -> int:
    """A byte inside the compressed data of the chunk holding a file's candidate set."""
    tf = TrialFile(path)
    (cid,) = (i for i, ch in tf.channels.items() if ch.topic == wk.TOPIC_CANDIDATES)
    (chunk,) = (c for c in tf.chunk_indexes if cid in c.message_index_offsets)
    return int(chunk.chunk_start_offset + chunk.chunk_length - chunk.compressed_size // 2)


def _categories(oracle: Oracle, change: Change) -> dict[str, str]:
    verdicts = oracle.check(change, oracle.commands)
    return {v.command: v.category + (f": {v.detail}" if v.detail else "") for v in verdicts}


def test_a_bad_chunk_in_an_episodes_first_file_names_that_trial(oracle: Oracle) -> None:
    """Its index row is intact, its file is not: the trial is named and refused. The
    episode's candidate set is then read from the episode's next file, so with
    --allow-damaged the invalid action 4 is still listed (it once vanished with the set)."""
    first = "trial_000000.mcap"
    change = Change(FLIP, first, _candidates_chunk_byte(oracle.session / first), 3)
    got = _categories(oracle, change)
    assert got["summary"] == ALLOWED and got["trials"] == ALLOWED and got[API] == ALLOWED, got
    change.apply(oracle.session, oracle.pristine)
    try:
        allowed = oracle.runner.run(COMMANDS[2], allow=True)
    finally:
        change.undo(oracle.session, oracle.pristine)
    assert "invalid (reach), not executed: 4" in allowed.stdout
    assert "a* = 2;" in allowed.stdout and "sess trial 0 (trial_000000.mcap)" in allowed.stdout


def test_a_file_that_cannot_be_opened_is_named_not_left_out(oracle: Oracle) -> None:
    """Its row is intact in trials.jsonl; the trial is damaged all the same, never dropped
    without a word."""
    for at in (0, 100, 2929):
        got = _categories(oracle, Change(TRUNCATE, "trial_000002.mcap", at))
        assert got["summary"] == ALLOWED and got["info"] == NAMED, (at, got)


def test_one_flipped_byte_in_a_text_file_is_a_problem_line(
    oracle: Oracle, pristine: dict[str, bytes]
) -> None:
    """A flipped high bit is no longer UTF-8; metadata.yaml cut after its top key is no
    mapping: a problem line from info, and the trials read from their own files."""
    meta = pristine["metadata.yaml"]
    changes = [
        Change(FLIP, "metadata.yaml", 277, 7),
        Change(TRUNCATE, "metadata.yaml", meta.index(b"\n") + 1),
        Change(FLIP, "trials.jsonl", 300, 7),
    ]
    for change in changes:
        got = _categories(oracle, change)
        assert got["info"] == NAMED and got["summary"] == IDENTICAL, (change.label, got)


def test_rich_markup_in_a_file_is_printed_as_text(oracle: Oracle) -> None:
    (edit,) = (c for c in draw_changes(oracle.pristine) if c.kind == EDIT and "CRC" in c.note)
    assert _categories(oracle, edit)["info"] == NAMED
    edit.apply(oracle.session, oracle.pristine)
    try:
        shown = oracle.runner.run(COMMANDS[0])
    finally:
        edit.undo(oracle.session, oracle.pristine)
    assert "(stored [/x], computed" in shown.stdout


def test_a_copied_trial_file_is_named_not_counted_twice(
    oracle: Oracle, pristine: dict[str, bytes]
) -> None:
    copy = Change("extra", "trial_000009.mcap", data=pristine["trial_000004.mcap"])
    got = _categories(oracle, copy)
    assert got["summary"] == ALLOWED and got[API] == ALLOWED, got


def test_bytes_no_reader_needs_change_nothing(oracle: Oracle, pristine: dict[str, bytes]) -> None:
    """The reader goes through the summary's chunk indexes, never through the message index
    records after each chunk (doctor checks them, through the data section's CRC): a flip
    there leaves every output as it was, the re-measured one included."""
    name = "trial_000003.mcap"
    data = pristine[name]
    heads = [r for r in mcap_records(data) if data[r] == 0x07]  # MessageIndex
    assert len(heads) > 3
    for head in heads[:3]:
        got = _categories(oracle, Change(FLIP, name, head + 12, 2))
        assert set(got.values()) == {IDENTICAL}, got
