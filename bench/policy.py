"""Benchmark: trials until a validated a* nearest the true CoM, epsilon-greedy vs identify.

Twin sessions of the same objects and seeds under both policies
(:mod:`comgrasp.sim.policy_study`), recorded once into ``--work`` and read back on later
runs. Prints one line per session, the summary per policy, the ratio of the median
trials-to-a* (epsilon-greedy / identify; a session that never reaches it counts as more
than any count) and, as the last line, one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
from pathlib import Path

from rich.progress import Progress

from comgrasp.sim.policy_study import run_study, summary

#: The full protocol: 5 major-axis objects x 10 seeds no test or document uses.
OBJECTS = ("bar_a_left", "bar_a_right", "handle_b_left", "handle_b_right", "hammer_a")
SEEDS = tuple(range(7001, 7011))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="1 object x 2 seeds")
    parser.add_argument("--work", type=Path, default=None, help="session cache directory")
    parser.add_argument("--objects", default=",".join(OBJECTS))
    parser.add_argument("--seeds", default=f"{SEEDS[0]}-{SEEDS[-1]}", help="A-B or a,b,c")
    parser.add_argument("--out", type=Path, default=None, help="JSON lines per session")
    args = parser.parse_args()
    objects = ["bar_a_left"] if args.quick else args.objects.split(",")
    if args.quick:
        seeds = [SEEDS[0], SEEDS[1]]
    elif "-" in args.seeds:
        a, b = (int(v) for v in args.seeds.split("-"))
        seeds = list(range(a, b + 1))
    else:
        seeds = [int(v) for v in args.seeds.split(",")]
    work = args.work or Path(tempfile.mkdtemp(prefix="comgrasp-policy-"))
    total = len(objects) * len(seeds) * 2
    with Progress(transient=True) as bar:
        task = bar.add_task("sessions", total=total)

        def step(what: str) -> None:
            bar.update(task, advance=1, description=what)

        outcomes = run_study(work, objects, seeds, progress=step)
    for o in outcomes:
        print(json.dumps(o.to_json()))
    if args.out is not None:
        args.out.write_text("".join(json.dumps(o.to_json()) + "\n" for o in outcomes))
    table = summary(outcomes)
    for policy, entry in table.items():
        print(policy, json.dumps(entry))
    eg = table["epsilon_greedy"]["median_trials_to_best"]
    idf = table["identify"]["median_trials_to_best"]
    ratio = eg / idf if math.isfinite(eg) and math.isfinite(idf) and idf > 0 else math.nan
    print(f"trials to a validated a* (median): epsilon-greedy {eg}, identify {idf}")
    print(f"ratio epsilon-greedy / identify: {ratio:.2f}")
    print(json.dumps({"bench": "policy", "ratio": ratio, "summary": table}))


if __name__ == "__main__":
    main()
