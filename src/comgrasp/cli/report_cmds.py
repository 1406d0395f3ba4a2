"""CLI: ``comgrasp report PATH... --out DIR [--ablation FILE]``.

Thin: parse, call :func:`comgrasp.reports.output.render_report`, print what was written.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from comgrasp.cli.param_options import Reward, Stability

_PATHS_HELP = "Session directories, folders of sessions, .mcap files or trial tables."


def report(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    out: Annotated[Path, typer.Option("--out", help="Folder to write the report into.")],
    ablation: Annotated[
        Path | None,
        typer.Option("--ablation", help="Parquet table written by `comgrasp ablate --out`."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the CoM bootstrap.")] = 0,
    n_boot: Annotated[int, typer.Option("--n-boot", help="Bootstrap resamples.")] = 1000,
    stability_set: Stability = None,
    reward_set: Reward = None,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite",
            help="Write into a folder that is not empty, replacing only an earlier report's files.",
        ),
    ] = False,
) -> None:
    """Write report.md, a self-contained report.html, tables/*.csv and figures/*.png."""
    from comgrasp.cli.outputs import check_output
    from comgrasp.cli.progress import progress
    from comgrasp.errors import ReplayError
    from comgrasp.reports.output import render_report
    from comgrasp.reports.render import ReportOptions

    inputs = [*paths, *([ablation] if ablation is not None else [])]
    check_output(out, overwrite=overwrite, inputs=inputs, folder=True)
    try:
        options = ReportOptions(
            seed=seed,
            n_boot=n_boot,
            stability=tuple(stability_set or ()),
            reward=tuple(reward_set or ()),
        )
    except ValueError as err:
        raise ReplayError(str(err)) from None
    with progress("report") as update:
        files = render_report(
            paths,
            out,
            ablation=ablation,
            options=options,
            progress=lambda step, done, total: update(done, total, step),
        )
    typer.echo(f"wrote {len(files)} files to {out} (open {out / 'report.html'})")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``report`` to the app."""
    app.command("report")(report)
