"""Throughput of the twin's whole online loop with recording, and where its time goes.

Runs ``run_twin_session`` and times, inside the same run, the four stages of a trial by
wrapping the functions the loop calls: physics (MuJoCo ``execute_grasp``), raycasting
(``render_frame``), metrics (``measure_stability``) and writing (the recorder calls, which
include waiting for the background writer at trial end). The ratio is the real-time factor:
simulated trial time over wall time (target >= 1: the twin runs faster than the cell would).

Last line: one JSON object, as every bench prints.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

from comgrasp.dataset.session import open_session
from comgrasp.protocol import episode
from comgrasp.recorder import SessionRecorder
from comgrasp.sim import cell

#: Where each stage's function is looked up at call time: the twin's Cell (physics,
#: raycasting) and the episode protocol (metrics).
STAGES = {
    "physics": (cell, "execute_grasp"),
    "raycasting": (cell, "render_frame"),
    "metrics": (episode, "measure_stability"),
}
RECORDER_CALLS = ("log_cloud", "log_tf", "log_pose", "log_action", "log_outcome", "end_trial")


def _timed(fn: Callable[..., Any], bucket: str, spent: dict[str, float]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[bucket] += time.perf_counter() - t0

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short run (< 30 s)")
    parser.add_argument("--trials", type=int, default=None)
    args = parser.parse_args()
    trials = args.trials or (12 if args.quick else 60)

    spent: dict[str, float] = defaultdict(float)
    originals: list[tuple[Any, str, Any]] = []
    for bucket, (module, name) in STAGES.items():
        originals.append((module, name, getattr(module, name)))
        setattr(module, name, _timed(getattr(module, name), bucket, spent))
    for name in RECORDER_CALLS:
        originals.append((SessionRecorder, name, getattr(SessionRecorder, name)))
        setattr(SessionRecorder, name, _timed(getattr(SessionRecorder, name), "writing", spent))
    try:
        with tempfile.TemporaryDirectory() as tmp:
            config = cell.TwinConfig(object_id="bar_a_right", trials=trials, validate=0, seed=1)
            t0 = time.perf_counter()
            session = cell.run_twin_session(config, Path(tmp) / "bench")
            wall_s = time.perf_counter() - t0
            size_mb = sum(p.stat().st_size for p in session.path.iterdir()) / 1e6
            rows = open_session(session.path).trials
            # the cell's own time: each trial's span plus the gap to re-place the object
            sim_s = float((rows["end_ns"] - rows["start_ns"]).sum()) / 1e9
            sim_s += rows.height * cell.TRIAL_GAP_NS / 1e9
    finally:
        for owner, name, fn in originals:
            setattr(owner, name, fn)

    executed = [t for t in session.trials if t.candidate.is_valid]
    trials_per_s = len(session.trials) / wall_s
    print(f"{len(session.trials)} trials ({len(executed)} executed) in {wall_s:.2f} s wall")
    print(f"  {trials_per_s:.2f} trials/s, {size_mb:.1f} MB written")
    accounted = 0.0
    for bucket in ("physics", "raycasting", "metrics", "writing"):
        share = spent[bucket] / wall_s
        accounted += spent[bucket]
        print(f"  {bucket:<11} {spent[bucket]:7.2f} s  {100 * share:5.1f} %")
    print(
        f"  {'other':<11} {wall_s - accounted:7.2f} s  {100 * (wall_s - accounted) / wall_s:5.1f} %"
    )
    ratio = sim_s / wall_s
    print(f"real-time factor (simulated cell time / wall time): {ratio:.2f}")
    print(
        json.dumps(
            {
                "bench": "twin",
                "ratio": round(ratio, 3),
                "target": 1.0,
                "trials_per_s": round(trials_per_s, 3),
                "share": {k: round(spent[k] / wall_s, 3) for k in sorted(spent)},
                "trials": len(session.trials),
            },
            sort_keys=True,
        )
    )


if __name__ == "__main__":
    main()
