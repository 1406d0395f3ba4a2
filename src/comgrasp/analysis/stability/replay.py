"""Offline replay of the stability measurement: one task per trial file, on local processes or a
Dask cluster, one output row per trial next to the metrics logged online.

Each task opens only its own trial file, reads the grasp and lift clouds and ``tcp_from_camera``
at their stamps, and calls :func:`comgrasp.analysis.stability.measure.measure_stability` with the
trial's :func:`stability_rng` -- the same call the online loop made, so an unchanged replay
equals the logged values bit for bit. Results are gathered as they complete and written
sorted by (session, episode, trial), so the output bytes do not depend on the engine.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Collection, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed as futures_as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, NamedTuple, Protocol, Unpack

import numpy as np
import polars as pl

from comgrasp import wellknown as wk
from comgrasp.analysis.stability.measure import (
    StabilityResult,
    measure_stability,
    unmeasured,
)
from comgrasp.analysis.stability.measure_cache import MeasureCache, entry_key
from comgrasp.analysis.stability.replay_options import (
    REPLAY_KEYS,
    ReplayOptions,
    check_options,
)
from comgrasp.dataset import schema as trials_schema
from comgrasp.dataset.flags import (
    FLAG_MISSING_CLOUD,
    FLAG_MISSING_TF,
    FLAG_NOT_EXECUTED,
    FLAG_UNREADABLE,
)
from comgrasp.dataset.outcomes import derive_outcomes
from comgrasp.dataset.session import open_session, open_sessions
from comgrasp.dataset.session_config import SessionConfig
from comgrasp.dataset.stability_params import FLOOR_FRAME_BASE, StabilityParams, stability_rng
from comgrasp.errors import (
    ComgraspError,
    DamagedFileError,
    DamagedTrial,
    ReplayError,
    SessionError,
)

if TYPE_CHECKING:
    import numpy.typing as npt


#: Metrics compared with their online values (``online_<name>`` and ``diff_<name>``).
METRICS: Final = trials_schema.MEASURED

#: Columns of a replayed table: the trials schema, then the online values and differences
#: (source-specific extra columns of the sessions sit between the two).
OUTPUT_SCHEMA: Final[dict[str, type[pl.DataType]]] = {
    **trials_schema.SCHEMA,
    **{c.name: c.dtype for c in trials_schema.REPLAY_COLUMNS},
}


class TrialSource(Protocol):
    """What a task needs of an opened trial file (``comgrasp.dataset.session.Session``)."""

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
    #: False for an invalid candidate's row: nothing was grasped, so there are no clouds to
    #: read (and none is missing); its logged row stays as it is (:func:`replayed_trials`)
    executed: bool = True


def open_trial_source(path: str) -> TrialSource:
    """Open one trial file as a one-trial session (the default opener of every task)."""
    return open_session(path)


class TaskResult(NamedTuple):
    """What one task gives back: the measurement and, for a damaged or unreadable trial file,
    one line naming the file, the trial and what was wrong (None when the file read clean).

    ``damaged``: the file itself is damaged or unreadable (not merely lacking a message, as
    an aborted trial lacks its lift cloud); ``reason`` is the problem without file and trial.
    """

    file: str
    trial: int
    result: StabilityResult
    problem: str | None
    damaged: bool = False
    reason: str = ""


def _reasons_text(task: TrialTask, reasons: Sequence[str]) -> str:
    """``reason; reason``: the reader's texts without their repeated file name."""
    texts: list[str] = []
    for reason in reasons:
        for lead in (f"{task.file}, trial {task.trial}, ", f"{task.file}, ", f"{task.file}: "):
            if reason.startswith(lead):
                reason = reason[len(lead) :]
                break
        texts.append(" ".join(reason.split()))
    return "; ".join(texts)


def _problem_line(task: TrialTask, reasons: Sequence[str]) -> str:
    """``FILE, trial N: reason; reason``: the reader's texts without their repeated file name."""
    return f"{task.file}, trial {task.trial}: {_reasons_text(task, reasons)}"


