"""Offline replay of the stability measurement: one task per trial file, on local processes or a
Dask cluster, one output row per trial next to the metrics logged online.

Each task opens only its own trial file, reads the grasp and lift clouds and ``tcp_from_camera``
at their stamps, and calls :func:`comgrasp.analysis.stability.measure_stability` with the
trial's :func:`stability_rng` -- the same call the online loop made, so an unchanged replay
equals the logged values bit for bit. Results are gathered as they complete and written
sorted by (session, episode, trial), so the output bytes do not depend on the engine.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as futures_as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, Protocol

import numpy as np
import polars as pl

from comgrasp import wellknown as wk
from comgrasp.analysis.stability import (
    FLAG_MISSING_CLOUD,
    FLAG_MISSING_TF,
    FLAG_UNREADABLE,
    StabilityResult,
    measure_stability,
    unmeasured,
)
from comgrasp.analysis.stability_params import FLOOR_FRAME_BASE, StabilityParams, stability_rng
from comgrasp.errors import ComgraspError, ReplayError

if TYPE_CHECKING:
    import numpy.typing as npt

#: Metrics compared with their online values (``online_<name>`` and ``diff_<name>``).
METRICS: Final = ("theta_deg", "z_m", "delta_theta_deg", "delta_z_m", "n_lift")

#: Output columns and their types, in order.
OUTPUT_SCHEMA: Final[dict[str, type[pl.DataType]]] = {
    "session": pl.String,
    "episode": pl.Int64,
    "trial": pl.Int64,
    "action": pl.Int64,
    "theta_deg": pl.Float64,
    "z_m": pl.Float64,
    "delta_theta_deg": pl.Float64,
    "delta_z_m": pl.Float64,
    "n_lift": pl.Int64,
    "drop": pl.Boolean,
    "stable": pl.Boolean,
    "flag": pl.String,
    "online_theta_deg": pl.Float64,
    "online_z_m": pl.Float64,
    "online_delta_theta_deg": pl.Float64,
    "online_delta_z_m": pl.Float64,
    "online_n_lift": pl.Int64,
    "online_drop": pl.Boolean,
    "online_stable": pl.Boolean,
    "online_flag": pl.String,
    "diff_theta_deg": pl.Float64,
    "diff_z_m": pl.Float64,
    "diff_delta_theta_deg": pl.Float64,
    "diff_delta_z_m": pl.Float64,
    "diff_n_lift": pl.Int64,
    "file": pl.String,
}


class TrialSource(Protocol):
    """What a task needs of an opened trial file (``comgrasp.analysis.session.Session``)."""

    def cloud_message(self, trial: int, phase: str) -> Any:
        """The cloud of a phase: ``.points``, ``.frame_id``, ``.stamp_ns``."""

    def tf(self, target: str, source: str, stamp_ns: int, *, trial: int | None = None) -> Any:
        """4 x 4 ``target_from_source`` at a stamp."""


class SessionLike(Protocol):
    """What the driver needs of an opened session."""

    @property
    def name(self) -> str:
        """Session name (the ``session`` column)."""

    @property
    def config(self) -> dict[str, Any]:
        """The ``comgrasp.config`` record."""

    @property
    def trials(self) -> pl.DataFrame:
        """One row per trial, with the online metrics."""

    @property
    def trial_files(self) -> list[Path]:
        """Trial files in trial order."""

    @property
    def path(self) -> Path:
        """Session directory."""


@dataclass(frozen=True)
class TrialTask:
    """One unit of work: a trial file and what its measurement needs (picklable)."""

    file: str
    trial: int
    episode: int | None
    seed: int
    params: StabilityParams


def open_trial_file(path: str) -> TrialSource:
    """Open one trial file as a one-trial session (the default opener of every task)."""
    from comgrasp.analysis.session import open_session

    return open_session(path)


def _camera_cloud(
    source: TrialSource, trial: int, phase: str, *, need_base: bool
) -> tuple[npt.NDArray[np.float32], np.ndarray, np.ndarray | None] | str:
    """Points, ``tcp_from_camera`` and (if needed) ``base_from_camera`` at the cloud's stamp,
    or the flag saying what is missing."""
    try:
        msg = source.cloud_message(trial, phase)
    except ComgraspError:
        return FLAG_MISSING_CLOUD
    frame = msg.frame_id or wk.FRAME_IN_HAND_OPTICAL
    stamp = int(msg.stamp_ns)
    try:
        tcp_from_camera = np.asarray(source.tf(wk.FRAME_TCP, frame, stamp, trial=trial))
        base_from_camera = (
            np.asarray(source.tf(wk.FRAME_BASE, frame, stamp, trial=trial)) if need_base else None
        )
    except ComgraspError:
        return FLAG_MISSING_TF
    return msg.points, tcp_from_camera.astype(np.float64), base_from_camera


def measure_trial(source: TrialSource, task: TrialTask) -> StabilityResult:
    """Measure one trial from an opened source; unreadable parts give a flagged result."""
    if task.episode is None or task.episode < 0:
        return unmeasured(FLAG_UNREADABLE)
    need_base = task.params.floor_frame == FLOOR_FRAME_BASE
    grasp = _camera_cloud(source, task.trial, "grasp", need_base=need_base)
    lift = _camera_cloud(source, task.trial, "lift", need_base=need_base)
    for part in (grasp, lift):
        if isinstance(part, str):
            return unmeasured(part)
    assert not isinstance(grasp, str) and not isinstance(lift, str)
    try:
        return measure_stability(
            grasp[0],
            lift[0],
            tcp_from_camera_grasp=grasp[1],
            tcp_from_camera_lift=lift[1],
            params=task.params,
            rng=stability_rng(task.seed, task.episode, task.trial),
            base_from_camera_grasp=grasp[2],
            base_from_camera_lift=lift[2],
        )
    except ValueError:
        return unmeasured(FLAG_UNREADABLE)


def replay_trial_file(
    task: TrialTask, opener: Callable[[str], TrialSource] = open_trial_file
) -> tuple[str, int, StabilityResult]:
    """Task body: open the trial's file, measure it; never raises for a bad file."""
    try:
        source = opener(task.file)
    except (ComgraspError, OSError, ValueError):
        return task.file, task.trial, unmeasured(FLAG_UNREADABLE)
    try:
        return task.file, task.trial, measure_trial(source, task)
    except (ComgraspError, OSError):
        return task.file, task.trial, unmeasured(FLAG_UNREADABLE)


