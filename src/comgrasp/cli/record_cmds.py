"""``comgrasp record``: record a session from the twin (``--sim``, the default source)."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from comgrasp import wellknown as wk

console = Console()


def _twin_config(**kwargs: Any) -> Any:
    from comgrasp.analysis.policy import EpsilonSchedule
    from comgrasp.analysis.qlearning import QLearningParams
    from comgrasp.analysis.reward import RewardConstants
    from comgrasp.sim.cell import TWIN_STABILITY, TwinConfig

    policy = EpsilonSchedule(
        epsilon=kwargs.pop("epsilon"),
        epsilon_decay=kwargs.pop("epsilon_decay"),
        epsilon_min=kwargs.pop("epsilon_min"),
    )
    qlearning = QLearningParams(
        alpha=kwargs.pop("alpha"), gamma=kwargs.pop("gamma"), bootstrap=kwargs.pop("bootstrap")
    )
    stability = TWIN_STABILITY.replace_from_strings(kwargs.pop("stability_set"))
    grasps_file = kwargs.pop("grasps_file", None)
    if grasps_file is not None:  # validation of exported grasps only: no training trials
        from comgrasp.grasping.knowledge import validation_grasps

        known = validation_grasps(grasps_file, kwargs["object_id"])
        kwargs.update(grasps=known, strategy=known.strategy, trials=0)
    reward = RewardConstants().with_values(**_parse_sets(kwargs.pop("reward_set")))
    return TwinConfig(
        policy=policy, qlearning=qlearning, stability=stability, reward=reward, **kwargs
    )


def _parse_sets(assignments: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in assignments:
        name, sep, value = item.partition("=")
        if not sep:
            msg = f"--reward expects NAME=VALUE, got {item!r}"
            raise typer.BadParameter(msg)
        try:
            out[name.strip()] = float(value)
        except ValueError:
            msg = f"--reward {name}: {value!r} is not a number"
            raise typer.BadParameter(msg) from None
    return out


def _summary_table(session: Any) -> Table:
    """One screen: per candidate, how often it ran, how it went, and its final Q."""
    from comgrasp.analysis.stats import summarize
    from comgrasp.analysis.trial_tables import load_trials

    loaded = load_trials([session.path])
    by: Literal["action", "cell"] = (
        "cell" if session.config.strategy == wk.STRATEGY_GRID else "action"
    )
    summary = summarize(loaded.trials, by=by, phase=wk.PHASE_TRAIN, candidates=loaded.candidates)
    validation = summarize(loaded.trials, by=by, phase=wk.PHASE_VALIDATE)
    val_rows = {row.key: row for row in validation.rows}
    table = Table(title=f"{session.path.name}: {session.config.object_id} ({by})")
    for col in ("key", "valid", "N", "success", "mean R", "mean dz (mm)", "mean pitch (deg)"):
        table.add_column(col, justify="right")
    table.add_column("validation", justify="right")
    for row in summary.rows:
        star = " *" if row.key == summary.best else ""
        val = val_rows.get(row.key)
        table.add_row(
            f"{row.key}{star}",
            "yes" if row.valid else (row.invalid_reason or "no"),
            str(row.n),
            "-" if row.success_rate is None else f"{100 * row.success_rate:.0f}%",
            "-" if row.reward.mean is None else f"{row.reward.mean:.1f}",
            "-" if row.dz.mean is None else f"{1000 * row.dz.mean:.2f}",
            "-" if row.dpitch.mean is None else f"{row.dpitch.mean:.2f}",
            "-"
            if val is None or val.success_rate is None
            else f"{val.n} x {100 * val.success_rate:.0f}%",
        )
    return table


def _record_ros2(
    out: Path, lab_config: Path | None, *, duration: float | None, overwrite: bool
) -> None:
    """``record --ros2``: the bridge records until Ctrl-C/SIGTERM (or --duration)."""
    if lab_config is None:
        raise typer.BadParameter("--ros2 needs --config LAB.yaml (see examples/lab.yaml)")
    from comgrasp.recorder.ros2_bridge import BridgeStats, record_ros2, teardown_hung
    from comgrasp.recorder.ros2_config import load_lab_config
    from comgrasp.recorder.ros2_env import rclpy_or_reexec

    config = load_lab_config(lab_config)
    rclpy_or_reexec(sys.argv[1:])  # no ROS 2 sourced: the wheels' prefix (make ros2), if any
    columns = (TextColumn("{task.description}"), TimeElapsedColumn())
    try:
        with Progress(*columns, console=console, transient=True) as bar:
            task = bar.add_task("waiting for messages", total=None)

            def progress(stats: BridgeStats) -> None:
                text = (
                    f"recording {out.name}: {stats.received_total} messages, "
                    f"{stats.dropped_total} dropped, {stats.trials_complete} trials done, "
                    f"{stats.trials_incomplete} incomplete, {stats.trials_aborted} aborted"
                )
                bar.update(task, description=text)

            stats = record_ros2(
                config,
                out,
                overwrite=overwrite,
                duration_s=duration,
                progress=progress,
                say=lambda line: console.print(line, markup=False, highlight=False, soft_wrap=True),
            )
        console.print(
            f"{stats.trials_complete} complete, {stats.trials_incomplete} incomplete and "
            f"{stats.trials_aborted} aborted trials -> {out} ({stats.received_total} messages "
            f"received, {stats.dropped_total} not written; stopped by {stats.stopped_by})"
        )
        for line in stats.table():
            console.print(f"  {line}", markup=False, highlight=False, soft_wrap=True)
        for problem in stats.problems:
            console.print(f"  note: {problem}", markup=False, highlight=False, soft_wrap=True)
        if stats.problems_dropped:
            console.print(f"  note: ... and {stats.problems_dropped} more")
    except BaseException:
        if teardown_hung():
            _exit_now(1)
        raise
    if teardown_hung():
        _exit_now(0)


def _exit_now(code: int) -> None:
    """Leave without finalizers: the session is closed and synced, and a hung DDS thread
    would also hang the interpreter's exit (its destructors)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``record`` to the app."""

    @app.command("record")
    def record(
        out: Annotated[Path, typer.Option("--out", help="New session directory.")],
        sim: Annotated[
            bool, typer.Option("--sim/--no-sim", help="Record from the digital twin.")
        ] = True,
        object_id: Annotated[
            str, typer.Option("--object", help="Object id (comgrasp sim objects).")
        ] = "bar_a_center",
        strategy: Annotated[
            str, typer.Option("--strategy", help="major-axis | grid")
        ] = wk.STRATEGY_MAJOR_AXIS,
        trials: Annotated[int, typer.Option("--trials", help="Training trials per episode.")] = 25,
        validate: Annotated[
            int, typer.Option("--validate", help="Validation trials of the selected action.")
        ] = 5,
        seed: Annotated[
            int, typer.Option("--seed", help="Seed of every random stream of the session.")
        ] = 0,
        episodes: Annotated[int, typer.Option("--episodes", help="Placements of the object.")] = 1,
        placement: Annotated[str, typer.Option("--placement", help="default | random")] = "default",
        epsilon: Annotated[
            float, typer.Option("--epsilon", help="Initial exploration rate.")
        ] = 1.0,
        epsilon_decay: Annotated[
            float, typer.Option("--epsilon-decay", help="Decay per choice.")
        ] = 0.95,
        epsilon_min: Annotated[
            float, typer.Option("--epsilon-min", help="Floor of epsilon.")
        ] = 0.1,
        alpha: Annotated[float, typer.Option("--alpha", help="Learning rate.")] = 0.05,
        gamma: Annotated[float, typer.Option("--gamma", help="Discount.")] = 0.95,
        bootstrap: Annotated[
            str, typer.Option("--bootstrap", help="same_state | terminal")
        ] = "same_state",
        compression: Annotated[
            str, typer.Option("--compression", help="none | lz4 | zstd")
        ] = "zstd",
        stability_set: Annotated[
            list[str] | None,
            typer.Option("--set", help="Stability parameter NAME=VALUE (repeatable)."),
        ] = None,
        reward_set: Annotated[
            list[str] | None, typer.Option("--reward", help="Reward constant NAME=VALUE.")
        ] = None,
        overwrite: Annotated[
            bool, typer.Option("--overwrite", help="Replace an existing session.")
        ] = False,
        ros2: Annotated[
            bool, typer.Option("--ros2", help="Record a live ROS 2 lab session.")
        ] = False,
        lab_config: Annotated[
            Path | None,
            typer.Option("--config", help="Lab file of --ros2 (topics, QoS, trial rule)."),
        ] = None,
        duration: Annotated[
            float | None,
            typer.Option(
                "--duration", help="--ros2: stop after this many seconds (default: Ctrl-C)."
            ),
        ] = None,
        grasps_file: Annotated[
            Path | None,
            typer.Option(
                "--grasps",
                help="Validate exported grasps (comgrasp grasps export) on new placements.",
            ),
        ] = None,
    ) -> None:
        """Record a session: candidates, epsilon-greedy trials, validation of the best action."""
        if ros2:
            _record_ros2(out, lab_config, duration=duration, overwrite=overwrite)
            return
        if not sim:
            msg = "only --sim is available here; a ROS 2 bridge records live lab sessions"
            raise typer.BadParameter(msg)
        from comgrasp.sim.cell import run_twin_session

        config = _twin_config(
            object_id=object_id,
            strategy=strategy,
            trials=trials,
            validate=validate,
            seed=seed,
            episodes=episodes,
            placement=placement,
            epsilon=epsilon,
            epsilon_decay=epsilon_decay,
            epsilon_min=epsilon_min,
            alpha=alpha,
            gamma=gamma,
            bootstrap=bootstrap,
            compression=compression,
            stability_set=stability_set or [],
            reward_set=reward_set or [],
            grasps_file=grasps_file,
        )
        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
        )
        with Progress(*columns, console=console, transient=True) as bar:
            task = bar.add_task(
                "recording", total=config.episodes * (config.trials + config.validate)
            )

            def progress(done: int, total: int, what: str) -> None:
                bar.update(task, completed=done, total=total, description=what)

            session = run_twin_session(config, out, overwrite=overwrite, progress=progress)
        console.print(_summary_table(session))
        truth = session.spec.com_m
        console.print(
            f"{len(session.trials)} trials -> {session.path}; validated: {session.best}; "
            f"true CoM (object frame): [{truth[0]:.4f}, {truth[1]:.4f}, {truth[2]:.4f}] m"
        )
