"""Salvage and corruption: truncated files give a clean prefix; flipped bytes give typed errors."""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_session
from comgrasp.errors import SessionError
from comgrasp.msgs import schema_text, typestore
from comgrasp.storage import mcap_scan
from comgrasp.storage.doctor import REPORT_FILE, check_session, recover_session
from comgrasp.storage.trial_file import scan_file
from test_session_reader import grasp_cloud, record_session


def write_plain_mcap(compression: CompressionType, *, n: int = 40, chunk_size: int = 512) -> bytes:
    """An MCAP written with mcap's own Writer: trial events on one topic, TF on another."""
    store = typestore()
    buf = io.BytesIO()
    writer = Writer(buf, chunk_size=chunk_size, compression=compression)
    writer.start(profile=wk.PROFILE, library="test")
    ids = {}
    for topic, typename in (
        (wk.TOPIC_TRIAL_EVENT, wk.TYPE_TRIAL_EVENT),
        (wk.TOPIC_TF, wk.TYPE_TFMESSAGE),
    ):
        sid = writer.register_schema(typename, wk.SCHEMA_ENCODING, schema_text(typename).encode())
        ids[topic] = writer.register_channel(topic, wk.MESSAGE_ENCODING, sid)
    event_type = store.types[wk.TYPE_TRIAL_EVENT]
    header_type = store.types["std_msgs/msg/Header"]
    time_type = store.types["builtin_interfaces/msg/Time"]
    tf_type = store.types[wk.TYPE_TFMESSAGE]
    for i in range(n):
        header = header_type(stamp=time_type(sec=i, nanosec=0), frame_id="")
        event = event_type(
            header=header, episode=0, trial=i, phase="train", event="x", detail="d" * i
        )
        data = store.serialize_cdr(event, wk.TYPE_TRIAL_EVENT)
        writer.add_message(ids[wk.TOPIC_TRIAL_EVENT], i * 10, bytes(data), i * 10, i)
        if i % 4 == 0:
            tf = store.serialize_cdr(tf_type(transforms=[]), wk.TYPE_TFMESSAGE)
            writer.add_message(ids[wk.TOPIC_TF], i * 10 + 1, bytes(tf), i * 10 + 1, i)
    writer.add_metadata("comgrasp.config", {"json": "{}"})
    writer.add_attachment(5, 5, "mesh/a.stl", "model/stl", b"solid a\nendsolid a\n")
    writer.finish()  # type: ignore[no-untyped-call]
    return buf.getvalue()


def _payloads(scan: mcap_scan.ScanResult) -> list[tuple[int, bytes]]:
    return [(m.log_time_ns, m.data) for m in scan.messages]


@pytest.mark.parametrize(
    "compression", [CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD]
)
def test_scan_of_a_whole_file_matches_mcaps_reader(compression: CompressionType) -> None:
    data = write_plain_mcap(compression)
    scan = mcap_scan.scan_bytes(data)
    assert scan.ok, scan.problems()
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    expected = [(m.log_time, m.data) for _, _, m in reader.iter_messages(log_time_order=False)]
    assert _payloads(scan) == expected
    assert scan.message_counts() == {wk.TOPIC_TRIAL_EVENT: 40, wk.TOPIC_TF: 10}
    assert [a.name for a in scan.attachments] == ["mesh/a.stl"]
    assert [m.name for m in scan.metadata] == ["comgrasp.config"]


@pytest.mark.parametrize(
    "compression", [CompressionType.NONE, CompressionType.LZ4, CompressionType.ZSTD]
)
def test_truncation_at_every_offset_salvages_a_clean_prefix(compression: CompressionType) -> None:
    data = write_plain_mcap(compression)
    full = _payloads(mcap_scan.scan_bytes(data))
    n_chunks = len(mcap_scan.scan_bytes(data).chunks)
    assert n_chunks > 3
    seen_lengths = set()
    for cut in range(0, len(data) - 1, 7):
        scan = mcap_scan.scan_bytes(data[:cut], "cut.mcap")
        got = _payloads(scan)
        assert got == full[: len(got)], f"salvage at cut {cut} is not a prefix"
        assert not scan.complete
        assert scan.stop_offset is not None and scan.stop_offset <= cut
        assert scan.lost is not None and scan.lost.bytes_lost == cut - scan.stop_offset
        assert "truncated" in scan.stop_reason or cut < 8
        seen_lengths.add(len(got))
    assert len(seen_lengths) > n_chunks // 2  # prefixes grow chunk by chunk


