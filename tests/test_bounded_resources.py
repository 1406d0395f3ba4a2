"""Hostile lengths and bombs: a one-line error with bounded memory, never an allocation.

Each crafted file claims sizes far beyond what it holds (records, index entries, chunks'
uncompressed sizes) or expands without bound (YAML aliases, a decompression bomb); reading
it must fail with one line naming the file while Python's allocations stay small.
"""

from __future__ import annotations

import io
import struct
import tracemalloc
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import lz4.frame
import pytest
from mcap.writer import CompressionType, Writer

from comgrasp.analysis.session import open_session
from comgrasp.errors import ComgraspError, RecorderError
from comgrasp.recorder import SessionRecorder
from comgrasp.storage import mcap_scan
from comgrasp.storage.doctor import check_session
from comgrasp.storage.trial_file import scan_file

TIB = 1 << 40
#: Peak Python allocation allowed while refusing a crafted file.
PEAK_LIMIT = 64 * 1024 * 1024


def _peak(action: Callable[[], Any]) -> tuple[Any, int]:
    tracemalloc.start()
    try:
        result = action()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return result, peak


def _write(compression: CompressionType, *, crcs: bool = True) -> bytes:
    buf = io.BytesIO()
    writer = Writer(buf, chunk_size=1024, compression=compression, enable_crcs=crcs)
    writer.start(profile="", library="test")
    cid = writer.register_channel("/t", "raw", 0)
    for i in range(6):
        writer.add_message(cid, i, b"x" * 200, i, i)
    writer.add_metadata("note", {"k": "v"})
    writer.finish()  # type: ignore[no-untyped-call]
    return buf.getvalue()


def _records(data: bytes, start: int, end: int) -> Iterator[tuple[int, int]]:
    pos = start
    while pos < end:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        yield pos, opcode
        pos += 9 + length


def _summary_start(data: bytes) -> int:
    (start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)
    return int(start)


def _chunk_index_field(data: bytes, name: str) -> list[int]:
    """Byte offsets of one field of every chunk index record in the summary."""
    out = []
    for pos, opcode in _records(data, _summary_start(data), len(data) - 8 - 29):
        if opcode != 0x08:
            continue
        at = pos + 9 + 8 + 8
        if name == "chunk_length":
            out.append(at + 8)
            continue
        at += 16
        (map_len,) = struct.unpack_from("<I", data, at)
        at += 4 + map_len + 8
        (comp_len,) = struct.unpack_from("<I", data, at)
        at += 4 + comp_len
        out.append(at + 8)  # uncompressed_size follows compressed_size
    return out


def _first_chunk(data: bytes) -> int:
    return next(pos for pos, op in _records(data, 8, _summary_start(data)) if op == 0x06)


def _one_line_session_error(path: Path) -> str:
    with pytest.raises(ComgraspError) as err:
        s = open_session(path)
        list(s.trial_file(0).iter_raw())
        if s.problems:  # salvaged: the damage is listed, not raised
            raise ComgraspError(s.problems[-1])
    text = str(err.value)
    assert len(text.splitlines()) == 1
    return text


def test_a_zstd_chunk_claiming_a_tebibyte_is_refused(tmp_path: Path) -> None:
    data = bytearray(_write(CompressionType.ZSTD))
    chunk = _first_chunk(bytes(data))
    struct.pack_into("<Q", data, chunk + 9 + 16, TIB)
    for at in _chunk_index_field(bytes(data), "uncompressed_size"):
        struct.pack_into("<Q", data, at, TIB)
    path = tmp_path / "trial_000000.mcap"
    path.write_bytes(bytes(data))
    scan, peak = _peak(lambda: scan_file(path))
    assert "limit" in scan.stop_reason and peak < PEAK_LIMIT
    text, peak = _peak(lambda: _one_line_session_error(path))
    assert peak < PEAK_LIMIT and str(path) in text


