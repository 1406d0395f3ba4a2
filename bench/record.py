"""Benchmark: SessionRecorder writing D415-sized organized clouds vs plain file.write.

Three runs on the same synthetic 848 x 480 XYZ float32 + RGB clouds:

1. baseline: ``file.write`` of each cloud's bytes (16 B per point), then fsync;
2. recorder, no compression, as fast as possible (throughput ratio vs 1; runs 1 and 2
   alternate, 3 pairs with --quick, 5 without, and the median pair's ratio is reported);
3. recorder, lz4, as fast as possible (clouds/s sustained) and paced at 30 Hz (how long a
   ``log_cloud`` call blocks the caller, p99 over the calls after the first five).

Each run is done twice, with glibc's default allocator and after
``comgrasp.recorder.tuning.tune_allocator()`` (the recommended set-up of a recording process);
the JSON's main figures are the tuned ones, the ``default_alloc_*`` keys the others.
``--busy N`` runs N busy processes (a Python spin loop each) beside the measurement, the
contended workstation of a lab (issue 26); the JSON says how many (``busy``) and the load
average when the run began.
Fairness: both sides write the same 16 B/point records (the recorder adds a few hundred
bytes of MCAP framing per cloud and its summary) and both end with the data on disk: the
baseline fsyncs once; the recorder's figure also covers what makes a trial durable and
findable (its fsync, the rename, directory fsyncs, ``trials.jsonl`` and ``metadata.yaml``) and
the write-back it starts while recording (``sync_every_bytes``, on by default), which is more
syncing, never less. The outputs of one run are deleted and the file system synced
(``os.sync``) before the next run starts, outside the timed span, so that neither side's
fsync also pays for the journal commit and the discards of the other side's deleted file.

Prints its figures; the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from comgrasp import wellknown as wk
from comgrasp.recorder import SessionRecorder
from comgrasp.recorder.ros_messages import copy_cloud, pack_points
from comgrasp.recorder.tuning import tune_allocator

HEIGHT, WIDTH = 480, 848
PERIOD_S = 1.0 / 30.0
WARMUP_CALLS = 5


def synthetic_cloud(
    rng: np.random.Generator,
) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """A depth-camera-like organized cloud: a tilted plane with noise and NaN holes."""
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    z = 0.2 + 0.0001 * u + rng.normal(0.0, 0.0005, size=u.shape).astype(np.float32)
    x = (u - WIDTH / 2) / 600.0 * z
    y = (v - HEIGHT / 2) / 600.0 * z
    points = np.stack([x, y, z], axis=-1).astype(np.float32)
    points[rng.random(size=u.shape) < 0.05] = np.nan
    rgb = np.stack([u % 256, v % 256, (u + v) % 256], axis=-1).astype(np.uint8)
    return points, rgb


def baseline(directory: Path, blobs: list[bytes]) -> float:
    """Seconds to write the clouds' bytes with plain file.write and fsync once."""
    path = directory / "raw.bin"
    t0 = time.perf_counter()
    with open(path, "wb") as stream:
        for blob in blobs:
            stream.write(blob)
        stream.flush()
        os.fsync(stream.fileno())
    elapsed = time.perf_counter() - t0
    path.unlink()
    os.sync()  # the deletion's journal commit and discards, outside the next timed run
    return elapsed


def record(
    directory: Path,
    name: str,
    clouds: list[tuple[NDArray[np.float32], NDArray[np.uint8]]],
    n: int,
    *,
    compression: str,
    paced: bool,
) -> tuple[float, list[float]]:
    """Seconds from the first log_cloud to a durable trial file, and each call's blocking time."""
    blocks: list[float] = []
    path = directory / name
    with SessionRecorder(path, config={"seed": 0}, compression=compression) as rec:  # type: ignore[arg-type]
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=0)
        t0 = time.perf_counter()
        for i in range(n):
            points, rgb = clouds[i % len(clouds)]
            c0 = time.perf_counter()
            rec.log_cloud(
                wk.TOPIC_CLOUD_GRASP,
                points,
                rgb=rgb,
                frame_id=wk.FRAME_IN_HAND_OPTICAL,
                stamp_ns=1 + i * 33_333_333,
            )
            c1 = time.perf_counter()
            blocks.append(c1 - c0)
            if paced:
                wait = t0 + (i + 1) * PERIOD_S - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
        rec.end_trial(stamp_ns=1 + n * 33_333_333)
        elapsed = time.perf_counter() - t0
    return elapsed, blocks


