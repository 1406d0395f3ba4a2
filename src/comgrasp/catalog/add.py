"""``comgrasp objects add``: a new entry and its STL, written only once everything checks.

The STL is copied beside the entry unchanged (its SHA-256 is the object's identity in
sessions); the entry is written last, through a temporary file and a rename, so a refused or
interrupted add leaves no entry behind and never replaces an existing file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

from comgrasp.catalog.entry import CatalogEntry, CatalogError, entry_from_mapping, entry_yaml
from comgrasp.catalog.spec import COLLISION_CONVEX, ObjectSpec, WeightSlot
from comgrasp.catalog.store import Catalog, build_spec, mesh_of_stl, sha256_hex


def _write_new(path: Path, data: bytes) -> None:
    """Write ``data`` to a new file ``path`` (FileExistsError if it exists), atomically."""
    tmp = path.with_name(f".{path.name}.partial")
    with tmp.open("xb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    try:
        os.link(tmp, path)  # fails if path exists: never replaces a file
    finally:
        tmp.unlink()


def add_object(
    folder: Path,
    name: str,
    *,
    stl: Path,
    units: str,
    mass_kg: float,
    com_m: tuple[float, float, float] | None = None,
    slots: Sequence[WeightSlot] = (),
    filled: Sequence[str] = (),
    friction: Mapping[str, float] | None = None,
    description: str = "",
    family: str = "single-axis",
    collision: str = COLLISION_CONVEX,
) -> tuple[Path, ObjectSpec]:
    """Check and write ``folder/name.yaml`` (and the STL beside it); CatalogError, with
    nothing written, when the STL, the mass, the CoM or a slot is wrong or a file exists."""
    if folder.exists() and not folder.is_dir():
        raise CatalogError(f"{folder}: the object catalogue is not a folder")
    target = folder / f"{name}.yaml"
    try:
        data = stl.read_bytes()
    except OSError as err:
        raise CatalogError(f"{stl}: cannot read the STL: {err.strerror or err}") from None
    stl_name = stl.name if stl.resolve().parent == folder.resolve() else f"{name}.stl"
    draft = CatalogEntry(
        name=name,
        stl=stl_name,
        units=units,
        body_mass_kg=mass_kg,
        body_com_m=com_m,
        slots=tuple(slots),
        filled=tuple(filled),
        description=description,
        family=family,
        stl_sha256=sha256_hex(data),
        friction=dict(friction or {}),
        collision=collision,
    )
    # through the reader: the file written is one it accepts
    entry = entry_from_mapping(draft.to_mapping(), source=str(stl))
    entry = replace(entry, source=str(stl))
    mesh = mesh_of_stl(data, units=units, where=str(stl))
    spec = build_spec(entry, mesh, stl_sha256=entry.stl_sha256)
    if folder.is_dir():
        existing = Catalog(folder)
        if name in existing.names():
            where = "a built-in object" if existing.is_builtin(name) else str(target)
            raise CatalogError(f"{target}: the name {name!r} is taken by {where}")
    elif name in Catalog(None).names():
        raise CatalogError(f"{target}: the name {name!r} is taken by a built-in object")
    if target.exists():
        raise CatalogError(f"{target}: exists; nothing written")
    stl_target = folder / stl_name
    if stl_target.exists() and sha256_hex(stl_target.read_bytes()) != entry.stl_sha256:
        raise CatalogError(f"{stl_target}: exists with other bytes; nothing written")
    folder.mkdir(parents=True, exist_ok=True)
    wrote_stl = False
    if not stl_target.exists():
        _write_new(stl_target, data)
        wrote_stl = True
    try:
        _write_new(target, entry_yaml(entry).encode("utf-8"))
    except BaseException:
        if wrote_stl:
            stl_target.unlink()
        raise
    return target, spec


__all__ = ["add_object"]