# Driver --------------------------------------------------------------------------------------


def session_params(session: SessionLike, overrides: Sequence[str] = ()) -> StabilityParams:
    """The session's recorded stability parameters with ``NAME=VALUE`` overrides applied."""
    recorded = session.config.get("stability")
    try:
        params = StabilityParams.from_dict(recorded if isinstance(recorded, dict) else None)
        return params.replace_from_strings(overrides)
    except ValueError as err:
        msg = f"{session.path}: stability parameters: {err}"
        raise ReplayError(msg) from None


def session_seed(session: SessionLike) -> int:
    """The session seed of the config; ReplayError when absent (RANSAC could not be rebuilt)."""
    seed = session.config.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        msg = f"{session.path}: config has no non-negative integer 'seed' (got {seed!r})"
        raise ReplayError(msg)
    return seed


def _tasks(session: SessionLike, params: StabilityParams, seed: int) -> list[TrialTask]:
    files = {p.name: p for p in session.trial_files}
    tasks: list[TrialTask] = []
    for row in session.trials.iter_rows(named=True):
        name = row.get("file")
        path = files.get(str(name)) if name is not None else None
        if path is None:
            path = session.path / str(name)
        episode = row.get("episode")
        tasks.append(
            TrialTask(
                file=str(path),
                trial=int(row["trial"]),
                episode=None if episode is None else int(episode),
                seed=seed,
                params=params,
            )
        )
    return tasks


def _run_local(
    tasks: Sequence[TrialTask], workers: int, opener: Callable[[str], TrialSource]
) -> Iterator[tuple[str, int, StabilityResult]]:
    if workers <= 1:
        for task in tasks:
            yield replay_trial_file(task, opener)
        return
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(replay_trial_file, task, opener) for task in tasks]
        for future in futures_as_completed(futures):
            yield future.result()


