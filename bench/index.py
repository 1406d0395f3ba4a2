"""Listing the trials of a session (indexes + trial records) against a full read of it.

Records a synthetic session with the recorder (in-hand D415 clouds at 424 x 240, TF, action,
outcome), then times ``open_session(path).trials`` against reading every message of every
trial file with mcap's own reader (the ratio; CRCs checked, no decoding), and against reading
and decoding every message through the session reader (``ratio_decoded``). Target: listing at
least 50x faster than the full read. Full run: about 1 GB of trial files; ``--quick``: 42 MB.
Files are in the page cache for both, so the raw read runs at memory speed: a cold read
from disk would widen the gap.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_session
from comgrasp.recorder import SessionRecorder
from comgrasp.records import ActionRecord, OutcomeRecord, Transform
from comgrasp.storage.layout import list_trial_files

S = 1_000_000_000
TARGET = 50.0


def record(path: Path, *, n_trials: int, height: int, width: int) -> None:
    """A session of ``n_trials`` trials with two organized clouds each."""
    rng = np.random.default_rng(0)
    base = rng.normal(0.0, 0.02, size=(height, width, 3)).astype(np.float32)
    base[..., 2] += 0.2
    config = {"seed": 0, "object_id": "bar_a", "strategy": wk.STRATEGY_MAJOR_AXIS}
    with SessionRecorder(path, config=config, session_info={"created_ns": 0}) as rec:
        cam = Transform(wk.FRAME_TCP, wk.FRAME_IN_HAND_OPTICAL, (0.0, 0.05, 0.02), (0, 0, 0, 1), 0)
        rec.log_tf([cam], static=True)
        for trial in range(n_trials):
            t = (trial + 1) * 10 * S
            if trial % 5 == 0:
                rec.begin_episode(trial // 5, stamp_ns=t - S)
            rec.begin_trial(episode=trial // 5, stamp_ns=t)
            rec.log_action(
                ActionRecord(
                    trial // 5, trial, "train", "bar_a|yaw=0|off=0", trial % 5, 0.3, False
                ),
                stamp_ns=t + 1,
            )
            for k, topic in ((10, wk.TOPIC_CLOUD_GRASP), (20, wk.TOPIC_CLOUD_LIFT)):
                tcp = Transform(
                    wk.FRAME_BASE, wk.FRAME_TCP, (0.3, 0.0, 0.1 * k), (0, 0, 0, 1), t + k
                )
                rec.log_tf([tcp])
                pts = base + np.float32(1e-4 * trial)
                rec.log_cloud(topic, pts, frame_id=wk.FRAME_IN_HAND_OPTICAL, stamp_ns=t + k)
            rec.log_outcome(
                OutcomeRecord(
                    trial // 5,
                    trial,
                    trial % 5,
                    1.0,
                    0.001,
                    1.0,
                    0.001,
                    height * width,
                    True,
                    False,
                    True,
                    "stable",
                    120.0,
                    0.0,
                    6.0,
                ),
                stamp_ns=t + 25,
            )
            rec.end_trial(stamp_ns=t + 30)


def full_read(path: Path) -> int:
    """Read every message of every trial file (CRCs checked); returns the payload bytes."""
    total = 0
    for file in list_trial_files(path, partial=False):
        with file.open("rb") as f:
            for _, _, message in make_reader(f, validate_crcs=True).iter_messages():
                total += len(message.data)
    return total


def decoded_read(path: Path) -> int:
    """Read and decode every message of every trial through the session reader."""
    session = open_session(path)
    count = 0
    for trial in session.trials["trial"].to_list():
        for _ in session.messages(trial):
            count += 1
    return count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="a ~60 MB session, < 30 s")
    args = parser.parse_args()
    n_trials = 18 if args.quick else 440
    with tempfile.TemporaryDirectory(prefix="comgrasp-bench-") as tmp:
        path = Path(tmp) / "session"
        t0 = time.perf_counter()
        record(path, n_trials=n_trials, height=240, width=424)
        record_s = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in list_trial_files(path, partial=False))
        list_s = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            trials = open_session(path).trials
            list_s = min(list_s, time.perf_counter() - t0)
        assert trials.height == n_trials
        full_s = float("inf")
        for _ in range(1 if not args.quick else 2):
            t0 = time.perf_counter()
            payload = full_read(path)
            full_s = min(full_s, time.perf_counter() - t0)
        t0 = time.perf_counter()
        decoded_read(path)
        decoded_s = time.perf_counter() - t0
    ratio = full_s / list_s
    print(f"session: {n_trials} trials, {size / 2**20:.1f} MiB (recorded in {record_s:.1f} s)")
    print(f"list trials (open_session().trials): {list_s * 1e3:.1f} ms")
    print(f"full read (every message, CRCs):     {full_s * 1e3:.1f} ms ({payload / 2**20:.0f} MiB)")
    print(f"full read, decoded (Session.messages): {decoded_s * 1e3:.1f} ms")
    print(f"ratio: {ratio:.1f}x against the raw read (target >= {TARGET:.0f}x)")
    print(f"ratio: {decoded_s / list_s:.1f}x against the decoded read")
    print(
        json.dumps(
            {
                "bench": "index",
                "ratio": round(ratio, 2),
                "target": TARGET,
                "trials": n_trials,
                "session_bytes": size,
                "list_s": round(list_s, 5),
                "full_read_s": round(full_s, 4),
                "decoded_read_s": round(decoded_s, 4),
                "ratio_decoded": round(decoded_s / list_s, 2),
                "quick": bool(args.quick),
            }
        )
    )


if __name__ == "__main__":
    main()
