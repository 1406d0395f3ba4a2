"""``comgrasp replay stability``: recompute the in-hand stability metrics of recorded trials."""

from __future__ import annotations

from pathlib import Path

import typer


def stability(
    paths: list[Path] = typer.Argument(  # noqa: B008 - typer's declaration style
        ..., help="Session directories, folders of sessions, or trial .mcap files."
    ),
    out: Path = typer.Option(..., "--out", help="Output table, .parquet or .csv."),  # noqa: B008
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing --out file."),
    assignments: list[str] = typer.Option(  # noqa: B008
        [], "--set", help="Override a stability parameter, NAME=VALUE (repeatable)."
    ),
    workers: int = typer.Option(1, "--workers", min=1, help="Local worker processes."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Dask scheduler address (tcp://host:port); else local."
    ),
) -> None:
    """Replay the stability pipeline from the raw clouds and TF of each trial."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from comgrasp.analysis.stability_replay import replay_stability_to_file, summary
    from comgrasp.cli.outputs import check_output

    check_output(out, overwrite=overwrite, inputs=paths)

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        transient=True,
    ) as bar:
        task = bar.add_task("replaying trials", total=None)

        def report(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        target, table = replay_stability_to_file(
            paths,
            out,
            overrides=assignments,
            workers=workers,
            scheduler=scheduler,
            progress=report,
        )
    info = summary(table)
    flags = ", ".join(f"{k}: {v}" for k, v in info["flags"].items()) or "none"
    typer.echo(f"{info['trials']} trials, {info['measured']} measured; flags: {flags}")
    theta, z = info["max_abs_diff_theta_deg"], info["max_abs_diff_z_m"]
    if theta is None and z is None:
        typer.echo("no online values to compare with")
    else:
        typer.echo(f"max |replay - online|: theta {theta} deg, z {z} m")
    typer.echo(f"wrote {target}")


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``stability`` under ``comgrasp replay``."""
    groups["replay"].command("stability")(stability)
