"""``comgrasp replay perception`` and ``comgrasp grasps export``: scene perception offline,
and the learned grasps in the object (STL) frame.

Rich and the analysis are imported inside the commands, after the arguments are checked.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from comgrasp.cli.catalog_option import CatalogDir, require_catalog
from comgrasp.cli.param_options import OverwriteOut, SessionPaths
from comgrasp.wording import counted

if TYPE_CHECKING:
    from rich.console import Console
    from rich.table import Table


def _console() -> Console:
    """The console of the command's output (stdout)."""
    from rich.console import Console

    return Console()


def _mm(value: Any) -> str:
    return "-" if value is None else f"{1000.0 * float(value):.2f}"


def _deg(value: Any) -> str:
    return "-" if value is None else f"{float(value):.2f}"


def _summary_table(title: str, by: str, rows: list[dict[str, Any]]) -> Table:
    from rich.table import Table

    table = Table(title=title)
    for col in (by, "N", "found", "mean dt (mm)", "max dt (mm)", "mean dR (deg)", "max dR (deg)"):
        table.add_column(col, justify="right")
    for row in rows:
        table.add_row(
            str(row[by]),
            str(row["n"]),
            str(row["found"]),
            _mm(row["mean_translation_error_m"]),
            _mm(row["max_translation_error_m"]),
            _deg(row["mean_rotation_error_deg"]),
            _deg(row["max_rotation_error_deg"]),
        )
    return table


def perception(
    paths: SessionPaths,
    out: Path = typer.Option(..., "--out", help="Output table, .parquet or .csv."),  # noqa: B008
    overwrite: OverwriteOut = False,
    assignments: list[str] = typer.Option(  # noqa: B008
        [], "--perception", help="Override a perception parameter, NAME=VALUE (repeatable)."
    ),
    objects: Path | None = typer.Option(  # noqa: B008
        None, "--objects", help="Folder of STL files as the database (default: the session's)."
    ),
    catalog: Path | None = typer.Option(  # noqa: B008
        None, "--catalog", help="An object catalogue as the database (one mesh per geometry)."
    ),
) -> None:
    """Recompute the detections from the recorded scene clouds; errors against ground truth."""
    from comgrasp.cli.inputs import require_sessions
    from comgrasp.cli.outputs import check_output, mark_output

    check_output(out, overwrite=overwrite, inputs=paths)
    require_sessions(paths)
    require_catalog(catalog)
    if objects is not None and catalog is not None:
        raise typer.BadParameter("--objects and --catalog exclude each other")
    from comgrasp.dataset.trialset import table_target, write_frame

    table_target(out)  # a wrong suffix is refused before the replay, not after it
    from rich.progress import BarColumn, MofNCompleteColumn, TimeElapsedColumn

    from comgrasp.analysis.perception.replay import replay_perception
    from comgrasp.cli.progress import transient_bar

    console = _console()
    with transient_bar(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
    ) as bar:
        task = bar.add_task("replaying perception", total=None)

        def report(done: int, total: int, what: str) -> None:
            bar.update(task, completed=done, total=total, description=what)

        result = replay_perception(
            paths, sets=assignments, objects_dir=objects, progress=report, catalog_dir=catalog
        )
    target = write_frame(result.detections, out)
    mark_output(target)
    console.print(_summary_table("per object", "object_id", result.by_object.to_dicts()))
    console.print(_summary_table("per stage", "stage", result.by_stage.to_dicts()))
    for problem in result.problems:
        console.print(f"note: {problem}")
    exact = result.bit_exact
    if exact is None:
        typer.echo("no recorded detections to compare with")
    else:
        typer.echo(f"replay equals the recorded detections bit for bit: {'yes' if exact else 'no'}")
    typer.echo(f"{counted(result.detections.height, 'detection')} -> {target}")


def export(
    paths: SessionPaths,
    out: Path = typer.Option(..., "--out", help="Output grasps file (.json)."),  # noqa: B008
    overwrite: OverwriteOut = False,
    catalog: CatalogDir = None,
) -> None:
    """Write, per object, a* and the ranked valid grasps in the object (STL) frame."""
    from comgrasp.cli.inputs import require_sessions
    from comgrasp.cli.outputs import check_output, mark_output

    check_output(out, overwrite=overwrite, inputs=paths)

    if out.suffix.lower() != ".json":
        raise typer.BadParameter(f"--out {out}: use a .json file")
    require_sessions(paths)
    require_catalog(catalog)
    from rich.table import Table

    from comgrasp.analysis.grasp_export import export_grasps
    from comgrasp.grasping.knowledge import save_grasps

    knowledge = export_grasps(paths, catalog_dir=catalog)
    target = save_grasps(knowledge, out)
    mark_output(target)
    table = Table(title="exported grasps (object frame)")
    for col in ("object", "strategy", "a*", "ranked", "x (mm)", "y (mm)", "z (mm)", "success"):
        table.add_column(col, justify="right")
    for object_id in sorted(knowledge.objects):
        obj = knowledge.objects[object_id]
        best = None if obj.selected is None else obj.grasp(obj.selected)
        xyz = ["-"] * 3 if best is None else [_mm(v) for v in best.object_from_tcp_grasp[:3, 3]]
        rate = None if best is None else best.stats.get("success_rate")
        table.add_row(
            object_id,
            obj.strategy,
            str(obj.selected),
            str(len(obj.ranked)),
            *xyz,
            "-" if rate is None else f"{100.0 * float(rate):.0f}%",
        )
    _console().print(table)
    typer.echo(f"wrote {target}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``replay perception`` and the ``grasps`` group (``grasps export``)."""
    groups["replay"].command("perception")(perception)
    grasps = typer.Typer(help="Learned grasps in the object (STL) frame.", no_args_is_help=True)
    grasps.command("export")(export)
    app.add_typer(grasps, name="grasps")
