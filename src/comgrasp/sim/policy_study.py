"""Epsilon-greedy against the identify policy on twin sessions of the same seeds.

Per session (object, seed, policy), from the recorded trials alone and the twin's truth:
the number of training trials after which a* by the seed's rule (5.2 of seed file
000_9de0d789c8269500.txt) is, and stays, the valid candidate nearest the true CoM along the
axis, with its validation passed (None: not reached); the CoM interval's width and whether
it covers the truth after the first 10 and 25 training trials; the training success rate.
Sessions are recorded once into ``work`` and read back from there on later runs.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

#: The training-trial counts at which the CoM interval is judged.
CHECKPOINTS = (10, 25)
#: a* counts as validated when at least this share of its validation trials was stable.
VALIDATED_SHARE = 0.8


@dataclass(frozen=True)
class SessionOutcome:
    """What one session says about its policy (see the module docstring)."""

    object_id: str
    seed: int
    policy: str
    trials_to_best: int | None
    #: ... and told apart from every other tried candidate (no Wilson overlap, seed 5.2)
    trials_to_separated: int | None
    width_mm: dict[int, float]
    covered: dict[int, bool | None]
    success_rate: float
    nearest: int | None
    best: int | None

    def to_json(self) -> dict[str, Any]:
        """A plain dict (the study's JSON lines)."""
        return {
            "object_id": self.object_id,
            "seed": self.seed,
            "policy": self.policy,
            "trials_to_best": self.trials_to_best,
            "trials_to_separated": self.trials_to_separated,
            "width_mm": {str(k): v for k, v in self.width_mm.items()},
            "covered": {str(k): v for k, v in self.covered.items()},
            "success_rate": self.success_rate,
            "nearest": self.nearest,
            "best": self.best,
        }


def record(
    work: Path, object_id: str, seed: int, policy: str, *, trials: int = 25, validate: int = 5
) -> Path:
    """The session of (object, seed, policy) under ``work``, recorded where absent."""
    from comgrasp.sim.cell import TwinConfig, run_twin_session

    out = work / f"{object_id}_{seed}_{policy}"
    offsets = out / "offsets.json"
    if offsets.is_file():
        return out
    config = TwinConfig(
        object_id=object_id,
        trials=trials,
        validate=validate,
        seed=seed,
        exploration=policy,
        compression="lz4",
    )
    session = run_twin_session(config, out, overwrite=out.exists())
    cands = [
        {"action": c.index, "offset_m": c.offset_m, "valid": c.is_valid} for c in session.candidates
    ]
    offsets.write_text(json.dumps(cands))
    return out


def analyse(path: Path, object_id: str, seed: int, policy: str) -> SessionOutcome:
    """The :class:`SessionOutcome` of a recorded session."""
    from comgrasp.analysis.com.estimate import com_from_trials
    from comgrasp.analysis.statistics.stats import summarize
    from comgrasp.dataset.trialset import has_outcome, load_trials

    ts = load_trials([path])
    trials = ts.trials.filter(has_outcome()).sort("trial")
    train = trials.filter(pl.col("phase") == "train")
    cands = json.loads((path / "offsets.json").read_text())
    widths: dict[int, float] = {}
    covered: dict[int, bool | None] = {}
    truth = None
    for n in CHECKPOINTS:
        part = train.head(n)
        est = com_from_trials(
            part, objects=ts.objects, configs=ts.configs, rng=np.random.default_rng(0), n_boot=10
        )[0][1]
        truth = getattr(est, "truth_m", None)
        ci = getattr(est, "ci_m", None)
        widths[n] = math.nan if ci is None else 1000.0 * (ci[1] - ci[0])
        covered[n] = None if ci is None or truth is None else bool(ci[0] <= truth <= ci[1])
    valid = [c for c in cands if c["valid"]]
    nearest = (
        None
        if truth is None or not valid
        else min(valid, key=lambda c: abs(c["offset_m"] - truth))["action"]
    )
    bests: list[Any] = []
    alone: list[bool] = []
    for t in range(1, train.height + 1):
        stats = summarize(train.head(t), by="action", phase="train")
        bests.append(stats.best)
        alone.append(not stats.indistinguishable)
    final = None if not bests or bests[-1] is None else int(bests[-1])
    val = trials.filter(pl.col("phase") == "validate")
    validated = val.height > 0 and _share_stable(val) >= VALIDATED_SHARE
    reached: int | None = None
    if nearest is not None and final == nearest and validated:
        t = len(bests)
        while t > 0 and bests[t - 1] == nearest:
            t -= 1
        reached = t + 1
    separated: int | None = None
    if reached is not None and alone[-1]:
        t = len(bests)
        while t > 0 and bests[t - 1] == nearest and alone[t - 1]:
            t -= 1
        separated = t + 1
    success = _share_stable(train) if train.height else math.nan
    return SessionOutcome(
        object_id, seed, policy, reached, separated, widths, covered, success, nearest, final
    )


def _share_stable(trials: pl.DataFrame) -> float:
    return float(np.mean(trials["regime"].to_numpy() == "stable"))


def run_study(
    work: Path,
    objects: Sequence[str],
    seeds: Sequence[int],
    *,
    policies: Sequence[str] = ("epsilon_greedy", "identify"),
    trials: int = 25,
    progress: Callable[[str], None] | None = None,
) -> list[SessionOutcome]:
    """Every (object, seed, policy): recorded once into ``work``, then analysed."""
    work.mkdir(parents=True, exist_ok=True)
    out: list[SessionOutcome] = []
    for object_id in objects:
        for seed in seeds:
            for policy in policies:
                if progress is not None:
                    progress(f"{object_id} seed {seed} {policy}")
                path = record(work, object_id, seed, policy, trials=trials)
                out.append(analyse(path, object_id, seed, policy))
    return out


def summary(outcomes: Sequence[SessionOutcome]) -> dict[str, dict[str, Any]]:
    """Per policy: median trials to a* (sessions not reaching it counted as never: the
    median is over all, with "not reached" above every count), the share reached, the
    mean width and coverage at each checkpoint, the mean success rate."""
    out: dict[str, dict[str, Any]] = {}
    for policy in dict.fromkeys(o.policy for o in outcomes):
        rows = [o for o in outcomes if o.policy == policy]
        entry: dict[str, Any] = {"sessions": len(rows)}
        for what in ("trials_to_best", "trials_to_separated"):
            got = [getattr(o, what) for o in rows]
            counts = sorted(math.inf if c is None else c for c in got)
            entry[f"median_{what}"] = float(np.median(counts)) if counts else math.nan
            entry[f"reached_{what}"] = sum(c is not None for c in got)
        entry.update(
            {
                "success_rate": float(np.mean([o.success_rate for o in rows])),
            }
        )
        for n in CHECKPOINTS:
            judged = [o.covered[n] for o in rows if o.covered[n] is not None]
            widths = [o.width_mm[n] for o in rows if math.isfinite(o.width_mm[n])]
            entry[f"intervals_{n}"] = len(judged)
            entry[f"covered_{n}"] = sum(bool(c) for c in judged)
            entry[f"median_width_mm_{n}"] = float(np.median(widths)) if widths else math.nan
        out[policy] = entry
    return out


__all__ = ["CHECKPOINTS", "SessionOutcome", "analyse", "record", "run_study", "summary"]
