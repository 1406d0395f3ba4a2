"""Every byte of our files that feeds a number is covered by a CRC that doctor and the reader check.

MCAP's chunk and summary CRCs cover messages and indexes; the data-section CRC covers the rest
of the data section (header, metadata records, message indexes); each ``comgrasp.*`` metadata
record and each ``trials.jsonl`` line carries its own CRC, so the reader knows which one is bad
and takes the value from an intact copy (another file, the trial's own messages).
"""

from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer

from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_session
from comgrasp.checksum import crc32, crc32_combine, crc_problem, sealed
from comgrasp.storage import layout, mcap_scan
from comgrasp.storage.doctor import check_session, recover_session
from comgrasp.storage.trial_file import scan_file
from test_session_reader import record_session


def _replace_once(path: Path, old: bytes, new: bytes) -> None:
    data = path.read_bytes()
    assert data.count(old) >= 1 and len(old) == len(new)
    path.write_bytes(data.replace(old, new, 1))


@pytest.fixture
def session(tmp_path: Path) -> Path:
    return record_session(tmp_path / "s", n_trials=3)


def test_sealed_maps_detect_any_changed_value() -> None:
    entries = sealed({"json": '{"alpha":0.05}', "alpha": "0.05"})
    assert crc_problem(entries) is None
    assert crc_problem({**entries, "alpha": "1.05"}) is not None
    assert crc_problem({**entries, "json": '{"alpha":1.05}'}) is not None
    assert crc_problem({"json": "{}"}) is None  # no CRC (older files): read as it is


def test_our_files_write_the_data_section_crc(session: Path) -> None:
    data = (session / "trial_000000.mcap").read_bytes()
    footer = mcap_scan.read_tail_summary(data)
    assert footer is not None
    data_end_at = footer[0].summary_start - (9 + 4)
    assert data[data_end_at] == 0x0F
    (crc,) = struct.unpack_from("<I", data, data_end_at + 9)
    assert crc != 0
    # a flipped byte in the header's library name is outside every chunk: the data CRC sees it
    target = session / "trial_000000.mcap"
    _replace_once(target, b"comgrasp ", b"comgrasq ")
    report = check_session(session)
    assert not report.ok
    assert any("data section CRC mismatch" in p for p in report.all_problems())


def test_a_changed_digit_in_a_trial_record_is_caught_and_never_read(session: Path) -> None:
    target = session / "trial_000001.mcap"
    good = open_session(session).trials.row(1, named=True)["reward"]
    old = f'"reward":{good!r}'.encode()
    _replace_once(target, old, old.replace(b'"reward":1', b'"reward":9'))
    report = check_session(session)
    assert not report.ok
    assert any("comgrasp.trial: CRC mismatch" in p for p in report.all_problems())
    # listed from trials.jsonl (its own CRC holds): the recorded value
    assert open_session(session).trials.row(1, named=True)["reward"] == good
    # without the index the file's own record fails its CRC: rebuilt from the messages
    (session / layout.TRIAL_INDEX_FILE).unlink()
    s = open_session(session)
    row = s.trials.row(1, named=True)
    assert row["reward"] == good and row["status"] == "salvaged"
    assert any("comgrasp.trial: CRC mismatch" in p for p in s.problems)


def test_a_changed_trials_index_line_is_caught_and_ignored(session: Path) -> None:
    good = open_session(session).trials.row(2, named=True)["reward"]
    old = f'\\"reward\\":{good!r}'.encode()
    _replace_once(session / layout.TRIAL_INDEX_FILE, old, old.replace(b":1", b":9"))
    report = check_session(session)
    assert any(layout.TRIAL_INDEX_FILE in p and "CRC mismatch" in p for p in report.problems)
    assert not report.ok
    reread = open_session(session)
    assert reread.trials.row(2, named=True)["reward"] == good
    # the reader says so too (the trial is read from its own file instead)
    assert any(layout.TRIAL_INDEX_FILE in p and "CRC" in p for p in reread.problems)


def test_a_changed_config_copy_is_caught_and_another_copy_read(session: Path) -> None:
    target = session / "trial_000000.mcap"
    _replace_once(target, b'"seed":7', b'"seed":8')
    s = open_session(session)
    assert s.config["seed"] == 7
    assert any("comgrasp.config: CRC mismatch" in p for p in s.problems)
    assert not check_session(session).ok


def test_doctor_checks_metadata_yaml_against_the_files(session: Path) -> None:
    meta = session / "metadata.yaml"
    text = meta.read_text(encoding="utf-8")
    meta.write_text(text.replace("tf2_msgs/msg/TFMessage", "tf2_msgs/msg/TFMessagf"), "utf-8")
    report = check_session(session)
    assert any("/tf_static listed as tf2_msgs/msg/TFMessagf" in p for p in report.problems)
    meta.write_text(text.replace("message_count: 3\n", "message_count: 4\n", 1), "utf-8")
    assert not check_session(session).ok
    meta.write_text(text, "utf-8")
    assert check_session(session).ok


def test_recover_keeps_the_chunks_after_a_bad_record_outside_them(tmp_path: Path) -> None:
    buf = io.BytesIO()
    writer = Writer(buf, chunk_size=64, compression=CompressionType.NONE, enable_data_crcs=True)
    writer.start(profile=wk.PROFILE, library="comgrasp test")
    cid = writer.register_channel("/n", "cdr", 0)
    for i in range(10):
        writer.add_message(cid, i, b"x" * 40, i, i)
        if i == 4:
            writer.add_metadata("note", {"k": "v"})
    writer.finish()  # type: ignore[no-untyped-call]
    data = bytearray(buf.getvalue())
    at = data.index(b"note") - 4 - 9  # the metadata record's opcode
    assert data[at] == 0x0C
    struct.pack_into("<Q", data, at + 1, 10**6)  # its length now overruns the file
    session = tmp_path / "s"
    session.mkdir()
    (session / "trial_000000.mcap").write_bytes(bytes(data))
    report = recover_session(session, tmp_path / "fixed")
    assert not report.ok
    assert report.files[0].recovered_messages == 10
    fixed = scan_file(tmp_path / "fixed" / "trial_000000.mcap")
    assert fixed.ok and fixed.message_total == 10


def test_joined_crc_is_the_crc_of_the_joined_bytes() -> None:
    # the zero-copy writer joins a cloud's chunk CRC into the data-section CRC without a
    # second pass; zlib over the joined bytes is the reference
    if crc32_combine is None:
        pytest.skip("no ISA-L: the writer takes the second pass")
    head, body = b"\x06chunk header" * 3, bytes(range(256)) * 4099
    assert crc32_combine(crc32(head, 12345), crc32(body), len(body)) == zlib.crc32(
        head + body, 12345
    )


def test_zero_copy_chunks_are_in_the_data_section_crc(tmp_path: Path) -> None:
    # uncompressed clouds larger than a chunk bypass mcap's writer (zero-copy path)
    session = record_session(tmp_path / "s", n_trials=2, compression="none", chunk_size=1024)
    scan = scan_file(session / "trial_000000.mcap")
    assert scan.ok and any(c.message_count == 1 and c.compression == "" for c in scan.chunks)
    data = (session / "trial_000000.mcap").read_bytes()
    footer = mcap_scan.read_tail_summary(data)
    assert footer is not None
    (crc,) = struct.unpack_from("<I", data, footer[0].summary_start - 4)
    assert crc != 0
    assert check_session(session).ok
