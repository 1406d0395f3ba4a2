"""What bounds the live recorder's memory: the receive cache counts the middleware's queues of
large topics, a held-back backlog is let go message by message, cloud copies stay counted
until written, and numba is loaded only when a cloud needs packing (issue 26, item 4)."""

from __future__ import annotations

import subprocess
import sys
import weakref
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from comgrasp import wellknown as wk
from comgrasp.recorder import SessionRecorder
from comgrasp.recorder.ros2_core import ReceiveCache, _one_by_one

SRC = Path(__file__).resolve().parents[1] / "src"


def test_the_middlewares_queue_of_a_large_topic_is_reserved_from_the_limit() -> None:
    cache = ReceiveCache(100)
    cache.set_queue_depth("cloud_grasp", 4)
    # 10-byte clouds: (4 + 1) x 10 reserved, so 50 bytes are left for received clouds
    taken = [cache.admit("cloud_grasp", 10) for _ in range(6)]
    assert taken == [True] * 5 + [False]
    assert cache.reserved_bytes == 50
    assert cache.peak_bytes == 100  # what it counts against the limit, reserve included
    assert cache.take_dropped() == {"cloud_grasp": 1}
    # a larger message raises the reserve; a topic without a queue depth reserves nothing
    cache.release(50)
    assert cache.admit("cloud_grasp", 12)
    assert cache.reserved_bytes == 60
    assert cache.admit("tf", 28)
    assert cache.reserved_bytes == 60
    assert not cache.admit("tf", 1)
    assert cache.admit("outcome", 1)  # the protocol's messages are never refused


class _Cloud:
    """Stands for a held message (bytes cannot be weakly referenced)."""


def test_a_backlog_is_let_go_message_by_message() -> None:
    # measured: a trial's backlog (clouds held between trials or after its end) stayed
    # alive until the last was written, 300 MB beyond what the cache counted
    backlog: list[Any] = [_Cloud() for _ in range(4)]
    alive = [weakref.ref(c) for c in backlog]
    gone = []
    for item in _one_by_one(backlog):  # not enumerate: its reused tuple keeps the last item
        assert backlog == []
        del item
        gone.append(True)
        assert [r() is None for r in alive] == gone + [False] * (4 - len(gone))


def test_a_cloud_copied_by_log_cloud_stays_counted_until_written(tmp_path: Path) -> None:
    done: list[int] = []
    with SessionRecorder(
        tmp_path / "s", config={"seed": 0}, compression="none", warm_up=False
    ) as rec:
        rec.begin_episode(0, stamp_ns=1_000)
        rec.begin_trial(episode=0, stamp_ns=2_000)
        points = np.zeros((48, 64, 3), dtype=np.float32)
        rgb = np.zeros((48, 64, 3), dtype=np.uint8)
        rec.log_cloud(
            wk.TOPIC_CLOUD_GRASP,
            points,
            rgb=rgb,
            frame_id=wk.FRAME_IN_HAND_OPTICAL,
            stamp_ns=3_000,
            on_done=lambda: done.append(1),
        )
        rec.end_trial(stamp_ns=4_000)
    assert done == [1]
    (trial_file,) = (tmp_path / "s").glob("*.mcap")
    with trial_file.open("rb") as f:
        topics = [ch.topic for _, ch, _ in make_reader(f).iter_messages()]
    assert wk.TOPIC_CLOUD_GRASP in topics


def _run(code: str) -> str:
    env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def test_the_live_recorder_imports_no_numba() -> None:
    code = "import sys, comgrasp.recorder.ros2_bridge; print('numba' in sys.modules)"
    assert _run(code) == "False"
