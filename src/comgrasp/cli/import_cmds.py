"""CLI: ``import csv`` and ``import bag`` (bring existing data in) and ``audit``.

Thin: parse, call :mod:`comgrasp.importers` / :mod:`comgrasp.analysis.statistics.audit`, print. The
importers and the analysis are imported inside each command, once its arguments are checked.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from comgrasp.cli.inputs import require_bag, require_inputs, require_readable
from comgrasp.cli.json_output import echo_json
from comgrasp.cli.param_options import AllowDamaged, ReplaceSession, SessionOut
from comgrasp.dataset.reward_constants import REWARD_ATOL
from comgrasp.errors import ImportDataError
from comgrasp.wording import counted

_PATHS_HELP = "Sessions, folders of sessions, .mcap files, trial tables or legacy CSV logs."


def import_csv(
    episodes: Annotated[Path, typer.Argument(help="Per-episode CSV log of the seed's stack.")],
    out: SessionOut,
    qtable: Annotated[
        Path | None, typer.Option("--qtable", help="Q-table CSV (state key, Q0..Q4).")
    ] = None,
    strategy: Annotated[
        str | None,
        typer.Option("--strategy", help="major-axis or grid (default: grid if cell columns)."),
    ] = None,
    overwrite: ReplaceSession = False,
) -> None:
    """Import a legacy CSV log (and Q table) as a session; every row is checked first."""
    if strategy not in (None, "major-axis", "grid"):
        raise ImportDataError(f"--strategy must be major-axis or grid, got {strategy!r}")
    require_readable([episodes, *([qtable] if qtable is not None else [])])
    from comgrasp.cli.progress import transient_bar
    from comgrasp.dataset.legacy_files import read_legacy_csv
    from comgrasp.importers.legacy_session import write_legacy_session

    log = read_legacy_csv(episodes, strategy=strategy, qtable=qtable)
    with transient_bar() as bar:
        task = bar.add_task("importing trials", total=len(log.trials))

        def step(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        result = write_legacy_session(log, out, overwrite=overwrite, progress=step)
    typer.echo(
        f"{counted(result.trials, 'trial')} in {counted(result.episodes, 'episode')} "
        f"from {episodes} -> {result.path}"
    )


def import_bag_cmd(
    path: Annotated[Path, typer.Argument(help="ROS 1 .bag file or ROS 2 bag directory.")],
    out: SessionOut,
    map_file: Annotated[
        Path | None, typer.Option("--map", help="Topic map YAML (see docs/importing.md).")
    ] = None,
    overwrite: ReplaceSession = False,
) -> None:
    """Import a bag: map the lab's cloud, TF and trial topics; copy the other topics."""
    require_bag(path)
    from comgrasp.cli.progress import transient_bar
    from comgrasp.importers.bag import import_bag
    from comgrasp.importers.topic_map import load_topic_map

    tmap = load_topic_map(map_file) if map_file is not None else None
    with transient_bar() as bar:
        task = bar.add_task("importing messages", total=None)

        def step(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        result = import_bag(path, out, topic_map=tmap, overwrite=overwrite, progress=step)
    typer.echo(
        f"{counted(result.trials, 'trial')}, {counted(result.messages, 'message')} "
        f"({counted(result.clouds, 'cloud')}, {counted(len(result.copied_topics), 'topic')} "
        f"copied) from {path} -> {result.path}"
    )
    if result.registered_types:
        typer.echo(f"types registered from the bag: {', '.join(result.registered_types)}")
    if result.migrated_types:
        typer.echo(f"types migrated to our definitions: {', '.join(result.migrated_types)}")
    if result.dropped_messages:
        typer.echo(
            f"{counted(result.dropped_messages, 'message')} after the last trial not written"
        )
    if result.skipped_messages:
        typer.echo(f"{counted(result.skipped_messages, 'message')} of skipped topics not written")
    for line in result.problems:
        typer.echo(f"problem: {line}")


def audit(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    reward_tol: Annotated[
        float, typer.Option("--reward-tol", help="Absolute tolerance on the reward.")
    ] = REWARD_ATOL,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Recompute each trial's reward and success from its metrics; list disagreeing trials.

    Exit code 0 when every trial agrees, 1 when some are flagged.
    """
    if not (reward_tol >= 0 and math.isfinite(reward_tol)):
        raise ImportDataError(f"--reward-tol must be a non-negative number, got {reward_tol}")
    require_inputs(paths)
    from comgrasp.analysis.statistics.audit import audit_trials
    from comgrasp.dataset.loader import load

    ts = load(paths, allow_damaged=allow_damaged)
    result = audit_trials(ts.trials, configs=ts.configs, reward_atol=reward_tol)
    if as_json:
        doc = {**result.to_json(), "missing_trials": [m.to_json() for m in ts.missing]}
        echo_json(doc)
    else:
        from rich.console import Console
        from rich.markup import escape
        from rich.table import Table

        console = Console()
        if not result.clean:
            table = Table(title="trials whose logged values disagree with their metrics")
            for col in ("session", "trial", "key", "logged R", "recomputed R", "success", "why"):
                table.add_column(col)
            for row in result.flagged.iter_rows(named=True):
                key = (
                    f"({row['cell_i']}, {row['cell_j']})"
                    if row["cell_i"] is not None and row["cell_i"] >= 0
                    else str(row["action"])
                )
                cells = (
                    str(row["session"]),
                    f"{row['trial']} ({row['file']})",
                    key,
                    f"{row['logged_reward']:.4f}",
                    f"{row['recomputed_reward']:.4f}",
                    f"{row['logged_success']} -> {row['recomputed_success']}",
                    str(row["reasons"]),
                )
                table.add_row(*(escape(c) for c in cells))  # names from files: not markup
            console.print(table)
        console.print(f"{result.n_flagged} of {counted(result.trials.height, 'trial')} flagged")
        if ts.missing:
            from comgrasp.dataset.trialset import missing_note

            typer.echo(missing_note(ts.missing))
    if not result.clean:
        raise typer.Exit(1)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add this module's commands: ``import csv``, ``import bag`` and ``audit``."""
    groups["import"].command("csv")(import_csv)
    groups["import"].command("bag")(import_bag_cmd)
    app.command("audit")(audit)