def measure(n: int, n_paced: int, rounds: int) -> dict[str, float]:
    """One set of figures: raw baseline, uncompressed ratio (median of ``rounds`` alternating
    pairs), lz4 clouds/s, p99 blocking."""
    rng = np.random.default_rng(0)
    clouds = [synthetic_cloud(rng) for _ in range(4)]
    blobs = [bytes(pack_points(copy_cloud(p, c))) for p, c in clouds]
    mb = len(blobs[0]) / 1e6
    with tempfile.TemporaryDirectory(prefix="bench-record-") as tmp:
        directory = Path(tmp)
        # the page cache makes single runs swing by 2x: alternate the two, keep each pair's ratio
        pairs = []
        for r in range(rounds):
            raw_s = baseline(directory, [blobs[i % len(blobs)] for i in range(n)])
            none_s, _ = record(directory, f"none{r}", clouds, n, compression="none", paced=False)
            pairs.append((raw_s, none_s))
            shutil.rmtree(directory / f"none{r}")
            os.sync()
        ratios = sorted(raw / none for raw, none in pairs)
        raw_s, none_s = sorted(pairs, key=lambda p: p[0] / p[1])[len(pairs) // 2]
        os.sync()
        lz4_s, _ = record(directory, "lz4", clouds, n, compression="lz4", paced=False)
        _, blocks = record(directory, "paced", clouds, n_paced, compression="lz4", paced=True)
    block_ms = np.asarray(blocks[WARMUP_CALLS:]) * 1e3  # steady state: first calls fault pages
    return {
        "mb": mb,
        "raw_mb_per_s": n * mb / raw_s,
        "none_mb_per_s": n * mb / none_s,
        "ratio": raw_s / none_s,
        "ratio_min": ratios[0],
        "ratio_max": ratios[-1],
        "lz4_clouds_per_s": n / lz4_s,
        "median_block_ms": float(np.median(block_ms)),
        "p99_block_ms": float(np.percentile(block_ms, 99)),
        "max_block_ms": float(block_ms.max()),
        "calls": float(block_ms.size),
    }


def report(label: str, f: dict[str, float]) -> None:
    """Print one set of figures."""
    print(f"[{label}]")
    print(f"  raw file.write:        {f['raw_mb_per_s']:8.1f} MB/s")
    print(
        f"  recorder, none:        {f['none_mb_per_s']:8.1f} MB/s  ratio {f['ratio']:.2f} "
        f"(median; {f['ratio_min']:.2f} to {f['ratio_max']:.2f})"
    )
    print(f"  recorder, lz4:         {f['lz4_clouds_per_s']:8.1f} clouds/s")
    print(
        f"  log_cloud block @30Hz: median {f['median_block_ms']:.2f} ms, "
        f"p99 {f['p99_block_ms']:.2f} ms, max {f['max_block_ms']:.2f} ms "
        f"over {int(f['calls'])} calls"
    )


def main() -> None:
    """Measure with glibc's default allocator, then after ``tune_allocator()``; print both."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer clouds (< 30 s)")
    parser.add_argument("--busy", type=int, default=0, help="busy processes beside it")
    args = parser.parse_args()
    load_at_start = os.getloadavg()[0]
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    try:
        _run(args, load_at_start)
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()


def _run(args: argparse.Namespace, load_at_start: float) -> None:
    """The measurement itself (beside ``args.busy`` busy processes)."""
    n = 40 if args.quick else 200
    n_paced = 150 if args.quick else 600
    rounds = 3 if args.quick else 5
    print(f"cloud: {HEIGHT}x{WIDTH} XYZ float32 + RGB, 16 B/point, {n} clouds per run")
    print("targets: ratio >= 0.85, lz4 >= 30 clouds/s, p99 block < 2 ms")
    default = measure(n, n_paced, rounds)
    report("default allocator", default)
    tuned_ok = tune_allocator()
    tuned = measure(n, n_paced, rounds)
    report("after comgrasp.recorder.tuning.tune_allocator()" if tuned_ok else "untuned", tuned)
    print(
        json.dumps(
            {
                "bench": "record",
                "ratio": round(tuned["ratio"], 3),
                "ratio_range": [round(tuned["ratio_min"], 3), round(tuned["ratio_max"], 3)],
                "target": 0.85,
                "lz4_clouds_per_s": round(tuned["lz4_clouds_per_s"], 1),
                "lz4_target": 30,
                "p99_block_ms": round(tuned["p99_block_ms"], 3),
                "p99_block_target_ms": 2.0,
                "allocator": "tuned" if tuned_ok else "default",
                "raw_mb_per_s": round(tuned["raw_mb_per_s"], 1),
                "default_alloc_ratio": round(default["ratio"], 3),
                "default_alloc_lz4_clouds_per_s": round(default["lz4_clouds_per_s"], 1),
                "default_alloc_p99_block_ms": round(default["p99_block_ms"], 3),
                "clouds": n,
                "busy": args.busy,
                "load_avg_at_start": round(load_at_start, 2),
            }
        )
    )


if __name__ == "__main__":
    main()
