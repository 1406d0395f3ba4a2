"""Accuracy of the stability measurement against the twin's ground truth.

The twin knows what happened in the hand: ``pitch_true_deg`` (the object's turn phi about
link_tcp y, which the pipeline reads as dtheta = -phi) and ``dz_true_m`` (the seed's dz on
the true motion, :func:`comgrasp.sim.cell.true_delta_z_m`). This module records small twin
sessions (or reuses those already recorded), replays their stability with a chosen estimator,
and tabulates per object the error of every measured trial: median and 95th percentile of
|dtheta - true| and |dz - true|, the flagged trials and the "wrong faces" (measured, unflagged,
off by more than :data:`WRONG_FACE_DEG`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import polars as pl

from comgrasp import wellknown as wk
from comgrasp.analysis.stability.replay import replay_sessions
from comgrasp.dataset.flags import (
    FLAG_OBJECT_ABSENT,
    UNTRUSTED_FACE_FLAGS,
)
from comgrasp.dataset.loader import recorded_trialset
from comgrasp.dataset.session import open_sessions
from comgrasp.sim.accuracy_options import ACCURACY_DEFAULTS
from comgrasp.sim.cell import TwinConfig, run_twin_session
from comgrasp.storage.layout import METADATA_FILE
from comgrasp.wording import counted

#: A measured trial off by more than this (deg) has measured another face than the one held.
WRONG_FACE_DEG: Final = 10.0
#: Truth regime of "stable" (the seed's thresholds, eq. 4.2).
STABLE_DEG: Final = 5.0
STABLE_M: Final = 0.005

#: The default study: each object of the catalogue with the strategy the seed uses for it.
DEFAULT_OBJECTS: Final = (
    ("bar_a_center", wk.STRATEGY_MAJOR_AXIS),
    ("bar_a_left", wk.STRATEGY_MAJOR_AXIS),
    ("bar_a_right", wk.STRATEGY_MAJOR_AXIS),
    ("handle_b_left", wk.STRATEGY_MAJOR_AXIS),
    ("handle_b_center", wk.STRATEGY_MAJOR_AXIS),
    ("handle_b_right", wk.STRATEGY_MAJOR_AXIS),
    ("ell_a", wk.STRATEGY_MAJOR_AXIS),
    ("tee_a", wk.STRATEGY_GRID),
    ("tee_a_stem", wk.STRATEGY_GRID),
    ("hammer_a", wk.STRATEGY_GRID),
)

#: Columns of the per-object table, in order.
TABLE_COLUMNS: Final = (
    "object_id",
    "trials",
    "measured",
    "stable",
    "median_dtheta_err_stable_deg",
    "median_dtheta_err_deg",
    "p95_dtheta_err_deg",
    "median_dz_err_mm",
    "p95_dz_err_mm",
    "flagged",
    "absent",
    "wrong_face",
)


@dataclass(frozen=True)
class StudySession:
    """One twin session of the study: object, strategy, seed and where it lies."""

    object_id: str
    strategy: str
    seed: int
    path: Path


def study_sessions(
    out_dir: str | Path,
    *,
    objects: Sequence[tuple[str, str]] = DEFAULT_OBJECTS,
    seeds: Sequence[int] = (1, 2),
    trials: int = 8,
    record: bool = True,
    progress: Callable[[str], None] | None = None,
) -> list[StudySession]:
    """The sessions of a study under ``out_dir``: reused where already recorded, else recorded.

    A directory that exists is never overwritten; one without a session (no metadata.yaml)
    is an error rather than a silent re-recording.
    """
    root = Path(out_dir)
    out: list[StudySession] = []
    for seed in seeds:
        for object_id, strategy in objects:
            path = root / f"{object_id}_{strategy}_s{seed}"
            if path.exists():
                if not (path / METADATA_FILE).exists():
                    msg = f"{path}: exists but holds no session; remove it or pick another dir"
                    raise FileExistsError(msg)
            elif record:
                if progress is not None:
                    progress(f"recording {path.name}")
                config = TwinConfig(
                    object_id=object_id, strategy=strategy, trials=trials, validate=0, seed=seed
                )
                run_twin_session(config, path)
            else:
                continue
            out.append(StudySession(object_id, strategy, seed, path))
    return out


def truth_columns(trials: pl.DataFrame) -> pl.DataFrame:
    """``delta_theta_true_deg`` (= -pitch_true_deg) and ``delta_z_true_m`` of a trials table."""
    for name in ("pitch_true_deg", "dz_true_m"):
        if name not in trials.columns:
            msg = f"the trials table has no {name!r} column (not a twin session, or an old one)"
            raise ValueError(msg)
    return trials.with_columns(
        (-pl.col("pitch_true_deg").cast(pl.Float64)).alias("delta_theta_true_deg"),
        pl.col("dz_true_m").cast(pl.Float64).alias("delta_z_true_m"),
    )


def trial_errors(trials: pl.DataFrame, measured: pl.DataFrame) -> pl.DataFrame:
    """One row per executed trial: the measurement (replay table), its truth and its errors.

    ``trials``: the sessions' trials tables (session, trial, object_id, is_valid, truth);
    ``measured``: a stability replay table (session, trial, delta_theta_deg, delta_z_m, flag).
    """
    truth = truth_columns(trials).filter(
        pl.col("is_valid") & pl.col("delta_theta_true_deg").is_not_nan()
    )
    joined = truth.select(
        "session", "trial", "object_id", "delta_theta_true_deg", "delta_z_true_m"
    ).join(
        measured.select("session", "trial", "delta_theta_deg", "delta_z_m", "n_lift", "flag"),
        on=["session", "trial"],
        how="inner",
    )
    return joined.with_columns(
        (pl.col("delta_theta_deg") - pl.col("delta_theta_true_deg")).abs().alias("dtheta_err_deg"),
        ((pl.col("delta_z_m") - pl.col("delta_z_true_m")).abs() * 1000.0).alias("dz_err_mm"),
        (
            (pl.col("delta_theta_true_deg").abs() < STABLE_DEG)
            & (pl.col("delta_z_true_m").abs() < STABLE_M)
        ).alias("stable_true"),
        pl.col("delta_theta_deg").is_not_nan().alias("is_measured"),
    ).sort(["session", "trial"])


def _stat(values: pl.Series, q: float) -> float:
    x = values.drop_nulls().drop_nans().to_numpy()
    return float(np.quantile(x, q)) if x.size else float("nan")


def _summary_row(object_id: str, part: pl.DataFrame) -> dict[str, Any]:
    measured = part.filter(pl.col("is_measured"))
    stable = measured.filter(pl.col("stable_true"))
    return {
        "object_id": object_id,
        "trials": part.height,
        "measured": measured.height,
        "stable": stable.height,
        "median_dtheta_err_stable_deg": _stat(stable["dtheta_err_deg"], 0.5),
        "median_dtheta_err_deg": _stat(measured["dtheta_err_deg"], 0.5),
        "p95_dtheta_err_deg": _stat(measured["dtheta_err_deg"], 0.95),
        "median_dz_err_mm": _stat(measured["dz_err_mm"], 0.5),
        "p95_dz_err_mm": _stat(measured["dz_err_mm"], 0.95),
        "flagged": int(part["flag"].is_in(list(UNTRUSTED_FACE_FLAGS)).sum()),
        "absent": int((part["flag"] == FLAG_OBJECT_ABSENT).sum()),
        "wrong_face": int((measured["dtheta_err_deg"] > WRONG_FACE_DEG).sum()),
    }


def accuracy_table(errors: pl.DataFrame) -> pl.DataFrame:
    """Per object (sorted) and over all trials (``object_id`` = "all"): :data:`TABLE_COLUMNS`."""
    rows = [
        _summary_row(str(oid), errors.filter(pl.col("object_id") == oid))
        for oid in sorted(errors["object_id"].unique().to_list())
    ]
    rows.append(_summary_row("all", errors))
    return pl.DataFrame(rows, orient="row").select(TABLE_COLUMNS)


@dataclass(frozen=True)
class AccuracyResult:
    """Errors per trial and the per-object table of one estimator."""

    estimator: str
    errors: pl.DataFrame
    table: pl.DataFrame

    def figures(self) -> dict[str, Any]:
        """The headline figures (the "all" row) as plain numbers."""
        row = self.table.filter(pl.col("object_id") == "all").row(0, named=True)
        return {"estimator": self.estimator, **{k: row[k] for k in TABLE_COLUMNS[1:]}}


def measure_accuracy(
    paths: Sequence[str | Path],
    *,
    estimator: str,
    overrides: Sequence[str] = (),
    workers: int = 1,
) -> AccuracyResult:
    """Replay the sessions' stability with ``estimator`` and compare it with their truth."""
    sessions = open_sessions(paths)
    trials = recorded_trialset(sessions).trials
    replayed = replay_sessions(
        sessions, stability=[f"estimator={estimator}", *overrides], workers=workers
    )
    errors = trial_errors(trials, replayed)
    return AccuracyResult(estimator, errors, accuracy_table(errors))


