"""Hostile lengths and bombs: a one-line error with bounded memory, never an allocation.

Each crafted file claims sizes far beyond what it holds (records, index entries, chunks'
uncompressed sizes) or expands without bound (YAML aliases, a decompression bomb); reading
it must fail with one line naming the file while Python's allocations stay small.
"""

from __future__ import annotations

import io
import os
import re
import shutil
import struct
import subprocess
import sys
import textwrap
import tracemalloc
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import lz4.frame
import pytest
import zstandard
from mcap.writer import CompressionType, Writer

from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_session
from comgrasp.errors import ComgraspError, RecorderError
from comgrasp.recorder import SessionRecorder
from comgrasp.storage import mcap_records, mcap_scan
from comgrasp.storage.doctor import check_session
from comgrasp.storage.trial_file import scan_file
from test_session_reader import record_session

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


# --------------------------------------------------------------------------------------------
# Bounded memory: the peak resident set of a fresh interpreter reading hostile files

_MIB = 1 << 20
_SRC = str(Path(__file__).resolve().parents[1] / "src")
_PEAK_LINE = re.compile(r"^VmHWM:\s+(\d+) kB", re.MULTILINE)
_REPORT_PEAK = "\nprint(open('/proc/self/status').read())\n"
#: Generous: a reader's imports take 60-180 MB here; reading the files below used to take
#: 0.6-2 GB (chunks inflated whole and copied 3-4 times, files read whole).
PEAK_RSS_MB = 300
needs_proc = pytest.mark.skipif(
    not Path("/proc/self/status").is_file(), reason="peak RSS is read from /proc (Linux)"
)


def _in_child(code: str, *args: str | Path) -> tuple[int, str]:
    """Run ``code`` in a fresh interpreter: its peak resident set (MiB) and what it printed."""
    path = os.pathsep.join([_SRC, os.environ.get("PYTHONPATH", "")])
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code) + _REPORT_PEAK, *map(str, args)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": path},
        timeout=900,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    peak = _PEAK_LINE.search(proc.stdout)
    assert peak is not None, proc.stdout[-2000:]
    return int(peak.group(1)) // 1024, proc.stdout


def _frame(compression: str, head: bytes, zeros: int, *, declare: bool) -> bytes:
    """A zstd or lz4 frame inflating to ``head`` then ``zeros`` zero bytes (a few kB for
    hundreds of MB), compressed a piece at a time; ``declare``: with its content size."""
    size = len(head) + zeros
    piece = bytes(16 * _MIB)
    out = []
    if compression == "zstd":
        zobj = zstandard.ZstdCompressor(write_content_size=declare).compressobj(
            size=size if declare else -1
        )
        out.append(zobj.compress(head))
        for at in range(0, zeros, len(piece)):
            out.append(zobj.compress(piece[: min(len(piece), zeros - at)]))
        out.append(zobj.flush())
    else:
        lz = lz4.frame.LZ4FrameCompressor()
        out.append(lz.begin(source_size=size if declare else 0))
        out.append(lz.compress(head))
        for at in range(0, zeros, len(piece)):
            out.append(lz.compress(piece[: min(len(piece), zeros - at)]))
        out.append(lz.flush())
    return b"".join(out)


def _bomb_records(inflated: int) -> tuple[bytes, int]:
    """A chunk's records inflating to ``inflated`` bytes: a channel on the grasp-cloud topic
    and one message of zeros (the head, then the number of zeros that follow)."""
    topic, encoding = wk.TOPIC_CLOUD_GRASP.encode(), b"cdr"
    channel = struct.pack("<HHI", 7, 0, len(topic)) + topic
    channel += struct.pack("<I", len(encoding)) + encoding + struct.pack("<I", 0)
    head = b"\x04" + struct.pack("<Q", len(channel)) + channel
    zeros = inflated - len(head) - 9 - 22
    head += b"\x05" + struct.pack("<Q", 22 + zeros) + struct.pack("<HIQQ", 7, 0, 0, 0)
    return head, zeros


def _chunk_file(compression: str, frame: bytes, stated: int, chunks: int = 1) -> bytes:
    """An MCAP file (ours, no footer) of ``chunks`` copies of one chunk (no CRC)."""
    name = compression.encode()
    body = struct.pack("<QQQII", 0, 0, stated, 0, len(name)) + name
    body += struct.pack("<Q", len(frame)) + frame
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start(profile="ros2", library="comgrasp test")
    return buf.getvalue() + (b"\x06" + struct.pack("<Q", len(body)) + body) * chunks


def _bomb(compression: str, inflated: int, *, chunks: int = 1, stated: int | None = None) -> bytes:
    """A file of ``chunks`` chunks that each inflate to ``inflated`` bytes, every check
    passing; each states ``stated`` uncompressed bytes (default: what it inflates to)."""
    head, zeros = _bomb_records(inflated)
    frame = _frame(compression, head, zeros, declare=stated is None)
    return _chunk_file(compression, frame, inflated if stated is None else stated, chunks)


