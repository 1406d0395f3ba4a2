"""The measured pitch on strongly turned trials, against the twin's truth, per setting.

docs/stability.md, "Strongly turned trials": at true turns of 25-60 degrees the seed's
estimator errs by 2-3 degrees; this re-measures exactly those trials of recorded twin
sessions under other stability settings (e.g. ``refit_slab_m=0.0015``) and reports the
error |dtheta - (-pitch_true_deg)| per setting and the trials it loses (unmeasured). Run as
``python -m comgrasp.sim.turned_study SETTING... -- SESSION...``.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

#: The true turns studied (degrees).
TURNED_DEG = (25.0, 60.0)


def turned_errors(
    sessions: Sequence[Path], settings: Sequence[Sequence[str]]
) -> list[dict[str, Any]]:
    """Per setting (a list of ``NAME=VALUE``; [] is the session's own): n, p50, p95, max of
    the error on the turned trials, and how many of them it left unmeasured."""
    from comgrasp.dataset.session import open_session
    from comgrasp.analysis.stability.replay import (
        TrialTask,
        replay_trial_file,
        session_params,
        session_seed,
    )

    tasks: list[tuple[Any, float, str]] = []
    for path in sessions:
        session = open_session(path)
        rows = session.trials.filter(
            pl.col("is_valid").fill_null(False)
            & pl.col("pitch_true_deg").abs().is_between(*TURNED_DEG)
        )
        files = {p.name: p for p in session.trial_files}
        for row in rows.iter_rows(named=True):
            tasks.append((session, float(row["pitch_true_deg"]), str(files[row["file"]])))
            tasks[-1] = (*tasks[-1][:2], f"{tasks[-1][2]}|{row['trial']}|{row['episode']}")
    out: list[dict[str, Any]] = []
    for setting in settings:
        errors: list[float] = []
        lost = 0
        for session, truth, where in tasks:
            file, trial, episode = where.split("|")
            params = session_params(session, list(setting))
            task = TrialTask(file, int(trial), int(episode), session_seed(session), params)
            got = replay_trial_file(task).result.delta_theta_deg
            if math.isfinite(got):  # dtheta's truth is -pitch_true_deg (sim.accuracy)
                errors.append(abs(got + truth))
            else:
                lost += 1
        e = np.asarray(errors)
        out.append(
            {
                "setting": " ".join(setting) or "seed",
                "trials": len(tasks),
                "measured": int(e.size),
                "unmeasured": lost,
                "p50_deg": float(np.percentile(e, 50)) if e.size else math.nan,
                "p95_deg": float(np.percentile(e, 95)) if e.size else math.nan,
                "max_deg": float(e.max()) if e.size else math.nan,
            }
        )
    return out


def main(argv: Sequence[str]) -> None:
    """``SETTING... -- SESSION...``; a SETTING is ``seed`` or ``NAME=VALUE[,NAME=VALUE]``."""
    split = list(argv).index("--")
    settings = [[] if s == "seed" else s.split(",") for s in argv[:split]]
    for row in turned_errors([Path(p) for p in argv[split + 1 :]], settings):
        print(json.dumps(row))


if __name__ == "__main__":
    main(sys.argv[1:])