def run_study(
    *,
    paths: Sequence[str | Path] = (),
    sessions_dir: str | Path | None = None,
    seeds: Sequence[int] = ACCURACY_DEFAULTS.seeds,
    trials: int = ACCURACY_DEFAULTS.trials,
    estimators: Sequence[str] = ACCURACY_DEFAULTS.estimators,
    overrides: Sequence[str] = (),
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> list[AccuracyResult]:
    """What ``comgrasp sim accuracy`` runs: the given sessions, or the default study recorded
    (or reused) under ``sessions_dir``, measured with each estimator."""
    chosen = [Path(p) for p in paths]
    if sessions_dir is not None:
        study = study_sessions(sessions_dir, seeds=seeds, trials=trials, progress=progress)
        chosen.extend(s.path for s in study)
    if not chosen:
        msg = "give sessions to measure, or a directory to record the study's sessions in"
        raise ValueError(msg)
    results = []
    for estimator in estimators:
        if progress is not None:
            progress(f"replaying {counted(len(chosen), 'session')} with estimator {estimator!r}")
        results.append(
            measure_accuracy(chosen, estimator=estimator, overrides=overrides, workers=workers)
        )
    return results


def format_table(table: pl.DataFrame) -> str:
    """The table as aligned text: degrees and millimetres with two decimals."""
    header = [
        "object",
        "trials",
        "meas",
        "stable",
        "med|dth|st",
        "med|dth|",
        "p95|dth|",
        "med|dz|mm",
        "p95|dz|mm",
        "flagged",
        "absent",
        "wrong",
    ]
    lines = [header]
    for row in table.iter_rows():
        lines.append(
            [str(row[0]), *(f"{v:.2f}" if isinstance(v, float) else str(v) for v in row[1:])]
        )
    widths = [max(len(line[i]) for line in lines) for i in range(len(header))]
    return "\n".join(
        "  ".join(
            cell.rjust(w) if i else cell.ljust(w)
            for i, (cell, w) in enumerate(zip(line, widths, strict=True))
        )
        for line in lines
    )


__all__ = [
    "DEFAULT_OBJECTS",
    "TABLE_COLUMNS",
    "WRONG_FACE_DEG",
    "AccuracyResult",
    "StudySession",
    "accuracy_table",
    "format_table",
    "measure_accuracy",
    "run_study",
    "study_sessions",
    "trial_errors",
    "truth_columns",
]
