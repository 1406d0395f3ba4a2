"""Commands of the digital twin: ``comgrasp sim objects`` (the object set)."""

from __future__ import annotations

import json
from typing import Annotated

import typer


def objects(
    as_json: Annotated[
        bool, typer.Option("--json", help="Print every object's ground truth as JSON.")
    ] = False,
) -> None:
    """List the twin's objects: one id at the start of each line, then a short description."""
    from comgrasp.sim.objects import catalogue, describe

    details = [describe(spec) for spec in catalogue().values()]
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


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add this module's commands to the app."""
    groups["sim"].command("objects")(objects)
