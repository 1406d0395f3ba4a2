"""``comgrasp replay stability``: recompute the in-hand stability metrics of recorded trials."""

from __future__ import annotations

from pathlib import Path

import typer


def stability(
    paths: list[Path] = typer.Argument(  # noqa: B008 - typer's declaration style
        ..., help="Session directories, folders of sessions, or trial .mcap files."
    ),
    out: Path = typer.Option(..., "--out", help="Output table, .parquet or .csv."),  # noqa: B008
    assignments: list[str] = typer.Option(  # noqa: B008
        [], "--set", help="Override a stability parameter, NAME=VALUE (repeatable)."
    ),
    workers: int = typer.Option(1, "--workers", min=1, help="Local worker processes."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Dask scheduler address (tcp://host:port); else local."
    ),
) -> None:
    """Replay the stability pipeline from the raw clouds and TF of each trial."""
    from comgrasp.analysis.stability_replay import replay_stability_to_file, summary
    from comgrasp.cli.progress import progress

    with progress("replaying trials") as update:
        target, table = replay_stability_to_file(
            paths,
            out,
            overrides=assignments,
            workers=workers,
            scheduler=scheduler,
            progress=lambda done, total: update(done, total, None),
        )
    info = summary(table)
    flags = ", ".join(f"{k}: {v}" for k, v in info["flags"].items()) or "none"
    typer.echo(f"{info['trials']} trials, {info['measured']} measured; flags: {flags}")
    typer.echo(_comparison(info["max_abs_diff_theta_deg"], info["max_abs_diff_z_m"], assignments))
    typer.echo(f"wrote {target}")


def _comparison(theta_deg: float | None, z_m: float | None, overrides: list[str]) -> str:
    """What the largest replay-vs-online difference means, in the units of ``summary``."""
    if theta_deg is None and z_m is None:
        return "no online values to compare with (the trials carry no logged metrics)"
    theta = "-" if theta_deg is None else f"{theta_deg:.3g} deg"
    z = "-" if z_m is None else f"{1000 * z_m:.3g} mm"
    diff = f"max |replay - online|: Theta {theta}, Z {z}"
    if overrides:
        return f"{diff} (expected: the replay used other parameters, {', '.join(overrides)})"
    if not theta_deg and not z_m:
        return f"{diff}: the replay reproduces the online metrics exactly"
    return (
        f"{diff}: the same parameters gave other metrics than online "
        "(recorded by another software version or platform?)"
    )


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add ``stability`` under ``comgrasp replay``."""
    groups["replay"].command("stability")(stability)