@pytest.fixture(scope="module")
def small_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_session(tmp_path_factory.mktemp("bounded") / "s", n_trials=3)


def _victim(small_session: Path, tmp_path: Path, name: str, data: bytes) -> Path:
    """A copy of the session with one of its files replaced."""
    session = Path(shutil.copytree(small_session, tmp_path / "s"))
    (session / name).write_bytes(data)
    return session


@needs_proc
def test_three_zstd_bomb_chunks_cost_doctor_little_memory(
    small_session: Path, tmp_path: Path
) -> None:
    bomb = _bomb("zstd", 200 * _MIB, chunks=3)
    assert len(bomb) < 64 * 1024  # a few kB claiming 600 MB
    session = _victim(small_session, tmp_path, "trial_000001.mcap", bomb)
    peak, out = _in_child(
        """
        import sys
        from comgrasp.storage.doctor import check_session
        report = check_session(sys.argv[1])
        print("OK" if report.ok else "DAMAGED")
        print("\\n".join(report.all_problems()))
        """,
        session,
    )
    assert peak < PEAK_RSS_MB, peak
    assert "DAMAGED" in out
    victim = str(session / "trial_000001.mcap")
    assert any(victim in line and "limit" in line for line in out.splitlines()), out


@needs_proc
@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_bomb_chunk_costs_every_reader_little_memory(
    small_session: Path, tmp_path: Path, compression: str
) -> None:
    session = _victim(small_session, tmp_path, "trial_000001.mcap", _bomb(compression, 200 * _MIB))
    peak, out = _in_child(
        """
        import sys
        from typer.testing import CliRunner
        from comgrasp.analysis import load_trials, open_session
        from comgrasp.cli import app
        from comgrasp.errors import ComgraspError
        s = open_session(sys.argv[1])
        print(s.trials.height, "rows")
        print("\\n".join(s.info()["problems"]))
        try:
            s.cloud(1, "grasp")
        except ComgraspError as err:
            print("refused:", err)
        try:  # a damaged trial file: refused unless allowed, then left out
            load_trials([sys.argv[1]])
        except ComgraspError as err:
            print("refused:", err)
        load_trials([sys.argv[1]], allow_damaged=True)
        result = CliRunner().invoke(app, ["info", "--json", sys.argv[1]])
        print("info exit", result.exit_code)
        """,
        session,
    )
    assert peak < PEAK_RSS_MB, peak
    victim = str(session / "trial_000001.mcap")
    assert "3 rows" in out and "info exit 1" in out  # it lists the problem
    assert any(victim in line and "limit" in line for line in out.splitlines()), out


@needs_proc
@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_chunk_inflating_to_300_mb_streams_and_a_lowered_budget_stops_it(
    tmp_path: Path, compression: str
) -> None:
    """Under a budget raised to let it through, a 300 MB chunk is checked as it streams and
    dropped (never held); a lowered inflation budget refuses it before it inflates."""
    path = tmp_path / "trial_000000.mcap"
    path.write_bytes(_bomb(compression, 300 * _MIB))
    peak, out = _in_child(
        """
        import sys
        from comgrasp.storage.mcap_records import Budget
        from comgrasp.storage.trial_file import scan_file
        mib = 1 << 20
        scan = scan_file(sys.argv[1], budget=Budget(payload_bytes=512 * mib))
        print("through:", scan.message_total, len(scan.messages), scan.stop_reason)
        low = Budget(payload_bytes=512 * mib, inflated_bytes=100 * mib)
        print("lowered:", scan_file(sys.argv[1], budget=low).problems()[0])
        """,
        path,
    )
    assert peak < 200, peak  # the chunk (300 MB) was never held
    assert "through: 1 0 truncated" in out  # verified, counted, dropped; the file has no footer
    lowered = next(line for line in out.splitlines() if line.startswith("lowered:"))
    assert str(path) in lowered and "inflated" in lowered and "104857600-byte limit" in lowered


@needs_proc
@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_chunk_stating_4_mib_that_inflates_to_300_mb_is_stopped_at_its_size(
    tmp_path: Path, compression: str
) -> None:
    path = tmp_path / "trial_000000.mcap"
    path.write_bytes(_bomb(compression, 300 * _MIB, stated=4 * _MIB))
    peak, out = _in_child(
        """
        import sys
        from comgrasp.storage.mcap_records import Budget
        from comgrasp.storage.trial_file import scan_file
        scan = scan_file(sys.argv[1], budget=Budget(payload_bytes=8 << 20))
        print(scan.problems()[0])
        """,
        path,
    )
    assert peak < 200, peak
    assert str(path) in out and "chunk record at inner offset" in out  # its message overruns