def test_truncated_uncompressed_chunk_says_which_messages_are_lost() -> None:
    data = write_plain_mcap(CompressionType.NONE, chunk_size=4096)
    scan = mcap_scan.scan_bytes(data)
    chunk = scan.chunks[0]
    cut = mcap_scan.scan_bytes(data[: chunk.offset + chunk.record_length // 2])
    assert cut.messages == []
    assert cut.lost is not None
    assert cut.lost.messages_by_topic[wk.TOPIC_TRIAL_EVENT] > 0
    assert "at least" in cut.lost.describe()


def test_truncated_recorder_files_salvage_in_the_session(tmp_path: Path) -> None:
    path = record_session(tmp_path / "s", n_trials=3, chunk_size=1024, cloud_shape=(24, 32))
    whole = scan_file(path / "trial_000002.mcap", keep_messages=True)
    full = _payloads(whole)
    data = (path / "trial_000002.mcap").read_bytes()
    for cut in range(16, len(data), max(1, len(data) // 150)):
        scan = mcap_scan.scan_bytes(data[:cut])
        got = _payloads(scan)
        assert got == full[: len(got)]
    # A crash mid-trial: the file in flight stays as .partial, cut mid-record.
    (path / "trial_000002.mcap").unlink()
    (path / "trial_000002.mcap.partial").write_bytes(data[: len(data) * 2 // 3])
    s = open_session(path)
    row = s.trials.row(2, named=True)
    assert row["status"] == "salvaged"
    assert row["trial"] == 2 and row["episode"] == 1
    np.testing.assert_array_equal(s.cloud(2, "grasp"), grasp_cloud(2, (24, 32)))
    text = "\n".join(s.problems)
    assert "trial_000002.mcap.partial" in text
    assert "truncated" in text and "lost" in text


def test_file_without_footer_is_salvaged_not_refused(tmp_path: Path) -> None:
    path = record_session(tmp_path / "s", n_trials=2)
    f = path / "trial_000001.mcap"
    data = f.read_bytes()
    f.write_bytes(data[:-20])
    s = open_session(path)
    assert s.trials["status"].to_list() == ["complete", "salvaged"]
    assert s.trials.row(1, named=True)["reward"] == 119.0  # the trial record survived the cut
    assert any("no footer" in p for p in s.problems)


def _flip(data: bytes, at: int) -> bytes:
    b = bytearray(data)
    b[at] ^= 0x5A
    return bytes(b)


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_flipped_byte_in_a_chunk_names_file_and_chunk_offset(
    tmp_path: Path, compression: str
) -> None:
    path = record_session(tmp_path / "s", n_trials=2, compression=compression, chunk_size=2048)  # type: ignore[arg-type]
    target = path / "trial_000001.mcap"
    original = target.read_bytes()
    chunks = mcap_scan.scan_bytes(original).chunks
    rng = np.random.default_rng(0)
    for chunk in chunks:
        header_positions = list(range(chunk.offset, chunk.offset + 48))
        body_positions = rng.integers(chunk.offset + 48, chunk.offset + chunk.record_length, 6)
        for at in [*header_positions, *body_positions.tolist()]:
            target.write_bytes(_flip(original, int(at)))
            s = open_session(path)
            with pytest.raises(SessionError) as err:
                list(s.messages(1))
            assert err.value.path == target
            assert err.value.offset == chunk.offset, (at, str(err.value))
            scan = scan_file(target)
            assert not scan.ok
            assert scan.stop_offset == chunk.offset or any(
                off == chunk.offset for off, _, _ in scan.skipped
            )
    target.write_bytes(original)


def test_doctor_flags_a_crc_mismatch_and_recovers_the_rest(tmp_path: Path) -> None:
    path = record_session(tmp_path / "s", n_trials=3, compression="none", chunk_size=1024)
    target = path / "trial_000001.mcap"
    data = target.read_bytes()
    chunks = mcap_scan.scan_bytes(data).chunks
    bad = chunks[1]
    target.write_bytes(_flip(data, bad.offset + bad.record_length - 3))
    report = check_session(path)
    assert not report.ok
    lines = "\n".join(report.all_problems())
    assert f"trial_000001.mcap: offset {bad.offset}" in lines
    assert "CRC mismatch" in lines
    out = tmp_path / "fixed"
    recovered = recover_session(path, out)
    assert (out / REPORT_FILE).is_file()
    fixed = open_session(out)
    assert fixed.trials["trial"].to_list() == [0, 1, 2]
    assert fixed.problems == []
    assert check_session(out).ok
    check = recovered.files[1]
    assert check.recovered_messages == check.messages
    assert "skipped" in lines and bad.message_count > 0
    with pytest.raises(SessionError, match="not empty"):
        recover_session(path, out)


def test_doctor_recovers_a_partial_file_with_a_salvaged_trial_record(tmp_path: Path) -> None:
    path = record_session(tmp_path / "s", n_trials=2, chunk_size=1024)
    data = (path / "trial_000001.mcap").read_bytes()
    (path / "trial_000001.mcap").unlink()
    (path / "trial_000001.mcap.partial").write_bytes(data[: len(data) // 2])
    out = tmp_path / "fixed"
    recover_session(path, out)
    fixed = open_session(out)
    assert sorted(p.name for p in fixed.trial_files) == ["trial_000000.mcap", "trial_000001.mcap"]
    row = fixed.trials.row(1, named=True)
    assert row["status"] == "salvaged"
    assert "recovered by doctor" in row["detail"]
    assert fixed.problems == []


def test_not_an_mcap_file_is_a_typed_error(tmp_path: Path) -> None:
    bogus = tmp_path / "trial_000000.mcap"
    bogus.write_bytes(b"hello world, not mcap at all" * 4)
    scan = scan_file(bogus)
    assert scan.stop_offset == 0 and "magic" in scan.stop_reason
    with pytest.raises(SessionError, match="magic"):  # one file named alone: not a session
        open_session(bogus)
    s = open_session(tmp_path)  # inside a session it is listed with its problem
    assert any("magic" in p for p in s.problems)
    shutil.rmtree(tmp_path / "none", ignore_errors=True)
    with pytest.raises(SessionError, match="cannot read"):
        scan_file(tmp_path / "none.mcap")


def test_data_section_crc_catches_a_flip_outside_chunks() -> None:
    store_buf = io.BytesIO()
    writer = Writer(store_buf, compression=CompressionType.NONE, enable_data_crcs=True)
    writer.start(profile=wk.PROFILE, library="test")
    writer.add_metadata("comgrasp.config", {"json": '{"seed":7}'})
    writer.finish()  # type: ignore[no-untyped-call]
    data = store_buf.getvalue()
    assert mcap_scan.scan_bytes(data).ok
    at = data.index(b'{"seed":7}') + 2
    scan = mcap_scan.scan_bytes(_flip(data, at))
    assert not scan.ok
    assert "data section CRC mismatch" in scan.stop_reason


@pytest.mark.parametrize("library", ["comgrasp 0.0", "test"])
def test_unindexed_file_is_read_by_a_scan_without_loss(tmp_path: Path, library: str) -> None:
    """Ours are always indexed (a missing index is noted); others' may validly lack one."""
    from mcap.writer import IndexType

    buf = io.BytesIO()
    writer = Writer(
        buf,
        compression=CompressionType.LZ4,
        index_types=IndexType.NONE,
        repeat_channels=False,
        repeat_schemas=False,
        use_statistics=False,
        use_summary_offsets=False,
    )
    writer.start(profile=wk.PROFILE, library=library)
    sid = writer.register_schema(
        wk.TYPE_TFMESSAGE, wk.SCHEMA_ENCODING, schema_text(wk.TYPE_TFMESSAGE).encode()
    )
    cid = writer.register_channel(wk.TOPIC_TF, wk.MESSAGE_ENCODING, sid)
    tf_type = typestore().types[wk.TYPE_TFMESSAGE]
    empty = bytes(typestore().serialize_cdr(tf_type(transforms=[]), wk.TYPE_TFMESSAGE))
    writer.add_message(cid, 5, empty, 5, 0)
    writer.finish()  # type: ignore[no-untyped-call]
    path = tmp_path / "trial_000000.mcap"
    path.write_bytes(buf.getvalue())
    s = open_session(path)
    noted = any("unindexed" in p and "nothing lost" in p for p in s.problems)
    assert noted == library.startswith("comgrasp")
    assert [topic for topic, _, _ in s.messages(0)] == [wk.TOPIC_TF]
