"""Fault injection with a fixed budget: zero silent wrong values.

One small recorded session is damaged in every way a disk, a crash or a careless copy can:
cut at every record boundary of a trial file (and inside each record), one byte flipped at
positions drawn by a seeded generator over every region (chunks, headers, metadata records,
message indexes, summary, footer, ``trials.jsonl``, ``metadata.yaml``). After each fault:

- ``doctor`` reports damage whenever the bytes' meaning changed;
- the reader either refuses with a typed error or returns values that equal the recorded
  ones (or are null/NaN, i.e. flagged as unknown) - never a different number;
- every message it still returns is one that was recorded, byte for byte.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from comgrasp.dataset.session import open_session
from comgrasp.errors import ComgraspError
from comgrasp.storage import layout
from comgrasp.storage.doctor import check_session
from test_session_reader import record_session

pytestmark = pytest.mark.slow  # ~15 s of CPU in all: CI runs it

#: Byte flips drawn per region (fixed budget; the whole file keeps well under a minute).
FLIPS_PER_TRIAL_FILE = 120
FLIPS_PER_TEXT_FILE = 40
VALUE_COLUMNS = (
    "trial",
    "episode",
    "action",
    "reward",
    "q_before",
    "q_after",
    "epsilon",
    "delta_theta_deg",
    "delta_z_m",
    "n_lift",
    "start_ns",
    "end_ns",
)
VICTIM = "trial_000001.mcap"


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_session(tmp_path_factory.mktemp("faults") / "s", n_trials=3, chunk_size=2048)


@pytest.fixture(scope="module")
def reference(original: Path) -> dict[str, Any]:
    s = open_session(original)
    rows = {r["trial"]: r for r in s.trials.iter_rows(named=True)}
    raw = {(ch.topic, m.log_time_ns, m.data) for t in rows for ch, m in s.trial_file(t).iter_raw()}
    return {"rows": rows, "raw": raw}


def _records(data: bytes) -> Iterator[int]:
    """Offsets of the top-level records of an intact MCAP file."""
    pos = 8
    while pos < len(data) - 8:
        yield pos
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        pos += 9 + length


def _same(a: Any, b: Any) -> bool:
    if isinstance(b, float) and math.isnan(b):
        return a is None or (isinstance(a, float) and math.isnan(a))
    return bool(a == b)


def _wrong_values(session: Path, reference: dict[str, Any]) -> list[str]:
    """Values the reader returns that differ from the recorded ones (null/NaN = unknown)."""
    try:
        s = open_session(session)
        rows = list(s.trials.iter_rows(named=True))
        wrong = []
        for row in rows:
            ref = reference["rows"].get(row["trial"])
            if ref is None:
                wrong.append(f"unknown trial {row['trial']}")
                continue
            for col in VALUE_COLUMNS:
                value = row[col]
                if value is None or (isinstance(value, float) and math.isnan(value)):
                    continue
                if not _same(value, ref[col]):
                    wrong.append(f"trial {row['trial']} {col}: {value!r} != {ref[col]!r}")
            try:
                for ch, m in s.trial_file(row["trial"]).iter_raw():
                    if (ch.topic, m.log_time_ns, m.data) not in reference["raw"]:
                        wrong.append(f"trial {row['trial']}: message on {ch.topic} not recorded")
            except ComgraspError:
                pass  # refused: not silent
    except ComgraspError:
        return []  # refused as a whole: not silent
    return wrong


def _fault(original: Path, tmp_path: Path, name: str, data: bytes) -> Path:
    session = tmp_path / "s"
    if session.exists():
        shutil.rmtree(session)
    shutil.copytree(original, session)
    (session / name).write_bytes(data)
    return session


def test_truncation_at_every_record_boundary(
    original: Path, reference: dict[str, Any], tmp_path: Path
) -> None:
    data = (original / VICTIM).read_bytes()
    cuts = sorted({c for r in _records(data) for c in (r, r + 5)} | {len(data) - 3})
    assert len(cuts) > 20
    for cut in cuts:
        session = _fault(original, tmp_path, VICTIM, data[:cut])
        report = check_session(session)
        assert not report.ok, cut
        assert _wrong_values(session, reference) == [], cut


@pytest.mark.parametrize("victim", [VICTIM, "trial_000000.mcap"])
def test_single_byte_flips_in_a_trial_file(
    original: Path, reference: dict[str, Any], tmp_path: Path, victim: str
) -> None:
    data = (original / victim).read_bytes()
    rng = np.random.default_rng([16, len(data)])
    starts = list(_records(data))
    # every record's first bytes (opcode, length) plus positions drawn over the whole file
    positions = {r + k for r in starts for k in (0, 1, 9)} | {len(data) - 1, 0}
    positions |= set(rng.integers(0, len(data), FLIPS_PER_TRIAL_FILE).tolist())
    for at in sorted(positions):
        flipped = bytearray(data)
        flipped[at] ^= 1 << int(rng.integers(0, 8))
        session = _fault(original, tmp_path, victim, bytes(flipped))
        assert not check_session(session).ok, at  # every byte of a trial file is covered
        assert _wrong_values(session, reference) == [], at


def _meaning_changed(name: str, old: bytes, new: bytes) -> bool:
    try:
        if name == layout.TRIAL_INDEX_FILE:
            parse = [json.loads(line) for line in new.decode().splitlines() if line]
            base = [json.loads(line) for line in old.decode().splitlines() if line]
            strip = [{k: v for k, v in e.items() if k != "crc32"} for e in parse]
            return strip != [{k: v for k, v in e.items() if k != "crc32"} for e in base]
        return bool(yaml.safe_load(new) != yaml.safe_load(old))
    except (ValueError, yaml.YAMLError, AttributeError, TypeError):
        return True


@pytest.mark.parametrize("name", [layout.TRIAL_INDEX_FILE, "metadata.yaml"])
def test_single_byte_flips_in_the_session_text_files(
    original: Path, reference: dict[str, Any], tmp_path: Path, name: str
) -> None:
    data = (original / name).read_bytes()
    rng = np.random.default_rng([16, 2, len(data)])
    for at in sorted(set(rng.integers(0, len(data) - 1, FLIPS_PER_TEXT_FILE).tolist())):
        flipped = bytearray(data)
        flipped[at] ^= 1 << int(rng.integers(0, 7))  # stays ASCII
        session = _fault(original, tmp_path, name, bytes(flipped))
        if _meaning_changed(name, data, bytes(flipped)):
            assert not check_session(session).ok, (at, bytes(flipped[at - 20 : at + 20]))
        assert _wrong_values(session, reference) == [], at


def _digit_of_every_field(data: bytes) -> Iterator[tuple[str, int]]:
    """(record.key:field, offset of one digit) for each field of each metadata record."""
    for start in _records(data):
        if data[start] != 0x0C:  # Metadata
            continue
        pos = start + 9
        (n,) = struct.unpack_from("<I", data, pos)
        name = data[pos + 4 : pos + 4 + n].decode()
        pos += 4 + n
        (size,) = struct.unpack_from("<I", data, pos)
        pos, end = pos + 4, pos + 4 + size
        while pos < end:
            (n,) = struct.unpack_from("<I", data, pos)
            key = data[pos + 4 : pos + 4 + n].decode()
            pos += 4 + n
            (n,) = struct.unpack_from("<I", data, pos)
            value, at = data[pos + 4 : pos + 4 + n], pos + 4
            pos = at + n
            fields = list(re.finditer(rb'"(\w+)":-?(\d)', value))  # the JSON copy's fields
            for m in fields or list(re.finditer(rb"\d", value))[:1]:
                field = m.group(1).decode() if fields else key
                yield f"{name}.{key}:{field}", at + m.start(m.lastindex or 0)


def _flip_digit(data: bytes, at: int) -> bytes:
    out = bytearray(data)
    out[at] = ord("0") + (out[at] - ord("0") + 1) % 10
    return bytes(out)


def test_one_changed_digit_in_every_record_field_is_noticed(
    original: Path, reference: dict[str, Any], tmp_path: Path
) -> None:
    """Each field of each metadata record and of a trials.jsonl line, one digit changed:
    doctor calls it damaged, the reader says so and returns no changed value.

    The first trial file is the victim: the reader takes the session records from it (a
    changed copy in a later file is one the reader never needs; doctor still names it).
    """
    first = "trial_000000.mcap"
    cases = [
        (first, where, at) for where, at in _digit_of_every_field((original / first).read_bytes())
    ]
    line = (original / layout.TRIAL_INDEX_FILE).read_bytes()
    cases += [
        (layout.TRIAL_INDEX_FILE, m.group(1).decode(), m.start(2))
        for m in re.finditer(rb'(\w+)\\?":\s?"?-?(\d)', line[: line.index(b"\n")])
    ]
    assert len(cases) > 60
    for name, where, at in cases:
        session = _fault(original, tmp_path, name, _flip_digit((original / name).read_bytes(), at))
        assert not check_session(session).ok, where
        assert open_session(session).problems, where
        assert _wrong_values(session, reference) == [], where
