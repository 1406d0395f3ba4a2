"""Fault tests of the recorder: SIGKILL mid-trial, SIGINT/SIGTERM, no silent overwrite."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from comgrasp import wellknown as wk
from comgrasp.errors import RecorderError
from comgrasp.recorder import SessionRecorder
from comgrasp.storage import layout

#: Child process: records trials forever, printing "DONE <n>" after each end_trial and
#: "INFLIGHT <n>" once the next trial's .partial file holds data; stdout is line buffered.
CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    import numpy as np
    from comgrasp import wellknown as wk
    from comgrasp.recorder import SessionRecorder

    path, finish_after = sys.argv[1], int(sys.argv[2])
    rng = np.random.default_rng(0)
    points = rng.normal(size=(48, 64, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, size=(48, 64, 3), dtype=np.uint8)
    with SessionRecorder(path, config={"seed": 1}, compression="lz4") as rec:
        rec.begin_episode(0, stamp_ns=0)
        t = 1
        while True:
            trial = rec.begin_trial(episode=0, stamp_ns=t)
            for _ in range(5):
                t += 1
                rec.log_cloud(wk.TOPIC_CLOUD_GRASP, points, rgb=rgb,
                              frame_id=wk.FRAME_IN_HAND_OPTICAL, stamp_ns=t)
            if trial == finish_after:
                partial = Path(path) / f"trial_{trial:06d}.mcap.partial"
                for _ in range(1000):  # let the writer thread open the trial's file
                    if partial.exists() and partial.stat().st_size > 0:
                        break
                    time.sleep(0.01)
                print("INFLIGHT", trial, flush=True)
                time.sleep(60)
            t += 1
            rec.end_trial(stamp_ns=t)
            print("DONE", trial, flush=True)
    """
)


def _start(path: Path, finish_after: int) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), str(finish_after)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _wait_for(proc: subprocess.Popen[str], word: str) -> list[str]:
    lines = []
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append(line.strip())
        if line.startswith(word):
            return lines
    _, err = proc.communicate(timeout=10)
    pytest.fail(f"child ended before {word!r}: {lines} {err}")


def _listed(path: Path) -> list[str]:
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return list(info["relative_file_paths"])


def _trial_row(path: Path) -> dict[str, object]:
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _ in reader.iter_decoded_messages():
            pass
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    row: dict[str, object] = json.loads(meta[wk.METADATA_TRIAL]["json"])
    return row


def test_sigkill_mid_trial_loses_only_the_trial_in_flight(tmp_path: Path) -> None:
    path = tmp_path / "s"
    n_done = 3
    proc = _start(path, finish_after=n_done)
    try:
        lines = _wait_for(proc, "INFLIGHT")
        assert lines == [f"DONE {i}" for i in range(n_done)] + [f"INFLIGHT {n_done}"]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = [f"trial_{i:06d}.mcap" for i in range(n_done)]
    assert _listed(path) == done
    partial = f"trial_{n_done:06d}.mcap.partial"
    # the lock file stays (stale: the kernel released the lock with the process)
    assert sorted(p.name for p in path.iterdir()) == sorted(
        [
            layout.OWNER_FILE,
            "metadata.yaml",
            layout.TRIAL_INDEX_FILE,
            *done,
            partial,
            layout.LOCK_FILE,
        ]
    )
    with AnyReader([path]) as reader:  # every listed file opens with its summary and reads back
        counts: dict[str, int] = {}
        for connection, _, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
    assert counts[wk.TOPIC_CLOUD_GRASP] == 5 * n_done
    for i, name in enumerate(done):
        row = _trial_row(path / name)
        assert (row["trial"], row["status"]) == (i, "complete")


