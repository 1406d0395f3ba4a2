"""CLI: ``comgrasp view PATH [--trial N] [--save FILE.rrd]``.

Thin: parse, call :mod:`comgrasp.reports.view` (save an .rrd or spawn a rerun viewer), print.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def view(
    path: Annotated[Path, typer.Argument(help="A session directory or one trial .mcap file.")],
    trial: Annotated[
        int | None, typer.Option("--trial", help="Show only this trial (default: all).")
    ] = None,
    save: Annotated[
        Path | None,
        typer.Option("--save", help="Write a rerun .rrd file instead of spawning a viewer."),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace an existing --save file.")
    ] = False,
) -> None:
    """Clouds at grasp and lift, stability axes, TF, gripper, candidates, mesh: in rerun."""
    from rich.progress import Progress, SpinnerColumn, TextColumn

    from comgrasp.cli.outputs import check_output
    from comgrasp.reports.view import save_view, spawn_view

    if save is not None:
        check_output(save, overwrite=overwrite, inputs=[path], flag="--save")

    with Progress(SpinnerColumn(), TextColumn("{task.description}"), transient=True) as bar:
        bar.add_task(f"building the 3-D view of {path.name}", total=None)
        summary = save_view(path, save, trial=trial) if save else spawn_view(path, trial=trial)
    where = str(save) if save else "the rerun viewer"
    typer.echo(
        f"{len(summary.trials)} trial(s), {len(summary.entities)} entities, "
        f"{len(summary.timelines)} timelines -> {where}"
    )


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``view`` to the app."""
    app.command("view")(view)
