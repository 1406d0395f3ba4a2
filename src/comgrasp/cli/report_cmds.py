"""CLI: ``comgrasp report PATH... --out DIR [--ablation FILE]``.

Thin: parse, check the folder, build and write the report
(:func:`comgrasp.reports.output.render_report` in steps, so the trials it left out can be
named), print what was written. The report's modules (numpy, matplotlib, the analysis) are
imported after the arguments are checked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from comgrasp.analysis.com.options import COM_DEFAULTS
from comgrasp.cli.catalog_option import CatalogDir, require_catalog
from comgrasp.cli.param_options import AllowDamaged, NBoot, Reward, Stability
from comgrasp.wording import counted

_PATHS_HELP = "Session directories, folders of sessions, .mcap files or trial tables."
_Seed = Annotated[int, typer.Option("--seed", help="Seed of the CoM bootstrap.")]


def report(
    paths: Annotated[list[Path], typer.Argument(help=_PATHS_HELP)],
    out: Annotated[Path, typer.Option("--out", help="Folder to write the report into.")],
    ablation: Annotated[
        Path | None,
        typer.Option("--ablation", help="Parquet table written by `comgrasp ablate --out`."),
    ] = None,
    seed: _Seed = COM_DEFAULTS.seed,
    n_boot: NBoot = COM_DEFAULTS.n_boot,
    stability_set: Stability = None,
    reward_set: Reward = None,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite",
            help="Write into a folder that is not empty, replacing only an earlier report's files.",
        ),
    ] = False,
    allow_damaged: AllowDamaged = False,
    catalog: CatalogDir = None,
) -> None:
    """Write report.md, a self-contained report.html, tables/*.csv and figures/*.png."""
    from comgrasp.cli.inputs import require_inputs
    from comgrasp.cli.outputs import check_output

    inputs = [*paths, *([ablation] if ablation is not None else [])]
    check_output(out, overwrite=overwrite, inputs=inputs, folder=True)
    require_inputs(paths)
    require_catalog(catalog)
    from comgrasp.cli.progress import progress
    from comgrasp.errors import ReplayError
    from comgrasp.reports.output import check_report_folder, write_report
    from comgrasp.reports.render import ReportOptions, build_report

    # before the report is built: a folder whose files are not an earlier report's is refused
    check_report_folder(out)
    try:
        options = ReportOptions(
            seed=seed,
            n_boot=n_boot,
            stability=tuple(stability_set or ()),
            reward=tuple(reward_set or ()),
            allow_damaged=allow_damaged,
        )
    except ValueError as err:
        raise ReplayError(str(err)) from None
    with progress("report") as update:
        built = build_report(
            paths,
            ablation=ablation,
            options=options,
            progress=lambda step, done, total: update(done, total, step),
            catalog=catalog,
        )
        files = write_report(built, out)
    typer.echo(f"wrote {counted(len(files), 'file')} to {out} (open {out / 'report.html'})")
    if built.missing_note:
        typer.echo(f"{built.missing_note} (the report's Sessions section says so)")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``report`` to the app."""
    app.command("report")(report)