@pytest.mark.parametrize(
    ("signum", "returncode"),
    [(signal.SIGTERM, 128 + signal.SIGTERM), (signal.SIGINT, -signal.SIGINT)],
)
def test_sigint_sigterm_finish_the_trial_as_aborted(
    tmp_path: Path, signum: int, returncode: int
) -> None:
    path = tmp_path / "s"
    proc = _start(path, finish_after=1)
    try:
        _wait_for(proc, "INFLIGHT")
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == returncode, err
    if signum == signal.SIGINT:  # KeyboardInterrupt reached the top: Python exits by SIGINT
        assert "KeyboardInterrupt" in err
    assert _listed(path) == ["trial_000000.mcap", "trial_000001.mcap"]
    assert sorted(p.name for p in path.iterdir()) == sorted(
        [
            layout.OWNER_FILE,
            "metadata.yaml",
            layout.TRIAL_INDEX_FILE,
            "trial_000000.mcap",
            "trial_000001.mcap",
        ]
    )
    row = _trial_row(path / "trial_000001.mcap")
    assert row["status"] == "aborted"
    assert row["detail"] == f"{signal.Signals(signum).name} received"


def test_handlers_restored_after_close(tmp_path: Path) -> None:
    before = signal.getsignal(signal.SIGTERM)
    rec = SessionRecorder(tmp_path / "s", config={"seed": 1})
    assert signal.getsignal(signal.SIGTERM) is not before
    rec.close()
    assert signal.getsignal(signal.SIGTERM) is before


def test_no_silent_overwrite_after_crash(tmp_path: Path) -> None:
    path = tmp_path / "s"
    proc = _start(path, finish_after=2)
    try:
        _wait_for(proc, "INFLIGHT")
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    before = {p.name: p.read_bytes() for p in path.iterdir()}
    with pytest.raises(RecorderError, match="refusing to overwrite"):
        SessionRecorder(path, config={"seed": 1})
    # Resume continues after every trial file present (the crashed trial's index is not
    # reused, so a salvaged copy of it never meets a new file of the same name) and keeps
    # the crashed trial's bytes.
    with SessionRecorder(path, config={"seed": 1}, resume=True) as rec:
        rec.begin_episode(1, stamp_ns=1000)
        assert rec.begin_trial(episode=1, stamp_ns=1001) == 3
        rec.end_trial(stamp_ns=1002)
    after = {p.name: p.read_bytes() for p in path.iterdir()}
    for name in ("trial_000000.mcap", "trial_000001.mcap"):
        assert after[name] == before[name]
    assert after["trial_000002.mcap.partial.orphan"] == before["trial_000002.mcap.partial"]
    assert _listed(path) == [f"trial_{i:06d}.mcap" for i in (0, 1, 3)]


