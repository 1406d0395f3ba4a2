"""CLI: ``comgrasp view PATH [--trial N] [--save FILE.rrd]``.

Thin: parse, call :mod:`comgrasp.reports.view` (save an .rrd or spawn a rerun viewer), print.
The view's modules (numpy, rerun) are imported once the arguments are checked.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from comgrasp.cli.catalog_option import CatalogDir, require_catalog
from comgrasp.wording import counted

if TYPE_CHECKING:
    from rich.console import Console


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
        bool, typer.Option("--overwrite", help="Replace a --save file comgrasp wrote.")
    ] = False,
    catalog: CatalogDir = None,
) -> None:
    """Clouds at grasp and lift, the scene cloud, stability axes, TF, gripper, candidates
    coloured by Q with a legend, mesh: in rerun, one recording with one trial timeline.

    Without --save and without a display (no DISPLAY / WAYLAND_DISPLAY, e.g. over ssh), the
    view is saved to a new SESSION.rrd in the working folder instead, and the command says so.
    """
    from comgrasp.cli.inputs import require_sessions
    from comgrasp.cli.outputs import check_output

    if save is not None:
        check_output(save, overwrite=overwrite, inputs=[path], flag="--save")
    require_sessions([path])
    require_catalog(catalog)
    from rich.progress import SpinnerColumn, TextColumn

    from comgrasp.cli.progress import transient_bar
    from comgrasp.reports.view import fallback_recording_path, has_display, save_view, spawn_view

    if save is None and not has_display():
        save = fallback_recording_path(path, trial)
        typer.echo(
            f"no display to open the rerun viewer on (DISPLAY is not set): saving the view to "
            f"{save} instead; open it with `rerun {save}` where there is a display",
            err=True,
        )
    with transient_bar(SpinnerColumn(), TextColumn("{task.description}"), console=_stderr()) as bar:
        bar.add_task(f"building the 3-D view of {path.name}", total=None)
        summary = (
            save_view(path, save, trial=trial, catalog=catalog)
            if save
            else spawn_view(path, trial=trial, catalog=catalog)
        )
    where = str(save) if save else "the rerun viewer"
    typer.echo(
        f"{counted(len(summary.trials), 'trial')}, "
        f"{counted(len(summary.entities), 'entity', 'entities')}, "
        f"timelines {', '.join(summary.timelines)} -> {where}"
    )


def _stderr() -> Console:
    from rich.console import Console

    return Console(stderr=True)


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``view`` to the app."""
    app.command("view")(view)
