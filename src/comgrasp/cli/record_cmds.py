"""``comgrasp record``: record a session from the twin (``--sim``, the default source).

Rich, the twin and the analysis are imported inside the functions, after the options are
checked: a refused option answers before any of them loads.
"""

from __future__ import annotations

import os
import sys
from dataclasses import fields
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from comgrasp import wellknown as wk
from comgrasp.cli.catalog_option import CatalogDir, require_catalog
from comgrasp.cli.param_options import RecordReward, RecordStability
from comgrasp.errors import OptionError, RecorderError
from comgrasp.sim.record_config import RECORD_DEFAULTS as ASKED
from comgrasp.sim.record_config import RecordConfig
from comgrasp.wording import counted

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table


def _console() -> Console:
    """The console of the command's output (stdout)."""
    from rich.console import Console

    return Console()


#: Python names in library errors -> the flags a user typed.
_FLAG_OF: dict[str, str] = {
    "epsilon_decay": "--epsilon-decay",
    "epsilon_min": "--epsilon-min",
    "object_id": "--object",
    "alpha": "--alpha",
    "gamma": "--gamma",
    "epsilon": "--epsilon",
    "episodes": "--episodes",
    "validate": "--validate",
    "trials": "--trials",
    "placement": "--placement",
    "bootstrap": "--bootstrap",
    "compression": "--compression",
    "strategy": "--strategy",
}


def _as_flags(text: str) -> str:
    """A library message with its Python argument names spelled as the CLI's flags."""
    import re

    pattern = r"\b(" + "|".join(sorted(map(re.escape, _FLAG_OF), key=len, reverse=True)) + r")\b"
    return re.sub(pattern, lambda m: _FLAG_OF[m.group(1)], text)


def _asked(ctx: typer.Context) -> RecordConfig:
    """The twin's options as typed: ``record``'s parameters are named as the config's fields."""
    values = {f.name: ctx.params[f.name] for f in fields(RecordConfig)}
    values.update(stability=tuple(values["stability"] or ()), reward=tuple(values["reward"] or ()))
    return RecordConfig(**values)


def _refused(err: Exception, ctx: typer.Context) -> RecorderError:
    """A refused ``record`` in one line, the options named as the user typed them."""
    if isinstance(err, OptionError):  # the field's own flag, as the command declares it
        flag = next(p.opts[0] for p in ctx.command.params if p.name == err.name)
        given = "" if err.value is None else f" {err.value!r}"
        text = f"{flag}{given}: {_as_flags(err.reason)}"
    else:
        text = _as_flags(str(err))
    return RecorderError(f"record: {text}".splitlines()[0])


#: Columns of the closing table: short, two-line where a unit follows, so that the table is
#: at most 80 columns wide even with the longest invalid reason (``collision_object``).
_SUMMARY_COLUMNS = (
    "key",
    "valid",
    "N",
    "success",
    "reward",
    "Δz\n(mm)",
    "|Δpitch|\n(deg)",
    "validated",
)


