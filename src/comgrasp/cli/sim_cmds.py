"""Commands of the digital twin: ``comgrasp sim objects`` (the object set) and ``comgrasp sim
accuracy`` (the stability measurement against the twin's ground truth).

The twin (mujoco, open3d) is imported inside each command, once its arguments are checked.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from comgrasp.cli.catalog_option import CatalogDir, require_catalog
from comgrasp.cli.param_options import Stability
from comgrasp.sim.accuracy_options import ACCURACY_DEFAULTS as STUDY


def objects(
    as_json: Annotated[
        bool, typer.Option("--json", help="Print every object's ground truth as JSON.")
    ] = False,
    catalog: CatalogDir = None,
) -> None:
    """List the catalogue in use: one id at the start of each line, then a short description."""
    require_catalog(catalog)
    from comgrasp.catalog import open_catalog
    from comgrasp.sim.objects import catalogue, describe

    details = [describe(spec) for spec in catalogue(open_catalog(catalog)).values()]
    if as_json:
        typer.echo(json.dumps(details, indent=2, sort_keys=True))
        return
    width = max(len(d["object_id"]) for d in details)
    for d in details:
        com_mm = ", ".join(f"{1000.0 * v:+.1f}" for v in d["com_m"])
        dims_mm = " x ".join(f"{1000.0 * v:.0f}" for v in d["dimensions_m"])
        filled = ",".join(w["slot"] for w in d["weights"] if w["filled"]) or "-"
        typer.echo(
            f"{d['object_id']:<{width}}  {d['family']:<11}  {1000.0 * d['mass_kg']:5.0f} g  "
            f"{dims_mm} mm  CoM ({com_mm}) mm  weights: {filled}  {d['description']}"
        )


#: The default study, as the options are typed.
_SEEDS = ",".join(map(str, STUDY.seeds))
_ESTIMATORS = ",".join(STUDY.estimators)
_Seeds = Annotated[str, typer.Option("--seeds", help="Seeds of the study, comma-separated.")]
_Trials = Annotated[int, typer.Option("--trials", min=1, help="Trials per session.")]
_Estimators = Annotated[
    str, typer.Option("--estimator", help="Estimators to compare: seed, consistent.")
]


def accuracy(
    paths: Annotated[
        list[Path] | None, typer.Argument(help="Twin sessions to measure (else --sessions).")
    ] = None,
    sessions: Annotated[
        Path | None,
        typer.Option(
            "--sessions",
            help="Directory of the study's sessions: each object x seed, reused if recorded.",
        ),
    ] = None,
    seeds: _Seeds = _SEEDS,
    trials: _Trials = STUDY.trials,
    estimators: _Estimators = _ESTIMATORS,
    stability_set: Stability = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Replay processes.")] = 1,
    as_json: Annotated[bool, typer.Option("--json", help="Print the tables as JSON.")] = False,
) -> None:
    """Stability measurement vs the twin's truth: per object, median and p95 errors, flags."""
    from comgrasp.cli.inputs import require_sessions

    try:
        seed_list = [int(s) for s in seeds.split(",") if s.strip()]
    except ValueError as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    require_sessions(paths or [])
    from comgrasp.sim.accuracy import format_table, run_study

    try:
        results = run_study(
            paths=paths or [],
            sessions_dir=sessions,
            seeds=seed_list,
            trials=trials,
            estimators=[e.strip() for e in estimators.split(",") if e.strip()],
            overrides=stability_set or [],
            workers=workers,
            progress=lambda text: typer.echo(text, err=True),
        )
    except (ValueError, FileExistsError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    if as_json:
        out = {r.estimator: r.table.to_dicts() for r in results}
        typer.echo(json.dumps(out, indent=2, sort_keys=True))
        return
    for r in results:
        typer.echo(f"estimator {r.estimator}: |measured - true| (dtheta deg, dz mm)")
        typer.echo(format_table(r.table))


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add this module's commands to the app."""
    groups["sim"].command("objects")(objects)
    groups["sim"].command("accuracy")(accuracy)
