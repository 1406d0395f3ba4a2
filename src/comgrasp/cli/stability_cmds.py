"""``comgrasp replay stability``: re-measure recorded trials into a whole trials table.

The replay (numpy, open3d, dask) is imported inside the command, after its arguments are
checked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from comgrasp.cli.param_options import (
    AllowDamaged,
    Cache,
    OverwriteOut,
    Reward,
    SessionPaths,
    Stability,
)
from comgrasp.wording import counted


def stability(
    paths: SessionPaths,
    out: Annotated[Path, typer.Option("--out", help="Output trials table, .parquet or .csv.")],
    overwrite: OverwriteOut = False,
    stability_set: Stability = None,
    reward_set: Reward = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Local worker processes.")] = 1,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Dask scheduler address (tcp://host:port); else local."),
    ] = None,
    cache: Cache = None,
    allow_damaged: AllowDamaged = False,
) -> None:
    """Re-measure each trial from its raw clouds and TF and recompute regime, stable, drop and
    reward: the output is a trials table (the columns of ``comgrasp trials``) plus
    ``online_*`` and ``diff_*`` columns, read by summary, replay learning, ablate, report,
    com and audit like a session. A trial left out with --allow-damaged is one row with
    status ``damaged`` and the reason."""
    from comgrasp.cli.inputs import require_sessions
    from comgrasp.cli.outputs import check_output, mark_output
    from comgrasp.errors import ReplayError
    from comgrasp.wellknown import TABLE_SUFFIXES

    if out.suffix.lower() not in TABLE_SUFFIXES:
        raise ReplayError(f"{out}: output must end in .parquet or .csv")
    check_output(out, overwrite=overwrite, inputs=paths)
    require_sessions(paths)
    from comgrasp.analysis.pipeline import replay_stability
    from comgrasp.analysis.stability.measure_cache import MeasureCache
    from comgrasp.analysis.stability.replay import summary
    from comgrasp.cli.progress import progress
    from comgrasp.dataset.trialset import missing_note, write_trialset

    store = None if cache is None else MeasureCache(cache)
    damaged: list[str] = []
    with progress("replaying trials") as update:
        ts = replay_stability(
            paths,
            stability=stability_set or [],
            reward=reward_set or [],
            workers=workers,
            scheduler=scheduler,
            progress=lambda done, total: update(done, total, None),
            cache=store,
            warn=damaged.append,
            allow_damaged=allow_damaged,
        )
    for line in damaged:  # after the bar: one line per damaged trial file
        typer.echo(f"warning: {line}", err=True)
    target = write_trialset(ts, out)
    mark_output(target)
    info = summary(ts.trials)
    flags = ", ".join(f"{k}: {v}" for k, v in info["flags"].items()) or "none"
    typer.echo(f"{counted(info['trials'], 'trial')}, {info['measured']} measured; flags: {flags}")
    typer.echo(
        _comparison(
            info["max_abs_diff_theta_deg"],
            info["max_abs_diff_z_m"],
            [*(stability_set or []), *(reward_set or [])],
        )
    )
    if ts.missing:
        typer.echo(f"{missing_note(ts.missing)} (rows with status 'damaged' in {target.name})")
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
