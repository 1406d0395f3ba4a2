"""``comgrasp record``: record a session from the twin (``--sim``, the default source).

Rich, the twin and the analysis are imported inside the functions, after the options are
checked: a refused option answers before any of them loads.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import typer

from comgrasp import wellknown as wk
from comgrasp.cli.catalog_option import CatalogDir, require_catalog
from comgrasp.cli.param_options import RecordReward, RecordStability
from comgrasp.wording import counted

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table


def _console() -> Console:
    """The console of the command's output (stdout)."""
    from rich.console import Console

    return Console()


def _twin_config(**kwargs: Any) -> Any:
    from comgrasp.dataset.qlearning_params import QLearningParams
    from comgrasp.dataset.reward_constants import RewardConstants
    from comgrasp.dataset.session_config import parse_reward
    from comgrasp.protocol.policy import EpsilonSchedule
    from comgrasp.sim.cell import TWIN_STABILITY, TwinConfig

    policy = EpsilonSchedule(
        epsilon=kwargs.pop("epsilon"),
        epsilon_decay=kwargs.pop("epsilon_decay"),
        epsilon_min=kwargs.pop("epsilon_min"),
    )
    qlearning = QLearningParams(
        alpha=kwargs.pop("alpha"), gamma=kwargs.pop("gamma"), bootstrap=kwargs.pop("bootstrap")
    )
    # ValueError (unknown name, bad value): the caller prints it in one line
    try:
        stability = TWIN_STABILITY.replace_from_strings(kwargs.pop("stability_set"))
    except ValueError as err:
        raise ValueError(f"--stability: {err}") from None
    try:
        reward = RewardConstants().with_values(**parse_reward(kwargs.pop("reward_set")))
    except ValueError as err:
        raise ValueError(f"--reward: {err}") from None
    from comgrasp.catalog import open_catalog

    catalog = open_catalog(kwargs.pop("catalog", None))
    filled = kwargs.pop("filled", None)
    entry = catalog.entry(kwargs["object_id"])  # unknown names: one line listing the known
    if filled is not None:
        filled = entry.check_filled([f for f in filled.split(",") if f])
    kwargs.update(catalog=catalog, filled=filled)
    grasps_file = kwargs.pop("grasps_file", None)
    if grasps_file is not None:  # validation of exported grasps only: no training trials
        from comgrasp.grasping.knowledge import validation_grasps

        known = validation_grasps(grasps_file, kwargs["object_id"])
        kwargs.update(grasps=known, strategy=known.strategy, trials=0)
    exploration = kwargs.pop("policy_name", "epsilon_greedy")
    return TwinConfig(
        policy=policy,
        qlearning=qlearning,
        stability=stability,
        reward=reward,
        exploration=exploration,
        **kwargs,
    )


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


def check_record_options(
    *,
    strategy: str,
    compression: str,
    trials: int,
    validate: int,
    episodes: int,
    placement: str,
    epsilon: float,
    epsilon_decay: float,
    epsilon_min: float,
    alpha: float,
    gamma: float,
    bootstrap: str,
    training: bool = True,
    policy_name: str = "epsilon_greedy",
    state_yaw_bins: str = "floor",
) -> None:
    """Refuse bad ``record`` options at once (RecorderError, one line naming the flag).

    Checked before anything is created, so a refused command leaves nothing behind.
    """
    from comgrasp.errors import RecorderError

    def bad(flag: str, value: object, want: str) -> None:
        raise RecorderError(f"record: {flag} {value!r}: {want}")

    choices = {
        "--strategy": (strategy, (wk.STRATEGY_MAJOR_AXIS, wk.STRATEGY_GRID)),
        "--compression": (compression, ("none", "lz4", "zstd")),
        "--placement": (placement, ("default", "random")),
        "--bootstrap": (bootstrap, ("same_state", "terminal")),
        "--policy": (policy_name, ("epsilon_greedy", "identify")),
        "--state-yaw-bins": (state_yaw_bins, ("floor", "centred")),
    }
    for flag, (choice, allowed) in choices.items():
        if choice not in allowed:
            bad(flag, choice, f"must be one of {', '.join(allowed)}")
    if training and trials < 1:
        bad("--trials", trials, "must be at least 1")
    if validate < 0:
        bad("--validate", validate, "must be 0 or more")
    if episodes < 1:
        bad("--episodes", episodes, "must be at least 1")
    for flag, value in (("--epsilon", epsilon), ("--epsilon-min", epsilon_min)):
        if not 0.0 <= value <= 1.0:
            bad(flag, value, "must lie in [0, 1]")
    if not 0.0 < epsilon_decay <= 1.0:
        bad("--epsilon-decay", epsilon_decay, "must lie in (0, 1]")
    if policy_name == "identify" and strategy != wk.STRATEGY_MAJOR_AXIS:
        bad("--policy", policy_name, "chooses offsets along the major axis: --strategy major-axis")
    if not 0.0 < alpha <= 1.0:
        bad("--alpha", alpha, "must lie in (0, 1]")
    if not 0.0 <= gamma <= 1.0:
        bad("--gamma", gamma, "must lie in [0, 1]")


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

    from comgrasp.analysis.statistics.stats import summarize_table
    from comgrasp.dataset.loader import load

    loaded = load([session.path])
    by: Literal["action", "cell"] = (
        "cell" if session.config.strategy == wk.STRATEGY_GRID else "action"
    )
    summary = summarize_table(
        loaded.trials, by=by, phase=wk.PHASE_TRAIN, candidates=loaded.candidates
    )
    validation = summarize_table(loaded.trials, by=by, phase=wk.PHASE_VALIDATE)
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
        ] = "bar_a_center",
        catalog: CatalogDir = None,
        filled: Annotated[
            str | None,
            typer.Option(
                "--filled", help="Slots holding a slug, comma-separated (default: the entry's)."
            ),
        ] = None,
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
        stability_set: RecordStability = None,
        reward_set: RecordReward = None,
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
        policy_name: Annotated[
            str,
            typer.Option(
                "--policy",
                help="epsilon_greedy (the seed's) | identify (bisects the CoM, then exploits; "
                "major-axis).",
            ),
        ] = "epsilon_greedy",
        state_yaw_bins: Annotated[
            str,
            typer.Option("--state-yaw-bins", help="floor (the seed's 45-degree bins) | centred."),
        ] = "floor",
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
        from comgrasp.errors import RecorderError

        if overwrite and resume:
            raise RecorderError("record: --overwrite and --resume exclude each other")
        # the options both checked here and carried into the twin's config
        options: dict[str, Any] = {
            "strategy": strategy,
            "compression": compression,
            "trials": trials,
            "validate": validate,
            "episodes": episodes,
            "placement": placement,
            "epsilon": epsilon,
            "epsilon_decay": epsilon_decay,
            "epsilon_min": epsilon_min,
            "alpha": alpha,
            "gamma": gamma,
            "bootstrap": bootstrap,
            "policy_name": policy_name,
            "state_yaw_bins": state_yaw_bins,
        }
        check_record_options(**options, training=grasps_file is None)
        require_catalog(catalog)
        from comgrasp.sim.cell import run_twin_session

        try:
            config = _twin_config(
                **options,
                object_id=object_id,
                seed=seed,
                stability_set=stability_set or [],
                reward_set=reward_set or [],
                grasps_file=grasps_file,
                catalog=catalog,
                filled=filled,
            )
        except (ValueError, KeyError, TypeError) as err:  # unknown names, bad values
            raise RecorderError(f"record: {_as_flags(str(err))}".splitlines()[0]) from None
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
