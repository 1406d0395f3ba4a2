"""Accuracy of the stability measurement against the twin's ground truth, both estimators.

Records its own twin sessions (each object of the study x each seed; ``--sessions DIR`` keeps
and reuses them, else a temporary directory), replays them with the seed's estimator, the
``consistent`` one and, as the baseline of the same run, the seed's plane with the wrong-face
checks switched off, and prints the per-object tables of ``comgrasp sim accuracy``.

The ratio is the baseline's wrong faces (unflagged trials off by > 10 deg) per wrong face of
the checked seed estimator (count + 1 each, so 0 wrong faces still gives a finite ratio).
Targets: median |error| of dtheta on stable trials < 0.3 deg, no unflagged trial off by
> 10 deg. Last line: one JSON object, as every bench prints.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

from comgrasp import wellknown as wk
from comgrasp.sim.accuracy import (
    DEFAULT_OBJECTS,
    format_table,
    measure_accuracy,
    study_sessions,
)

#: The checks off: the seed's plane taken as it comes (what the pipeline did before them).
UNCHECKED = ("face_tolerance_m=10", "face_normal_tolerance=2", "ambiguity_angle_deg=90")
QUICK_OBJECTS = (("bar_a_center", wk.STRATEGY_MAJOR_AXIS), ("tee_a", wk.STRATEGY_GRID))


def _figures(result: Any) -> dict[str, Any]:
    out = result.figures()
    return {
        k: ((round(v, 4) if math.isfinite(v) else None) if isinstance(v, float) else v)
        for k, v in out.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short run (two small sessions)")
    parser.add_argument("--sessions", type=Path, default=None, help="keep/reuse sessions here")
    parser.add_argument("--seeds", default=None, help="comma-separated (default 1,2; quick: 1)")
    parser.add_argument("--trials", type=int, default=None, help="per session (8; quick: 5)")
    args = parser.parse_args()
    seeds = [int(s) for s in (args.seeds or ("1" if args.quick else "1,2")).split(",")]
    trials = args.trials or (5 if args.quick else 8)
    objects = QUICK_OBJECTS if args.quick else DEFAULT_OBJECTS

    with tempfile.TemporaryDirectory() as tmp:
        root = args.sessions or Path(tmp)
        t0 = time.perf_counter()
        study = study_sessions(root, objects=objects, seeds=seeds, trials=trials, progress=print)
        record_s = time.perf_counter() - t0
        paths = [s.path for s in study]
        t0 = time.perf_counter()
        baseline = measure_accuracy(paths, estimator="seed", overrides=UNCHECKED)
        results = [measure_accuracy(paths, estimator=e) for e in ("seed", "consistent")]
        replay_s = time.perf_counter() - t0
    print(
        f"{len(paths)} sessions ({record_s:.1f} s to record or reuse, {replay_s:.1f} s to replay)"
    )
    for label, r in (
        ("seed, checks off (baseline)", baseline),
        *((r.estimator, r) for r in results),
    ):
        print(f"estimator {label}: |measured - true| (dtheta deg, dz mm)")
        print(format_table(r.table))
    base, seed, consistent = _figures(baseline), _figures(results[0]), _figures(results[1])
    ratio = (base["wrong_face"] + 1) / (seed["wrong_face"] + 1)
    print(
        json.dumps(
            {
                "bench": "accuracy",
                "ratio": round(ratio, 3),
                "target": {"median_dtheta_err_stable_deg": 0.3, "wrong_face": 0},
                "sessions": len(paths),
                "baseline": base,
                "seed": seed,
                "consistent": consistent,
            },
            sort_keys=True,
        )
    )


if __name__ == "__main__":
    main()
