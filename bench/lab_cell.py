"""The real cell's code on a rehearsal: a whole session, and the real-cell overhead per trial.

Runs ``run_lab_session`` with the fake controller (:mod:`comgrasp.lab.fake_xarm`, motion
instant) and the cameras played back from RealSense recordings of the twin
(tests/lab_rehearsal.py), 25 training and 5 validation trials by default. Inside the same run
it times every call of the cell (:class:`comgrasp.lab.xarm_cell.XArmCell`: driver checks, SDK
calls, frame capture and depth-to-cloud) and every call of the fake controller; the real-cell
overhead is the first minus the second (what the arm's own motion time would not include).
The baseline is the rest of the trial measured in the same run (perception, metrics, learning,
recording): the ratio says what share the cell adds. Targets: the session under 60 s, the
overhead under 50 ms per trial.

Last line: one JSON object, as every bench prints.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the rehearsal is shared with the tests

from comgrasp.lab import lab_session, xarm_cell  # noqa: E402
from comgrasp.lab.fake_xarm import FakeXArmAPI  # noqa: E402
from comgrasp.lab.lab_file import load_lab_file  # noqa: E402
from lab_rehearsal import make_rehearsal  # noqa: E402

CELL_CALLS = (
    "read_tf",
    "begin_episode",
    "scene_cloud",
    "begin_trial",
    "move_to",
    "close_gripper",
    "lift",
    "open_gripper",
    "in_hand_cloud",
    "trial_truth",
    "end_trial",
)


def _timed(fn: Callable[..., Any], bucket: str, spent: dict[str, float]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[bucket] += time.perf_counter() - t0

    wrapper.__signature__ = inspect.signature(fn)  # type: ignore[attr-defined]
    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a short run (5 + 1 trials)")
    args = parser.parse_args()
    trials, validate = (5, 1) if args.quick else (25, 5)
    spent: dict[str, float] = defaultdict(float)
    for name in CELL_CALLS:
        setattr(xarm_cell.XArmCell, name, _timed(getattr(xarm_cell.XArmCell, name), "cell", spent))
    for name, member in list(vars(FakeXArmAPI).items()):
        if callable(member) and not name.startswith("_"):
            setattr(FakeXArmAPI, name, _timed(member, "fake", spent))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        lab_file = make_rehearsal(folder, trials=trials, validate=validate).lab_file
        rehearsal_s = time.perf_counter() - t0
        config = load_lab_file(lab_file)
        t0 = time.perf_counter()
        result = lab_session.run_lab_session(config, folder / "session", arm_factory=FakeXArmAPI)
        session_s = time.perf_counter() - t0
    n = len(result.trials) + len(result.aborted)
    overhead_ms = 1000.0 * (spent["cell"] - spent["fake"]) / n
    rest_ms = 1000.0 * (session_s - spent["cell"]) / n
    print(f"rehearsal recordings written in {rehearsal_s:.1f} s (not counted)")
    print(f"session of {n} trials: {session_s:.1f} s (target < 60 s for 30)")
    print(f"real-cell overhead: {overhead_ms:.1f} ms per trial (target < 50 ms)")
    print(f"fake controller: {1000.0 * spent['fake'] / n:.1f} ms per trial (motion stand-in)")
    print(f"baseline, rest of the trial (protocol, metrics, recording): {rest_ms:.1f} ms")
    print(f"ratio overhead / baseline: {overhead_ms / rest_ms:.2f}")
    print(
        json.dumps(
            {
                "bench": "lab_cell",
                "trials": n,
                "session_s": round(session_s, 3),
                "overhead_ms_per_trial": round(overhead_ms, 2),
                "fake_ms_per_trial": round(1000.0 * spent["fake"] / n, 2),
                "baseline_ms_per_trial": round(rest_ms, 2),
                "ratio": round(overhead_ms / rest_ms, 3),
                "target": {"overhead_ms_per_trial": 50.0, "session_s_for_30_trials": 60.0},
                "stopped_by": result.stopped_by,
            }
        )
    )


if __name__ == "__main__":
    main()
