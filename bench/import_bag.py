"""Bag import throughput: ``import_bag`` against just reading and decoding the same bag.

A synthetic ROS 2 MCAP bag holds in-hand clouds in a foreign layout (FLOAT64 x, y, z, packed
rgb, padding) plus TF; the baseline iterates the bag with rosbags' AnyReader and deserializes
every message (what any importer must do at least). ratio = baseline time / import time (1.0
would mean conversion and writing cost nothing on top of reading).

    .venv/bin/python bench/import_bag.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from comgrasp.importers.bag import import_bag
from comgrasp.importers.topic_map import TopicMap

S = 1_000_000_000


def write_bag(path: Path, *, n_clouds: int, n_points: int) -> int:
    """Write the bag; returns its size in bytes."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    rng = np.random.default_rng(0)
    field = t["sensor_msgs/msg/PointField"]
    fields = [field(name=n, offset=8 * i, datatype=8, count=1) for i, n in enumerate("xyz")]
    fields.append(field(name="rgb", offset=24, datatype=7, count=1))
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        typename = "sensor_msgs/msg/PointCloud2"
        cloud_conn = w.add_connection("/lab/in_hand", typename, typestore=store)
        for k in range(n_clouds):
            stamp = (k + 1) * S // 10
            rec = np.zeros(n_points, dtype=[("xyz", "<f8", 3), ("rgb", "<u4"), ("pad", "<u4")])
            rec["xyz"] = rng.uniform(-0.1, 0.3, (n_points, 3))
            rec["rgb"] = rng.integers(0, 1 << 24, n_points, dtype=np.uint32)
            header = t["std_msgs/msg/Header"](
                stamp=t["builtin_interfaces/msg/Time"](sec=stamp // S, nanosec=stamp % S),
                frame_id="cam",
            )
            msg: Any = t["sensor_msgs/msg/PointCloud2"](
                header=header,
                height=1,
                width=n_points,
                fields=fields,
                is_bigendian=False,
                point_step=32,
                row_step=32 * n_points,
                data=np.frombuffer(rec.tobytes(), np.uint8).copy(),
                is_dense=True,
            )
            w.write(cloud_conn, stamp, store.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2"))
    return sum(p.stat().st_size for p in path.iterdir())


def baseline(path: Path) -> float:
    """Seconds to read and deserialize every message with AnyReader."""
    t0 = time.perf_counter()
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
    return time.perf_counter() - t0


def ours(path: Path, out: Path) -> float:
    """Seconds of import_bag, every cloud mapped (converted to our layout and recorded)."""
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    import_bag(path, out, topic_map=TopicMap(scene_cloud="/lab/in_hand"))
    return time.perf_counter() - t0


def main() -> None:
    """Run the benchmark and print the JSON summary as the last line."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="small bag (< 30 s)")
    args = parser.parse_args()
    n_clouds, n_points, repeats = (20, 20_000, 3) if args.quick else (100, 50_000, 3)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        size = write_bag(bag, n_clouds=n_clouds, n_points=n_points)
        base = min(baseline(bag) for _ in range(repeats))
        mine = min(ours(bag, Path(tmp) / "session") for _ in range(repeats))
    mib = size / 2**20
    print(f"bag: {n_clouds} clouds x {n_points} points, {mib:.1f} MiB")
    print(f"read + deserialize (baseline): {base:.3f} s  ({mib / base:.0f} MiB/s)")
    print(f"import_bag (convert + record):  {mine:.3f} s  ({mib / mine:.0f} MiB/s)")
    result = {
        "bench": "import_bag",
        "ratio": round(base / mine, 3),
        "target": 0.2,
        "baseline_s": round(base, 4),
        "import_s": round(mine, 4),
        "bag_mib": round(mib, 2),
        "quick": args.quick,
    }
    print(json.dumps(result, sort_keys=True))


if __name__ == "__main__":
    main()