def test_signal_inside_a_call_is_deferred_to_its_end(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "s"
    rec = SessionRecorder(path, config={"seed": 1})
    rec.begin_episode(0, stamp_ns=0)
    rec.begin_trial(episode=0, stamp_ns=1)
    writer = rec._writer
    real_submit = writer.submit
    calls: list[str] = []

    def submit_then_signal(cmd: object) -> None:
        real_submit(cmd)  # type: ignore[arg-type]
        if not calls:
            calls.append("signalled")
            os.kill(os.getpid(), signal.SIGTERM)  # arrives while log_event is running
        calls.append(type(cmd).__name__)

    monkeypatch.setattr(writer, "submit", submit_then_signal)
    with pytest.raises(SystemExit) as exit_info:
        rec.log_event(wk.EVENT_GRASP_CLOSED, stamp_ns=5)
    assert exit_info.value.code == 128 + signal.SIGTERM
    assert calls[:2] == ["signalled", "MessageCmd"]  # the call finished before the abort
    row = _trial_row(path / "trial_000000.mcap")
    assert (row["status"], row["detail"], row["end_ns"]) == ("aborted", "SIGTERM received", 5)
    with open(path / "trial_000000.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        events = [
            d.event
            for _, c, _, d in reader.iter_decoded_messages()
            if c.topic == wk.TOPIC_TRIAL_EVENT
        ]
    assert events == [
        wk.EVENT_EPISODE_BEGIN,
        wk.EVENT_TRIAL_BEGIN,
        wk.EVENT_GRASP_CLOSED,
        wk.EVENT_TRIAL_ABORTED,
    ]
    assert signal.getsignal(signal.SIGTERM) is not rec._on_signal  # restored at close


#: Child process: finishes trials 0 and 1, then dies by SIGKILL right after trial 2's file is
#: renamed to its final name, before trials.jsonl and metadata.yaml name it.
KILL_AT_RENAME = textwrap.dedent(
    """
    import os, signal, sys
    from comgrasp.recorder import SessionRecorder, writer

    real = writer.append_line_durably
    done = []

    def append_then_maybe_die(path, line):
        if len(done) == 2:
            os.kill(os.getpid(), signal.SIGKILL)
        real(path, line)
        done.append(line)

    writer.append_line_durably = append_then_maybe_die
    with SessionRecorder(sys.argv[1], config={"seed": 1}, compression="lz4") as rec:
        rec.begin_episode(0, stamp_ns=0)
        for trial in range(3):
            rec.begin_trial(episode=0, stamp_ns=10 * trial + 1)
            rec.end_trial(stamp_ns=10 * trial + 2)
    """
)


def test_sigkill_at_the_rename_boundary_never_loses_the_finished_trial(tmp_path: Path) -> None:
    from comgrasp.storage.doctor import check_session

    path = tmp_path / "s"
    proc = subprocess.run(
        [sys.executable, "-c", KILL_AT_RENAME, str(path)], capture_output=True, timeout=60
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert _listed(path) == ["trial_000000.mcap", "trial_000001.mcap"]
    finished = (path / "trial_000002.mcap").read_bytes()
    with SessionRecorder(path, config={"seed": 1}, resume=True) as rec:
        rec.begin_episode(1, stamp_ns=100)
        assert rec.begin_trial(episode=1, stamp_ns=101) == 3  # index 2 is on disk: not reused
        rec.end_trial(stamp_ns=102)
    assert (path / "trial_000002.mcap").read_bytes() == finished
    # the file metadata.yaml missed is listed again, and the session checks out
    assert _listed(path) == [f"trial_{i:06d}.mcap" for i in range(4)]
    report = check_session(path)
    assert report.ok, report.all_problems()


def test_a_trial_file_is_never_written_over(tmp_path: Path) -> None:
    path = tmp_path / "s"
    # raised at once or at close
    with (
        pytest.raises(RecorderError, match="refusing to replace"),
        SessionRecorder(path, config={"seed": 1}) as rec,
    ):
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        rec.end_trial(stamp_ns=2)
        (path / "trial_000001.mcap").write_bytes(b"someone else's")  # appears meanwhile
        rec.begin_trial(episode=0, stamp_ns=3)
        rec.end_trial(stamp_ns=4)
    assert (path / "trial_000001.mcap").read_bytes() == b"someone else's"


def test_overwrite_deletes_only_what_the_recorder_wrote(tmp_path: Path) -> None:
    user = tmp_path / "thesis"
    user.mkdir()
    (user / "chapter1.tex").write_text("years of work", encoding="utf-8")
    with pytest.raises(RecorderError, match="not a comgrasp session directory"):
        SessionRecorder(user, config={"seed": 1}, overwrite=True)
    assert (user / "chapter1.tex").read_text(encoding="utf-8") == "years of work"
    assert not (tmp_path / "thesis.incoming").exists()

    session = tmp_path / "s"
    with SessionRecorder(session, config={"seed": 1}) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        rec.end_trial(stamp_ns=2)
    for work in ("s.incoming", "s.replaced"):
        mine = tmp_path / work
        mine.mkdir()
        (mine / "notes.txt").write_text("mine", encoding="utf-8")
        with pytest.raises(RecorderError, match="refusing to delete"):
            SessionRecorder(session, config={"seed": 1}, overwrite=True)
        assert (mine / "notes.txt").read_text(encoding="utf-8") == "mine"
        (mine / "notes.txt").unlink()
        mine.rmdir()
    # a session of ours is replaced (once the new one holds a trial)
    with SessionRecorder(session, config={"seed": 2}, overwrite=True) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=5)
        rec.end_trial(stamp_ns=6)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s", "thesis"]