@needs_proc
def test_a_512_mib_file_is_scanned_in_pieces_not_read_whole(
    small_session: Path, tmp_path: Path
) -> None:
    """A trial file of a good start and a 512 MiB sparse tail (no disk taken)."""
    session = _victim(small_session, tmp_path, "trial_000001.mcap", b"")
    good = (small_session / "trial_000001.mcap").read_bytes()
    with (session / "trial_000001.mcap").open("wb") as stream:
        stream.write(good[: len(good) // 2])
        stream.truncate(512 * _MIB)
    peak, out = _in_child(
        """
        import sys
        from comgrasp.analysis import open_session
        from comgrasp.storage.doctor import check_session
        print(open_session(sys.argv[1]).trials.height, "rows")
        print("OK" if check_session(sys.argv[1]).ok else "DAMAGED")
        """,
        session,
    )
    assert peak < PEAK_RSS_MB, peak
    assert "3 rows" in out and "DAMAGED" in out


def test_a_scan_holds_no_messages_unless_asked(small_session: Path) -> None:
    path = small_session / "trial_000000.mcap"
    scan = scan_file(path)
    assert scan.ok and scan.message_total > 0 and scan.messages == []
    assert sum(scan.message_counts().values()) == scan.message_total
    kept = scan_file(path, keep_messages=True)
    assert len(kept.messages) == scan.message_total
    assert scan.time_range_ns() == (
        min(m.log_time_ns for m in kept.messages),
        max(m.log_time_ns for m in kept.messages),
    )


def test_a_lowered_budget_refuses_holding_more_in_one_line(small_session: Path) -> None:
    from comgrasp.errors import SessionError
    from comgrasp.storage.mcap_records import Budget
    from comgrasp.storage.trial_file import TrialFile

    path = small_session / "trial_000000.mcap"
    tf = TrialFile(path, trial=0, budget=Budget(payload_bytes=1024))
    with pytest.raises(SessionError) as err:
        list(tf.iter_raw([wk.TOPIC_CLOUD_GRASP]))
    text = str(err.value)
    assert str(path) in text and "1024-byte limit" in text and len(text.splitlines()) == 1
    assert len(list(TrialFile(path, trial=0).iter_raw([wk.TOPIC_CLOUD_GRASP]))) == 1


def test_a_zstd_frame_asking_for_a_window_past_the_budget_is_refused() -> None:
    """A decompressor allocates the window a frame asks for: no more than the budget allows."""
    head, zeros = _bomb_records(_MIB)
    params = zstandard.ZstdCompressionParameters(window_log=25, write_content_size=False)
    stream = zstandard.ZstdCompressor(compression_params=params).compressobj()
    frame = stream.compress(head + bytes(zeros)) + stream.flush()  # asks for a 32 MiB window
    assert zstandard.get_frame_parameters(frame).window_size == 32 * _MIB
    data = _chunk_file("zstd", frame, _MIB)
    scan = mcap_scan.scan_bytes(data, budget=mcap_records.Budget(payload_bytes=8 * _MIB))
    assert "zstd chunk does not decompress" in scan.stop_reason, scan.stop_reason
    assert mcap_scan.scan_bytes(data).stop_reason.startswith("truncated")  # 64 MiB: allowed


def test_an_over_long_trials_jsonl_line_is_named_not_session_ok(
    small_session: Path, tmp_path: Path
) -> None:
    """One 3 MiB line with no newline (it looks torn): never read whole, never "ok"."""
    session = _victim(small_session, tmp_path, "trials.jsonl", b'{"file": "' + b"x" * 3 * _MIB)
    report = check_session(session)
    index = str(session / "trials.jsonl")
    assert not report.ok
    assert any(index in p and "1048576-byte limit" in p for p in report.problems), report.problems
    opened = open_session(session)
    assert opened.trials.height == 3
    assert any(index in p and "limit" in p for p in opened.problems)


def test_an_oversized_metadata_yaml_is_named_before_it_is_parsed(
    small_session: Path, tmp_path: Path
) -> None:
    meta = (small_session / "metadata.yaml").read_bytes()
    padded = b"# " + b"x" * (9 * _MIB) + b"\n" + meta  # valid YAML, over the size limit
    session = _victim(small_session, tmp_path, "metadata.yaml", padded)
    report = check_session(session)
    where = str(session / "metadata.yaml")
    assert not report.ok
    assert any(where in p and "8388608-byte limit" in p for p in report.problems), report.problems
    opened = open_session(session)
    assert opened.trials.height == 3
    assert any(where in p and "limit" in p for p in opened.problems)


def test_a_scan_keeps_attachments_as_places_and_reads_them_again(
    small_session: Path, tmp_path: Path
) -> None:
    from comgrasp.storage.trial_file import TrialFile
    from test_session_reader import MESH

    data = (small_session / "trial_000000.mcap").read_bytes()
    cut = tmp_path / "trial_000000.mcap.partial"
    cut.write_bytes(data[: len(data) - 200])  # summary and footer gone: salvaged by a scan
    tf = TrialFile(cut, trial=0)
    assert tf.scan is not None and [a.name for a in tf.scan.attachments] == ["mesh/bar_a.stl"]
    assert not hasattr(tf.scan.attachments[0], "data")  # the scan holds no payload
    assert tf.attachments()["mesh/bar_a.stl"].data == MESH