def test_an_lz4_bomb_inflating_past_its_stated_size_is_refused(tmp_path: Path) -> None:
    data = bytearray(_write(CompressionType.LZ4))
    chunk = _first_chunk(bytes(data))
    (stated,) = struct.unpack_from("<Q", data, chunk + 9 + 16)
    bomb = lz4.frame.compress(bytes(200 * 1024 * 1024))  # ~0.8 MB inflating to 200 MB
    # rebuild the chunk record around the bomb, same stated sizes
    (length,) = struct.unpack_from("<Q", data, chunk + 1)
    header = bytes(data[chunk + 9 : chunk + 9 + 8 + 8 + 8 + 4 + 4 + 3])
    body = header + struct.pack("<Q", len(bomb)) + bomb
    crafted = bytes(data[: chunk + 1]) + struct.pack("<Q", len(body)) + body
    crafted += bytes(data[chunk + 9 + length :])
    scan, peak = _peak(lambda: mcap_scan.scan_bytes(crafted))
    assert scan.stop_offset == chunk and "lz4" in scan.stop_reason, scan.stop_reason
    assert peak < PEAK_LIMIT and stated < 10_000


@pytest.mark.parametrize("field", ["chunk_length"])
def test_an_index_entry_claiming_a_tebibyte_is_refused(tmp_path: Path, field: str) -> None:
    data = bytearray(_write(CompressionType.NONE, crcs=False))  # no summary CRC to fix up
    for at in _chunk_index_field(bytes(data), field):
        struct.pack_into("<Q", data, at, TIB)
    path = tmp_path / "trial_000000.mcap"
    path.write_bytes(bytes(data))
    text, peak = _peak(lambda: _one_line_session_error(path))
    assert "overruns the file" in text and peak < PEAK_LIMIT


def test_a_metadata_index_claiming_a_tebibyte_is_refused(tmp_path: Path) -> None:
    data = bytearray(_write(CompressionType.NONE, crcs=False))
    for pos, opcode in _records(bytes(data), _summary_start(bytes(data)), len(data) - 37):
        if opcode == 0x0D:  # metadata index: offset, length, name
            struct.pack_into("<Q", data, pos + 9 + 8, TIB)
    path = tmp_path / "trial_000000.mcap"
    path.write_bytes(bytes(data))

    def read() -> str:
        with pytest.raises(ComgraspError) as err:
            open_session(path).trial_file(0).metadata_record("note")
        return str(err.value)

    text, peak = _peak(read)
    assert "overruns the file" in text and len(text.splitlines()) == 1 and peak < PEAK_LIMIT


def test_a_record_claiming_two_gigabytes_is_refused(tmp_path: Path) -> None:
    data = bytearray(_write(CompressionType.NONE))
    for pos, opcode in _records(bytes(data), 8, _summary_start(bytes(data))):
        if opcode == 0x0C:  # the metadata record
            struct.pack_into("<Q", data, pos + 1, 2 << 30)
    session = tmp_path / "s"
    session.mkdir()
    (session / "trial_000000.mcap").write_bytes(bytes(data))
    report, peak = _peak(lambda: check_session(session))
    assert not report.ok and peak < PEAK_LIMIT
    assert any("overruns the file" in p for p in report.all_problems())


BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [{', '.join([f'*{chr(97 + i)}'] * 9)}]\n" for i in range(9)
)


def test_a_yaml_alias_bomb_in_metadata_yaml_is_refused(tmp_path: Path) -> None:
    session = tmp_path / "s"
    with SessionRecorder(session, config={"seed": 1}) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        rec.end_trial(stamp_ns=2)
    (session / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  custom: 1\n" + BOMB, encoding="utf-8"
    )
    report, peak = _peak(lambda: check_session(session))
    assert any("aliases" in p for p in report.problems) and peak < PEAK_LIMIT
    opened, peak = _peak(lambda: open_session(session))
    assert any("metadata.yaml" in p for p in opened.problems) and peak < PEAK_LIMIT
    with pytest.raises(RecorderError, match="aliases"):
        SessionRecorder(session, config={"seed": 1}, resume=True)