def _why(err: ComgraspError) -> str:
    """The reader's reason without the file and trial the line names already."""
    if isinstance(err, SessionError):
        where = "" if err.offset is None else f" at offset {err.offset}"
        return f"{err.reason}{where}"
    return str(err)


class _Missing(NamedTuple):
    """What a cloud read lacked: the flag, the reader's reason, and whether the file's bytes
    were damaged (:class:`~comgrasp.errors.DamagedFileError`) or merely lacked the part."""

    flag: str
    why: str
    damaged: bool


def _camera_cloud(
    source: TrialSource, trial: int, phase: str, *, need_base: bool
) -> tuple[npt.NDArray[np.float32], np.ndarray, np.ndarray | None] | _Missing:
    """Points, ``tcp_from_camera`` and (if needed) ``base_from_camera`` at the cloud's stamp,
    or what is missing."""
    try:
        msg = source.cloud_message(trial, phase)
    except ComgraspError as err:
        hurt = isinstance(err, DamagedFileError)
        return _Missing(FLAG_MISSING_CLOUD, f"{phase} cloud: {_why(err)}", hurt)
    frame = msg.frame_id or wk.FRAME_IN_HAND_OPTICAL
    stamp = int(msg.stamp_ns)
    try:
        tcp_from_camera = np.asarray(source.tf(wk.FRAME_TCP, frame, stamp, trial=trial))
        base_from_camera = (
            np.asarray(source.tf(wk.FRAME_BASE, frame, stamp, trial=trial)) if need_base else None
        )
    except ComgraspError as err:
        hurt = isinstance(err, DamagedFileError)
        return _Missing(FLAG_MISSING_TF, f"{phase} cloud's transform: {_why(err)}", hurt)
    return msg.points, tcp_from_camera.astype(np.float64), base_from_camera


def _measure(source: TrialSource, task: TrialTask) -> tuple[StabilityResult, str | None]:
    """The measurement and, when a part could not be read or measured, why."""
    result, why, _ = _measure_checked(source, task)
    return result, why


def _measure_checked(
    source: TrialSource, task: TrialTask
) -> tuple[StabilityResult, str | None, bool]:
    """:func:`_measure`, and whether what could not be read was damaged bytes."""
    if not task.executed:
        return unmeasured(FLAG_NOT_EXECUTED), None, False
    if task.episode is None or task.episode < 0:
        return unmeasured(FLAG_UNREADABLE), None, False
    need_base = task.params.floor_frame == FLOOR_FRAME_BASE
    grasp = _camera_cloud(source, task.trial, "grasp", need_base=need_base)
    if isinstance(grasp, _Missing):
        return unmeasured(grasp.flag), grasp.why, grasp.damaged
    lift = _camera_cloud(source, task.trial, "lift", need_base=need_base)
    if isinstance(lift, _Missing):
        return unmeasured(lift.flag), lift.why, lift.damaged
    try:
        result = measure_stability(
            grasp[0],
            lift[0],
            tcp_from_camera_grasp=grasp[1],
            tcp_from_camera_lift=lift[1],
            params=task.params,
            rng=stability_rng(task.seed, task.episode, task.trial),
            base_from_camera_grasp=grasp[2],
            base_from_camera_lift=lift[2],
        )
    except ValueError as err:
        return unmeasured(FLAG_UNREADABLE), f"cannot measure the clouds: {err}", False
    return result, None, False


def measure_trial(source: TrialSource, task: TrialTask) -> StabilityResult:
    """Measure one trial from an opened source; unreadable parts give a flagged result."""
    return _measure(source, task)[0]