def _run_dask(
    tasks: Sequence[TrialTask], scheduler: str, opener: Callable[[str], TrialSource]
) -> Iterator[tuple[str, int, StabilityResult]]:
    import importlib

    # distributed ships without type hints: hold it as Any rather than silence each call.
    dist: Any = importlib.import_module("distributed")
    try:
        client = dist.Client(scheduler, set_as_default=False, timeout=30)
    except OSError as err:
        msg = f"cannot reach the Dask scheduler at {scheduler}: {err}"
        raise ReplayError(msg) from None
    try:
        futures = [
            client.submit(
                replay_trial_file, task, opener, pure=False, key=f"stability-{i}-{task.trial}"
            )
            for i, task in enumerate(tasks)
        ]
        for future in dist.as_completed(futures, loop=client.loop):
            result: tuple[str, int, StabilityResult] = future.result()
            future.release()
            yield result
    finally:
        client.close()


def _drop_stable(
    session: SessionLike, rows: list[dict[str, Any]], valid: list[bool], params: StabilityParams
) -> None:
    """Fill ``drop``/``stable`` of replayed rows with the reward's regime rule (eq. 4.2)."""
    from comgrasp.analysis.reward import CODE_DROP, CODE_STABLE, RewardConstants, compute_rewards

    if not rows:
        return
    recorded = session.config.get("reward")
    try:
        constants = RewardConstants.from_mapping(recorded if isinstance(recorded, dict) else None)
    except ValueError as err:
        msg = f"{session.path}: reward constants: {err}"
        raise ReplayError(msg) from None
    _, codes = compute_rewards(
        np.array([r["theta_deg"] for r in rows], dtype=np.float64),
        np.array([r["z_m"] for r in rows], dtype=np.float64),
        n_lift=np.array([r["n_lift"] for r in rows], dtype=np.float64),
        is_valid=np.array(valid, dtype=bool),
        constants=constants,
        min_lift_points=params.min_lift_points,
    )
    for row, code in zip(rows, codes.tolist(), strict=True):
        row["drop"] = code == CODE_DROP
        row["stable"] = code == CODE_STABLE


def _diff(a: Any, b: Any) -> Any:
    if a is None or b is None:
        return None
    return a - b


def _row(session_name: str, online: dict[str, Any], result: StabilityResult) -> dict[str, Any]:
    row: dict[str, Any] = {
        "session": session_name,
        "episode": online.get("episode"),
        "trial": online.get("trial"),
        "action": online.get("action"),
        "theta_deg": result.theta_deg,
        "z_m": result.z_m,
        "delta_theta_deg": result.delta_theta_deg,
        "delta_z_m": result.delta_z_m,
        "n_lift": result.n_lift,
        "drop": None,
        "stable": None,
        "flag": result.flag,
        "file": online.get("file"),
    }
    for name in (*METRICS, "drop", "stable", "flag"):
        row[f"online_{name}"] = online.get(name)
    for name in METRICS:
        row[f"diff_{name}"] = _diff(row[name], row[f"online_{name}"])
    return row


