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
from collections.abc import Sequence
from pathlib import Path

from rich.progress import Progress

from comgrasp.sim.policy_study import SessionOutcome, run_study, summary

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
    parser.add_argument("--plot", type=Path, default=None, help="PNG: sessions reached by trial")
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
    ratios = {}
    for what in ("trials_to_best", "trials_to_separated"):
        eg = table["epsilon_greedy"][f"median_{what}"]
        idf = table["identify"][f"median_{what}"]
        ok = math.isfinite(eg) and math.isfinite(idf) and idf > 0
        ratios[what] = eg / idf if ok else math.nan
        print(f"{what} (median): epsilon-greedy {eg}, identify {idf}")
    ratio = ratios["trials_to_best"]
    print(f"ratio epsilon-greedy / identify (trials to a validated a*): {ratio:.2f}")
    print(f"ratio, a* also told apart from its ties: {ratios['trials_to_separated']:.2f}")
    if args.plot is not None:
        _plot(outcomes, args.plot)
    print(json.dumps({"bench": "policy", "ratio": ratio, "ratios": ratios, "summary": table}))


def _plot(outcomes: Sequence[SessionOutcome], path: Path) -> None:
    """Share of sessions whose a* is the nearest-CoM candidate (validated; and told apart
    from its ties) after each number of training trials, per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    titles = ("a* nearest the CoM, validated", "... and told apart from its ties")
    for ax, what, title in zip(
        axes, ("trials_to_best", "trials_to_separated"), titles, strict=True
    ):
        for policy, style in (("epsilon_greedy", "--"), ("identify", "-")):
            got = [getattr(o, what) for o in outcomes if o.policy == policy]
            xs = list(range(26))
            ys = [sum(c is not None and c <= x for c in got) / max(len(got), 1) for x in xs]
            ax.step(xs, ys, style, where="post", label=policy.replace("_", "-"))
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("training trials")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("share of sessions")
    axes[0].legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)


if __name__ == "__main__":
    main()
