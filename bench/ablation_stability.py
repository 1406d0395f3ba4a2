"""Benchmark: the stability x reward/learning ablation (cold and warm cache) vs a naive loop.

4 stability configurations x 1,000 reward / learning configurations over the fixture
sessions. Cold: an empty measurement cache (every cloud measured once per stability
configuration, then the vectorized sweep). Warm: the same stability configurations with
1,000 other reward / learning configurations (every measurement read from the cache). The
naive loop measures every cloud for every configuration and replays it with the scalar
Q-learning path: its cost is measured on a sample (one uncached measurement pass, a few
hundred scalar replays) and extrapolated to all configurations. Figures from a shared machine.
Prints where the time goes and, as the last line, one JSON object.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import polars as pl

from comgrasp.analysis.learning.ablation import AblationGrid, replay_sequence, sequences_from_trials
from comgrasp.analysis.stability.measure_cache import MeasureCache, file_digest
from comgrasp.dataset.qlearning_params import QLearningParams
from comgrasp.dataset.reward import RewardConstants
from comgrasp.dataset.session import open_sessions
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.analysis.stability.replay import replay_sessions
from comgrasp.analysis.learning.sweep import StabilityGrid, ablate
from comgrasp.dataset.trialset import check_columns, load_trials
from comgrasp.storage.layout import list_trial_files

FIXTURES = Path(__file__).resolve().parents[1] / "datasets" / "fixtures"


def _grid(n: int, r_drops: tuple[float, float]) -> AblationGrid:
    """n^3 configurations: alpha x gamma x r_drop."""
    return AblationGrid(
        alpha=tuple(np.linspace(0.01, 0.5, n).tolist()),
        gamma=tuple(np.linspace(0.0, 0.99, n).tolist()),
        reward={"r_drop": tuple(np.linspace(r_drops[0], r_drops[1], n).tolist())},
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="one session, 2 x 125 configurations")
    args = parser.parse_args()
    sessions = sorted(p for p in FIXTURES.iterdir() if (p / "metadata.yaml").is_file())
    if not sessions:
        raise SystemExit("no fixture session under datasets/fixtures (run `make fixtures`)")
    if args.quick:
        sessions = sessions[-1:]
        stab = StabilityGrid.parse(["sor_k=8,16"])
        per_axis, n_scalar = 5, 50
    else:
        stab = StabilityGrid.parse(["sor_k=8,16", "ransac_threshold_m=0.003,0.005"])
        per_axis, n_scalar = 10, 300
    grid = _grid(per_axis, (-3000.0, -200.0))
    other = _grid(per_axis, (-2900.0, -100.0))
    n_cfg = stab.size * grid.size

    with tempfile.TemporaryDirectory() as tmp:
        cache = MeasureCache(Path(tmp) / "cache")
        cold_t: dict[str, float] = {}
        t0 = time.perf_counter()
        cold = ablate(sessions, grid, stab, cache=cache, timings=cold_t)
        t_cold = time.perf_counter() - t0
        misses = cache.misses
        warm_t: dict[str, float] = {}
        t0 = time.perf_counter()
        warm = ablate(sessions, other, stab, cache=cache, timings=warm_t)
        t_warm = time.perf_counter() - t0
        hits = cache.hits

    t0 = time.perf_counter()
    for s in sessions:
        for f in list_trial_files(s, partial=False):
            file_digest(f)
    t_hash = time.perf_counter() - t0

    # naive: one uncached measurement pass of the first stability configuration ...
    opened = open_sessions(sessions)
    recorded = load_trials(sessions)
    variant = stab.configurations(
        SessionConfig.from_mapping(recorded.configs[opened[0].name]).stability
    )[0]
    cfgs = [
        SessionConfig.from_mapping(recorded.configs[s.name]).replace(stability=variant)
        for s in opened
    ]
    t0 = time.perf_counter()
    table = replay_sessions(opened, configs=cfgs)
    t_measure = time.perf_counter() - t0
    seqs = sequences_from_trials(
        check_columns(table, source="replay"), candidates=recorded.candidates
    )
    # ... and scalar replays of a sample of configurations (every session each)
    configs = grid.configurations()
    pick = np.linspace(0, grid.size - 1, n_scalar).astype(int)
    first = cold.filter(pl.col("stability_config") == 0)
    agree = True
    t0 = time.perf_counter()
    for c in pick:
        params = QLearningParams(alpha=float(configs["alpha"][c]), gamma=float(configs["gamma"][c]))
        consts = RewardConstants(r_drop=float(configs["r_drop"][c]))
        for seq, cfg in zip(seqs, cfgs, strict=True):
            rep = replay_sequence(
                seq, params=params, constants=consts, min_lift_points=cfg.min_lift_points
            )
            row = first.filter((pl.col("session") == seq.session) & (pl.col("config") == int(c)))
            agree &= bool(row["best_q"].item() == rep.best_q)
    t_scalar = (time.perf_counter() - t0) / n_scalar
    naive = n_cfg * (t_measure + t_scalar)
    ratio = naive / t_cold

    n_trials = recorded.trials.height
    print(f"sessions: {len(sessions)}, trials: {n_trials}")
    print(f"configurations: {stab.size} stability x {grid.size} reward/learning = {n_cfg}")
    print(f"cold sweep: {t_cold:.2f} s ({cold.height} rows, {misses} measurements)")
    for phase, secs in sorted(cold_t.items()):
        print(f"  {phase}: {secs:.2f} s")
    print(f"warm sweep: {t_warm:.2f} s ({warm.height} rows, {hits} cache hits)")
    for phase, secs in sorted(warm_t.items()):
        print(f"  {phase}: {secs:.2f} s")
    print(f"  of which hashing the trial files: {t_hash:.2f} s")
    print(f"naive: measure every cloud {t_measure:.2f} s + scalar replay {t_scalar * 1e3:.2f} ms")
    print(f"  per configuration, x {n_cfg} = {naive:.0f} s extrapolated")
    print(f"speed-up cold: {ratio:.0f}x; warm sweep {t_warm:.2f} s; a* Q agree: {agree}")
    print(
        json.dumps(
            {
                "bench": "ablation_stability",
                "ratio": round(ratio, 1),
                "target": 50,
                "warm_s": round(t_warm, 3),
                "warm_target_s": 2.0,
                "cold_s": round(t_cold, 3),
                "naive_s": round(naive, 1),
                "configurations": n_cfg,
                "trials": n_trials,
                "cold_phases_s": {k: round(v, 3) for k, v in sorted(cold_t.items())},
                "warm_phases_s": {k: round(v, 3) for k, v in sorted(warm_t.items())},
                "agree": agree,
                "quick": args.quick,
            }
        )
    )


if __name__ == "__main__":
    main()