def replay_sessions(
    sessions: Sequence[SessionLike],
    *,
    overrides: Sequence[str] = (),
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    opener: Callable[[str], TrialSource] = open_trial_file,
) -> pl.DataFrame:
    """Replay every trial of opened sessions; one row per trial, sorted (session, episode, trial).

    ``workers`` local processes (1: in this process), or ``scheduler`` (``tcp://host:port``)
    for a Dask distributed cluster, one task per trial file. ``opener`` opens one trial file
    in the worker (it must be picklable for workers > 1 or a scheduler).
    """
    if workers < 1:
        msg = f"--workers must be >= 1, got {workers}"
        raise ReplayError(msg)
    all_tasks: list[TrialTask] = []
    owner: dict[str, tuple[int, dict[str, Any]]] = {}
    session_of_task: list[int] = []
    per_session_params: list[StabilityParams] = []
    for index, session in enumerate(sessions):
        params = session_params(session, overrides)
        per_session_params.append(params)
        tasks = _tasks(session, params, session_seed(session))
        for task, online in zip(tasks, session.trials.iter_rows(named=True), strict=True):
            if task.file in owner:
                msg = f"{task.file}: trial file given twice"
                raise ReplayError(msg)
            owner[task.file] = (index, online)
            session_of_task.append(index)
        all_tasks.extend(tasks)

    total = len(all_tasks)
    results: dict[str, StabilityResult] = {}
    if progress is not None:
        progress(0, total)
    stream = (
        _run_dask(all_tasks, scheduler, opener)
        if scheduler
        else _run_local(all_tasks, workers, opener)
    )
    for done, (file, _trial, result) in enumerate(stream, start=1):
        results[file] = result
        if progress is not None:
            progress(done, total)

    by_session: list[list[dict[str, Any]]] = [[] for _ in sessions]
    valid_by_session: list[list[bool]] = [[] for _ in sessions]
    for task in all_tasks:
        index, online = owner[task.file]
        by_session[index].append(_row(sessions[index].name, online, results[task.file]))
        valid_by_session[index].append(online.get("is_valid") is not False)
    rows: list[dict[str, Any]] = []
    for index, session in enumerate(sessions):
        _drop_stable(session, by_session[index], valid_by_session[index], per_session_params[index])
        rows.extend(by_session[index])
    if not rows:
        return pl.DataFrame(schema=OUTPUT_SCHEMA)
    table = pl.DataFrame(rows, schema=OUTPUT_SCHEMA, orient="row")
    return table.sort(["session", "episode", "trial"], nulls_last=True, maintain_order=True)


def replay_stability(
    paths: Sequence[str | Path],
    *,
    overrides: Sequence[str] = (),
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> pl.DataFrame:
    """Open sessions (dirs, folders of sessions, or trial files) and replay their stability."""
    from comgrasp.analysis.session import open_sessions

    if not paths:
        msg = "no session given"
        raise ReplayError(msg)
    sessions = open_sessions(paths)
    return replay_sessions(
        sessions, overrides=overrides, workers=workers, scheduler=scheduler, progress=progress
    )


def write_table(table: pl.DataFrame, out: str | Path) -> Path:
    """Write a replay table as .parquet or .csv by suffix, with deterministic bytes."""
    target = Path(out)
    suffix = target.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        msg = f"{target}: output must end in .parquet or .csv"
        raise ReplayError(msg)
    target.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".parquet":
        table.write_parquet(target, compression="zstd", statistics=True)
    else:
        table.write_csv(target, float_precision=None)
    return target


def replay_stability_to_file(
    paths: Sequence[str | Path],
    out: str | Path,
    *,
    overrides: Sequence[str] = (),
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[Path, pl.DataFrame]:
    """What ``comgrasp replay stability`` runs: replay, then write the table."""
    table = replay_stability(
        paths, overrides=overrides, workers=workers, scheduler=scheduler, progress=progress
    )
    return write_table(table, out), table


def summary(table: pl.DataFrame) -> dict[str, Any]:
    """Counts the CLI prints: trials, measured, flagged by reason, max |diff| to online."""
    flags = table.filter(pl.col("flag") != "")["flag"].value_counts(sort=True)
    out: dict[str, Any] = {
        "trials": table.height,
        "measured": int(table["theta_deg"].is_not_nan().sum()) if table.height else 0,
        "flags": {str(f): int(c) for f, c in flags.iter_rows()},
    }
    for name in ("diff_theta_deg", "diff_z_m"):
        col = table[name].drop_nulls().drop_nans().abs() if table.height else table[name]
        top: Any = col.max() if len(col) else None
        out[f"max_abs_{name}"] = None if top is None else float(top)
    return out


__all__ = [
    "METRICS",
    "OUTPUT_SCHEMA",
    "SessionLike",
    "TrialSource",
    "TrialTask",
    "measure_trial",
    "open_trial_file",
    "replay_sessions",
    "replay_stability",
    "replay_stability_to_file",
    "replay_trial_file",
    "session_params",
    "session_seed",
    "summary",
    "write_table",
]