def replay_trial_file(
    task: TrialTask, opener: Callable[[str], TrialSource] = open_trial_source
) -> TaskResult:
    """Task body: open the trial's file, measure it; never raises for a bad file, but says
    what was wrong with it (the reader's error, or the problems of a salvaged file)."""
    try:
        source = opener(task.file)
    except (ComgraspError, OSError, ValueError) as err:
        why = _why(err) if isinstance(err, ComgraspError) else getattr(err, "strerror", None)
        reasons = [f"cannot open: {why or err}"]
        return TaskResult(
            task.file,
            task.trial,
            unmeasured(FLAG_UNREADABLE),
            _problem_line(task, reasons),
            damaged=True,
            reason=_reasons_text(task, reasons),
        )
    found = [str(p) for p in getattr(source, "problems", ())]
    try:
        result, why, hurt = _measure_checked(source, task)
    except (ComgraspError, OSError) as err:
        result, why, hurt = unmeasured(FLAG_UNREADABLE), str(err), True
    reasons = [*found, *([] if why is None else [why])]
    return TaskResult(
        task.file,
        task.trial,
        result,
        _problem_line(task, reasons) if reasons else None,
        damaged=bool(getattr(source, "damaged", ())) or hurt,  # lost data, not a note
        reason=_reasons_text(task, reasons),
    )


# Driver --------------------------------------------------------------------------------------


def replay_config(
    session: SessionLike, stability: Sequence[str] = (), reward: Sequence[str] = ()
) -> SessionConfig:
    """The session's config with ``NAME=VALUE`` stability and reward overrides applied."""
    source = str(session.path)
    cfg = SessionConfig.from_mapping(session.config, source=source)
    return cfg.with_overrides(stability=stability, reward=reward, source=source)


def replay_configs(sessions: Sequence[SessionLike], options: ReplayOptions) -> list[SessionConfig]:
    """Each session's :func:`replay_config` under the ``stability`` and ``reward`` of
    ``options``: the configs a replay with those options measures and scores under."""
    stability, reward = options.get("stability", ()), options.get("reward", ())
    return [replay_config(s, stability, reward) for s in sessions]


def session_seed(session: SessionLike) -> int:
    """The session seed of the config; ReplayError when absent (RANSAC could not be rebuilt)."""
    seed = session.config.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        msg = f"{session.path}: config has no non-negative integer 'seed' (got {seed!r})"
        raise ReplayError(msg)
    return seed


def _kept_trials(session: SessionLike, skip: Collection[str]) -> pl.DataFrame:
    """The session's trials without the rows of the files in ``skip`` (full paths)."""
    if not skip or "file" not in session.trials.columns:
        return session.trials
    wanted = {str(f) for f in skip}
    names = sorted(p.name for p in session.trial_files if str(p) in wanted)
    if not names:
        return session.trials
    return session.trials.filter(~pl.col("file").is_in(names).fill_null(False))


def _tasks(
    session: SessionLike, params: StabilityParams, seed: int, skip: Collection[str] = ()
) -> list[TrialTask]:
    files = {p.name: p for p in session.trial_files}
    tasks: list[TrialTask] = []
    for row in _kept_trials(session, skip).iter_rows(named=True):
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
                executed=row.get("is_valid") is not False,
            )
        )
    return tasks


def _run_local(
    tasks: Sequence[TrialTask], workers: int, opener: Callable[[str], TrialSource]
) -> Iterator[TaskResult]:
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
) -> Iterator[TaskResult]:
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
            result: TaskResult = future.result()
            future.release()
            yield result
    finally:
        client.close()


def _whole(trials: pl.DataFrame) -> pl.DataFrame:
    """A session's trials with every schema column (absent ones null), schema first."""
    adds = [
        pl.lit(None, dtype=t).alias(n)
        for n, t in trials_schema.SCHEMA.items()
        if n not in trials.columns
    ]
    full = trials.with_columns(adds) if adds else trials
    casts = [pl.col(n).cast(t) for n, t in trials_schema.SCHEMA.items() if full.schema[n] != t()]
    full = full.with_columns(casts) if casts else full
    extra = [c for c in full.columns if c not in trials_schema.SCHEMA]
    return full.select([*trials_schema.SCHEMA, *extra])


