"""Benchmark: vectorized ablation sweep vs a Python loop of per-configuration scalar replays.

Both run on the same synthetic trial sequence (1,000 trials) in the same process: the
vectorized ``ablate_sequence`` on all 10,000 configurations, the loop of scalar
``replay_sequence`` calls on a subset (its per-configuration time times 10,000 is what the
loop would take). Best of a few repeats each, on a shared machine.
Prints the figures and, as the last line, one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from typing import cast

import numpy as np
import polars as pl

from comgrasp.analysis.learning.ablation import (
    AblationGrid,
    ablate_sequence,
    replay_sequence,
    sequence_from_trials,
    sweep_sequence,
)
from comgrasp.analysis.learning.qlearning import QTable
from comgrasp.analysis.synthetic import synthetic_trials
from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.dataset.reward_constants import RewardConstants
from comgrasp.dataset.stability_params import MIN_LIFT_POINTS as MIN_LIFT


def _grid(per_axis: int) -> AblationGrid:
    return AblationGrid(
        alpha=tuple(np.linspace(0.01, 0.5, per_axis).tolist()),
        gamma=tuple(np.linspace(0.0, 0.99, per_axis).tolist()),
        reward={
            "r_drop": tuple(np.linspace(-3000.0, -200.0, per_axis).tolist()),
            "k_theta": tuple(np.linspace(0.0, 100.0, per_axis).tolist()),
        },
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="smaller run, under 30 s")
    args = parser.parse_args()
    n_trials = 1000
    per_axis = 10  # 10,000 configurations, in both modes (it takes well under a second)
    n_loop = 30 if args.quick else 200
    repeats = 3 if args.quick else 5

    trials = synthetic_trials(np.random.default_rng(0), n_trials=n_trials)
    seq = sequence_from_trials(trials)
    grid = _grid(per_axis)
    configs = grid.configurations()
    n_cfg = grid.size

    def best_of(fn: Callable[[], object]) -> tuple[float, object]:
        times, out = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = fn()
            times.append(time.perf_counter() - t0)
        return min(times), out

    t_sweep, q_any = best_of(lambda: sweep_sequence(seq, configs, min_lift_points=MIN_LIFT))
    q = np.asarray(q_any)
    t_vec, table_any = best_of(lambda: ablate_sequence(seq, grid, min_lift_points=MIN_LIFT))
    table = cast("pl.DataFrame", table_any)

    pick = np.linspace(0, n_cfg - 1, n_loop).astype(int)

    def loop() -> list[QTable]:
        out = []
        for c in pick:
            params = QLearningParams(
                alpha=float(configs["alpha"][c]), gamma=float(configs["gamma"][c])
            )
            consts = RewardConstants(
                r_drop=float(configs["r_drop"][c]), k_theta=float(configs["k_theta"][c])
            )
            out.append(
                replay_sequence(
                    seq, params=params, constants=consts, min_lift_points=MIN_LIFT
                ).result.table
            )
        return out

    t_loop, tables_any = best_of(loop)
    loop_q = cast("list[QTable]", tables_any)
    exact = all(
        q[0, :, c].tolist() == tbl.q_values(seq.states[0]).tolist()
        for c, tbl in zip(pick, loop_q, strict=True)
    )

    per_vec = t_vec / n_cfg
    per_loop = t_loop / n_loop
    ratio = per_loop / per_vec
    print(f"trials: {n_trials}, configurations: {n_cfg}")
    print(f"sweep_sequence (final Q only): {t_sweep:.3f} s")
    print(f"ablate_sequence (sweep + a*, tau, table): {t_vec:.3f} s, {table.height} rows")
    print(f"  = {per_vec * 1e6:.1f} us per configuration (best of {repeats})")
    print(f"python loop: {n_loop} configurations in {t_loop:.3f} s ({per_loop * 1e3:.2f} ms each)")
    print(f"loop extrapolated to all configurations: {per_loop * n_cfg:.1f} s")
    print(f"speed-up: {ratio:.0f}x; identical Q values: {exact}")
    print(
        json.dumps(
            {
                "bench": "ablation",
                "ratio": round(ratio, 1),
                "target": 100,
                "configurations": n_cfg,
                "trials": n_trials,
                "sweep_s": round(t_sweep, 4),
                "ablate_s": round(t_vec, 4),
                "loop_ms_per_config": round(per_loop * 1e3, 3),
                "exact": exact,
                "quick": args.quick,
            }
        )
    )


if __name__ == "__main__":
    main()