def _summary_table(session: Any) -> Table:
    """One screen: per candidate, how often it ran, how it went (training means, in the units
    of ``comgrasp summary``) and how its validation went."""
    from rich import box
    from rich.table import Table

    from comgrasp.analysis.pipeline import load_trials, summarize

    loaded = load_trials([session.path])
    by = "cell" if session.config.strategy == wk.STRATEGY_GRID else "action"
    summary = summarize(loaded, by=by, phase=wk.PHASE_TRAIN)
    validation = summarize(loaded.trials, by=by, phase=wk.PHASE_VALIDATE)
    val_rows = {row.key: row for row in validation.rows}
    table = Table(
        title=f"{session.config.object_id}: training per {by} (* = a*)",
        box=box.SIMPLE_HEAD,
        padding=(0, 1),
        collapse_padding=True,
        show_edge=False,
    )
    for col in _SUMMARY_COLUMNS:
        table.add_column(col, justify="right", no_wrap=True)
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
    from rich.progress import TextColumn, TimeElapsedColumn

    from comgrasp.cli.progress import transient_bar
    from comgrasp.recorder.ros2_bridge import BridgeStats, record_ros2, teardown_hung
    from comgrasp.recorder.ros2_config import load_lab_config
    from comgrasp.recorder.ros2_env import rclpy_or_reexec

    config = load_lab_config(lab_config)
    rclpy_or_reexec(sys.argv[1:])  # no ROS 2 sourced: the wheels' prefix (make ros2), if any
    console = _console()
    columns = (TextColumn("{task.description}"), TimeElapsedColumn())
    try:
        with transient_bar(*columns, console=console) as bar:
            task = bar.add_task("waiting for messages", total=None)

            def progress(stats: BridgeStats) -> None:
                text = (
                    f"recording {out.name}: {counted(stats.received_total, 'message')}, "
                    f"{stats.dropped_total} dropped, "
                    f"{counted(stats.trials_complete, 'trial')} done, "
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
            f"{counted(stats.trials_aborted, 'aborted trial')} -> {out} "
            f"({counted(stats.received_total, 'message')} received, {stats.dropped_total} not "
            f"written; stopped by {stats.stopped_by})"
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
        ctx: typer.Context,
        out: Annotated[Path, typer.Option("--out", help="New session directory.")],
        sim: Annotated[
            bool, typer.Option("--sim/--no-sim", help="Record from the digital twin.")
        ] = True,
        object_id: Annotated[
            str, typer.Option("--object", help="Object id (comgrasp objects list).")
        ] = ASKED.object_id,
        catalog: CatalogDir = None,
        filled: Annotated[
            str | None,
            typer.Option(
                "--filled", help="Slots holding a slug, comma-separated (default: the entry's)."
            ),
        ] = None,
        strategy: Annotated[
            str, typer.Option("--strategy", help="major-axis | grid")
        ] = ASKED.strategy,
        trials: Annotated[
            int, typer.Option("--trials", help="Training trials per episode.")
        ] = ASKED.trials,
        validate: Annotated[
            int, typer.Option("--validate", help="Validation trials of the selected action.")
        ] = ASKED.validate,
        seed: Annotated[
            int, typer.Option("--seed", help="Seed of every random stream of the session.")
        ] = ASKED.seed,
        episodes: Annotated[
            int, typer.Option("--episodes", help="Placements of the object.")
        ] = ASKED.episodes,
        placement: Annotated[
            str, typer.Option("--placement", help="default | random")
        ] = ASKED.placement,
        epsilon: Annotated[
            float, typer.Option("--epsilon", help="Initial exploration rate.")
        ] = ASKED.epsilon,
        epsilon_decay: Annotated[
            float, typer.Option("--epsilon-decay", help="Decay per choice.")
        ] = ASKED.epsilon_decay,
        epsilon_min: Annotated[
            float, typer.Option("--epsilon-min", help="Floor of epsilon.")
        ] = ASKED.epsilon_min,
        alpha: Annotated[float, typer.Option("--alpha", help="Learning rate.")] = ASKED.alpha,
        gamma: Annotated[float, typer.Option("--gamma", help="Discount.")] = ASKED.gamma,
        bootstrap: Annotated[
            str, typer.Option("--bootstrap", help="same_state | terminal")
        ] = ASKED.bootstrap,
        compression: Annotated[
            str, typer.Option("--compression", help="none | lz4 | zstd")
        ] = ASKED.compression,
        stability: RecordStability = None,
        reward: RecordReward = None,
        overwrite: Annotated[
            bool,
            typer.Option("--overwrite", help="Replace an existing session (only a session)."),
        ] = False,
        resume: Annotated[
            bool,
            typer.Option(
                "--resume",
                help="Append episodes to the session at --out (same object and constants; "
                "numbered and stamped after it; the learner starts afresh).",
            ),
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
        cell: Annotated[
            str,
            typer.Option("--cell", help="twin | xarm (the real arm, with --config LAB.yaml)."),
        ] = "twin",
        arm: Annotated[
            str | None,
            typer.Option("--arm", help="--cell xarm: the arm's address (overrides the lab file)."),
        ] = None,
        dry_run: Annotated[
            bool,
            typer.Option("--dry-run", help="--cell xarm: plan and check every motion, move none."),
        ] = False,
        yes: Annotated[
            bool,
            typer.Option("--yes", help="--cell xarm: do not ask before the first motion."),
        ] = False,
        policy: Annotated[
            str,
            typer.Option(
                "--policy",
                help="epsilon_greedy (the seed's) | identify (bisects the CoM, then exploits; "
                "major-axis).",
            ),
        ] = ASKED.policy,
        state_yaw_bins: Annotated[
            str,
            typer.Option("--state-yaw-bins", help="floor (the seed's 45-degree bins) | centred."),
        ] = ASKED.state_yaw_bins,
    ) -> None:
        """Record a session: candidates, epsilon-greedy trials, validation of the best action."""
        if cell != "twin":  # the real cell (comgrasp.cli.lab_cmds)
            from comgrasp.cli.lab_cmds import record_cell

            record_cell(
                cell,
                out,
                lab_config,
                arm=arm,
                dry_run=dry_run,
                yes=yes,
                overwrite=overwrite,
                context=ctx,
            )
            return
        if ros2:
            _record_ros2(out, lab_config, duration=duration, overwrite=overwrite)
            return
        if not sim:
            msg = "only --sim is available here; a ROS 2 bridge records live lab sessions"
            raise typer.BadParameter(msg)
        if overwrite and resume:
            raise RecorderError("record: --overwrite and --resume exclude each other")
        try:
            asked = _asked(ctx)  # every twin option, read by its name from the context
        except ValueError as err:  # the options' one check, before anything loads
            raise _refused(err, ctx) from None
        require_catalog(catalog)
        from comgrasp.sim.cell import run_twin_session

        try:
            config = asked.twin_config()
        except (ValueError, KeyError, TypeError) as err:  # unknown names, bad values
            raise _refused(err, ctx) from None
        from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn

        from comgrasp.cli.progress import transient_bar

        columns = (
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
        )
        console = _console()
        with transient_bar(*columns, console=console) as bar:
            task = bar.add_task(
                "recording", total=config.episodes * (config.trials + config.validate)
            )

            def progress(done: int, total: int, what: str) -> None:
                bar.update(task, completed=done, total=total, description=what)

            session = run_twin_session(
                config, out, overwrite=overwrite, resume=resume, progress=progress
            )
        console.print(_summary_table(session))
        truth = session.spec.com_m
        console.print(
            f"{counted(len(session.trials), 'trial')} -> {session.path}; "
            f"validated: {session.best}; "
            f"true CoM (object frame): [{truth[0]:.4f}, {truth[1]:.4f}, {truth[2]:.4f}] m"
        )