def replayed_trials(
    trials: pl.DataFrame, results: Sequence[StabilityResult], config: SessionConfig
) -> pl.DataFrame:
    """One session's trials table with the metrics of ``results`` (one per row, in order),
    the outcomes recomputed under ``config``, and the online values and differences."""
    full = _whole(trials)
    online = full.select(
        [pl.col(n).alias(f"online_{n}") for n in (*METRICS, *trials_schema.DERIVED, "flag")]
    )
    fresh = pl.DataFrame(
        {
            "theta_deg": [r.theta_deg for r in results],
            "z_m": [r.z_m for r in results],
            "delta_theta_deg": [r.delta_theta_deg for r in results],
            "delta_z_m": [r.delta_z_m for r in results],
            "n_lift": [r.n_lift for r in results],
            "flag": [r.flag for r in results],
        },
        schema={n: trials_schema.SCHEMA[n] for n in (*METRICS, "flag")},
    )
    executed = full.get_column("is_valid").fill_null(True)
    kept = [  # a candidate that was never executed has nothing to measure: its row stays
        fresh.get_column(n).zip_with(executed, full.get_column(n)).alias(n) for n in fresh.columns
    ]
    table = derive_outcomes(full.with_columns(kept), config)
    table = table.with_columns(online.get_columns())
    diffs = [(pl.col(n) - pl.col(f"online_{n}")).alias(f"diff_{n}") for n in (*METRICS, "reward")]
    return table.with_columns(diffs)


def _task_results(
    tasks: Sequence[TrialTask],
    *,
    workers: int,
    scheduler: str | None,
    opener: Callable[[str], TrialSource],
    cache: MeasureCache | None,
    progress: Callable[[int, int], None] | None,
    warn: Callable[[str], None] | None = None,
    damaged: Callable[[TaskResult], None] | None = None,
) -> dict[str, StabilityResult]:
    """Measurements of every task by file: cached ones read, the others measured (and cached
    unless the file was damaged: a later run says so again). ``warn`` gets one line per
    damaged or unreadable file, in task order; with ``damaged``, a file whose bytes are
    damaged goes there instead of to ``warn``."""
    results: dict[str, StabilityResult] = {}
    keys: dict[str, str] = {}
    todo: list[TrialTask] = []
    for task in tasks:
        if cache is None:
            todo.append(task)
            continue
        try:
            digest = cache.digest(task.file)
        except OSError:
            todo.append(task)  # unreadable: measured (and flagged) without a key
            continue
        key = entry_key(digest, task.params, task.seed, task.episode, task.trial)
        found = cache.get(key)
        if found is None:
            keys[task.file] = key
            todo.append(task)
        else:
            results[task.file] = found
    total = len(tasks)
    if progress is not None:
        progress(len(results), total)
    stream = (
        _run_dask(todo, scheduler, opener)
        if scheduler and todo
        else _run_local(todo, workers, opener)
    )
    problems: dict[str, TaskResult] = {}
    for done in stream:
        file, result = done.file, done.result
        results[file] = result
        if done.problem is not None:
            problems[file] = done
        elif cache is not None and file in keys and result.flag != FLAG_UNREADABLE:
            cache.put(keys[file], result)
        if progress is not None:
            progress(len(results), total)
    for task in tasks:
        hit = problems.get(task.file)
        if hit is None or hit.problem is None:
            continue
        if damaged is not None and hit.damaged:
            damaged(hit)
        elif warn is not None:
            flag = results[task.file].flag or "no flag"
            warn(f"{hit.problem} (trial flagged {flag}, the others kept)")
    return results


