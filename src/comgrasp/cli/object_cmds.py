"""``comgrasp objects add|list|show``: the lab's object catalogue (STL, mass, CoM or slots).

The catalogue (trimesh) is imported inside each command, once its arguments are parsed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from comgrasp.cli.catalog_option import CatalogDir, require_catalog
from comgrasp.errors import ComgraspError


def _numbers(text: str, flag: str, count: int) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count:
        raise ComgraspError(f"objects add: {flag} {text!r}: want {count} numbers, comma-separated")
    return values


def parse_slot(text: str) -> dict[str, Any]:
    """``NAME:X,Y,Z:SLUG_KG:RADIUS_M:LENGTH_M[:AXIS]`` as a slot mapping of an entry."""
    parts = text.split(":")
    if len(parts) not in (5, 6) or not parts[0]:
        raise ComgraspError(
            f"objects add: --slot {text!r}: want NAME:X,Y,Z:SLUG_KG:RADIUS_M:LENGTH_M[:AXIS]"
        )
    x, y, z = _numbers(parts[1], "--slot", 3)
    mass, radius, length = (_numbers(p, "--slot", 1)[0] for p in parts[2:5])
    return {
        "name": parts[0],
        "centre_m": [x, y, z],
        "slug_mass_kg": mass,
        "radius_m": radius,
        "length_m": length,
        "axis": parts[5] if len(parts) == 6 else "z",
    }


def add(
    name: Annotated[str, typer.Argument(help="The object's name in the catalogue.")],
    stl: Annotated[Path, typer.Option("--stl", help="The STL file (copied beside the entry).")],
    mass_kg: Annotated[
        float, typer.Option("--mass-kg", help="Mass as weighed (with slots: every pocket empty).")
    ],
    catalog: CatalogDir = None,
    com_m: Annotated[
        str | None, typer.Option("--com-m", help="CoM X,Y,Z in the STL frame, metres.")
    ] = None,
    slots: Annotated[
        list[str] | None,
        typer.Option(
            "--slot",
            help="Weight slot NAME:X,Y,Z:SLUG_KG:RADIUS_M:LENGTH_M[:AXIS] (metres; repeatable).",
        ),
    ] = None,
    filled: Annotated[
        str, typer.Option("--filled", help="Slots holding a slug by default, comma-separated.")
    ] = "",
    units: Annotated[str, typer.Option("--units", help="The STL's unit: mm | m")] = "mm",
    friction: Annotated[
        list[str] | None,
        typer.Option("--friction", help="Friction default KEY=VALUE: sliding, torsional, rolling."),
    ] = None,
    family: Annotated[
        str, typer.Option("--family", help="single-axis | multi-axis (the grid's)")
    ] = "single-axis",
    description: Annotated[str, typer.Option("--description", help="One line.")] = "",
) -> None:
    """Add an object: check the STL (closed, sized, on the table face), mass, CoM or slots;
    write NAME.yaml and the STL into the catalogue. Nothing is written when a check fails."""
    if catalog is None:
        raise ComgraspError("objects add: --catalog DIR (or COMGRASP_OBJECTS) names the folder")
    if (com_m is None) == (not slots):
        raise ComgraspError("objects add: give --com-m X,Y,Z or --slot ... (one of the two)")
    if units not in ("mm", "m"):
        raise ComgraspError(f"objects add: --units {units!r}: must be mm or m")
    com = None if com_m is None else tuple(_numbers(com_m, "--com-m", 3))
    slot_maps = [parse_slot(s) for s in slots or []]
    friction_map: dict[str, float] = {}
    for item in friction or []:
        key, _, value = item.partition("=")
        friction_map[key.strip()] = _numbers(value, f"--friction {key}", 1)[0]
    if not stl.is_file():
        raise ComgraspError(f"{stl}: no such STL file")
    from comgrasp.catalog.add import add_object
    from comgrasp.catalog.entry import entry_from_mapping

    # the slots and friction through the entry reader: its checks and its one-line errors
    probe = entry_from_mapping(
        {
            "name": name,
            "stl": stl.name,
            "units": units,
            "body": {"mass_kg": mass_kg},
            "slots": slot_maps,
            "filled": [f for f in filled.split(",") if f],
            "friction": friction_map,
            "family": family,
        },
        source=f"objects add {name}",
    )
    target, spec = add_object(
        catalog,
        name,
        stl=stl,
        units=units,
        mass_kg=mass_kg,
        com_m=com,  # type: ignore[arg-type]
        slots=probe.slots,
        filled=probe.filled,
        friction=probe.friction,
        description=description,
        family=family,
    )
    c = spec.com_m
    typer.echo(
        f"wrote {target}: {1000.0 * spec.mass_kg:.1f} g, CoM ({1000 * c[0]:+.1f}, "
        f"{1000 * c[1]:+.1f}, {1000 * c[2]:+.1f}) mm, sha256 {spec.stl_sha256[:12]}"
    )


def list_objects(
    catalog: CatalogDir = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print every entry as JSON.")] = False,
) -> None:
    """List the catalogue in use: the built-ins, then the folder's entries."""
    require_catalog(catalog)
    from comgrasp.catalog import open_catalog

    cat = open_catalog(catalog)
    if as_json:
        entries = [cat.entry(n).to_mapping() for n in cat.names()]
        typer.echo(json.dumps(entries, indent=2, sort_keys=True))
        return
    width = max(len(n) for n in cat.names())
    for name in cat.names():
        entry = cat.entry(name)
        where = "built-in" if cat.is_builtin(name) else entry.stl
        typer.echo(f"{name:<{width}}  {entry.family:<11}  {where}  {entry.description}")


def show(
    name: Annotated[str, typer.Argument(help="An object of the catalogue.")],
    catalog: CatalogDir = None,
) -> None:
    """One object: its entry and its ground truth (mass, CoM, inertia, slots) as JSON."""
    require_catalog(catalog)
    from comgrasp.catalog import object_record, open_catalog
    from comgrasp.sim.objects import describe

    cat = open_catalog(catalog)
    spec = cat.spec(name)
    out = {
        "entry": cat.entry(name).to_mapping(),
        "truth": describe(spec),
        "record": object_record(spec, cat),
    }
    typer.echo(json.dumps(out, indent=2, sort_keys=True))


def register(app: typer.Typer, groups: dict[str, typer.Typer]) -> None:
    """Add the ``objects`` group."""
    objects = typer.Typer(
        help="The object catalogue: a lab's STLs with mass and CoM, and the built-ins.",
        no_args_is_help=True,
    )
    objects.command("add")(add)
    objects.command("list")(list_objects)
    objects.command("show")(show)
    app.add_typer(objects, name="objects")