def replay_sessions(
    sessions: Sequence[SessionLike],
    *,
    configs: Sequence[SessionConfig] | None = None,
    opener: Callable[[str], TrialSource] = open_trial_source,
    warn: Callable[[str], None] | None = None,
    skip: Collection[str] = (),
    damaged: Callable[[DamagedTrial], None] | None = None,
    **options: Unpack[ReplayOptions],
) -> pl.DataFrame:
    """Replay every trial of opened sessions into one whole trials table.

    Each session's config (``configs``, else read from the session with the ``stability`` and
    ``reward`` overrides of ``options``,
    :class:`~comgrasp.analysis.stability.replay_options.ReplayOptions`) gives the stability
    parameters the clouds are measured with and the reward constants and ``min_lift_points``
    of the recomputed outcomes. ``workers`` local processes, or ``scheduler`` for a Dask
    cluster, one task per trial file; ``cache`` skips measurements done before. Rows sorted
    by (session, episode, trial); the bytes do not depend on the engine. ``warn`` gets one
    line per trial file that could not be measured (file, trial, reason); its trial is
    flagged, the rest kept. ``skip``: trial files (full paths) the caller leaves out:
    neither read nor in the table. ``damaged``: where given, gets each trial whose file's
    bytes turned out damaged while its clouds were read (instead of ``warn``), so the
    caller can refuse or leave it out.
    """
    check_options("replay_sessions", options, REPLAY_KEYS)
    workers = options.get("workers", 1)
    if workers < 1:
        msg = f"--workers must be >= 1, got {workers}"
        raise ReplayError(msg)
    if configs is None:
        configs = replay_configs(sessions, options)
    all_tasks: list[TrialTask] = []
    per_session: list[list[TrialTask]] = []
    seen: set[str] = set()
    names: dict[str, str] = {}  # trial file -> its session's name

    def on_damaged(found: TaskResult) -> None:
        if damaged is not None:
            name = names.get(found.file, "")
            damaged(DamagedTrial(name, Path(found.file), found.trial, found.reason))

    for session, cfg in zip(sessions, configs, strict=True):
        tasks = _tasks(session, cfg.stability, session_seed(session), skip)
        for task in tasks:
            names[task.file] = session.name
            if task.file in seen:
                msg = f"{task.file}: trial file given twice"
                raise ReplayError(msg)
            seen.add(task.file)
        per_session.append(tasks)
        all_tasks.extend(tasks)
    results = _task_results(
        all_tasks,
        workers=workers,
        scheduler=options.get("scheduler"),
        opener=opener,
        cache=options.get("cache"),
        progress=options.get("progress"),
        warn=warn,
        damaged=on_damaged if damaged is not None else None,
    )
    frames: list[pl.DataFrame] = []
    for session, cfg, tasks in zip(sessions, configs, per_session, strict=True):
        kept = _kept_trials(session, skip)
        trials = kept.with_columns(pl.lit(session.name).alias("session"))
        frames.append(replayed_trials(trials, [results[t.file] for t in tasks], cfg))
    if not frames:
        return pl.DataFrame(schema=OUTPUT_SCHEMA)
    table = pl.concat(frames, how="diagonal_relaxed")
    head = [
        c for c in OUTPUT_SCHEMA if c in table.columns and not c.startswith(("online_", "diff_"))
    ]
    extra = [c for c in table.columns if c not in OUTPUT_SCHEMA]
    tail = [c for c in OUTPUT_SCHEMA if c.startswith(("online_", "diff_"))]
    table = table.select([*head, *extra, *tail])
    return table.sort(["session", "episode", "trial"], nulls_last=True, maintain_order=True)


def remeasure_table(paths: Sequence[str | Path], **options: Unpack[ReplayOptions]) -> pl.DataFrame:
    """The re-measured trials of sessions at ``paths`` (dirs, folders of sessions, or trial
    files) beside their online values: the table under ``pipeline.replay_stability``."""
    check_options("remeasure_table", options, REPLAY_KEYS)
    if not paths:
        msg = "no session given"
        raise ReplayError(msg)
    return replay_sessions(open_sessions(paths), **options)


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
    "open_trial_source",
    "remeasure_table",
    "replay_config",
    "replay_configs",
    "replay_sessions",
    "replay_trial_file",
    "replayed_trials",
    "session_seed",
    "summary",
]
