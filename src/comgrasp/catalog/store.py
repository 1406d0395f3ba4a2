"""A catalogue: the built-in objects, and a lab's folder of entries layered over them.

``open_catalog(folder)`` (or ``$COMGRASP_OBJECTS``, else the built-ins alone) is the one
lookup every command, the twin and a real cell use: ``.entry(name)`` is what the file says,
``.spec(name, filled)`` the physical object (mesh in metres, true mass, CoM and inertia).
A lab's entries cannot reuse a built-in name, so a session's object id means one object.
"""

from __future__ import annotations

import hashlib
import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
import trimesh

from comgrasp.catalog.builtin import builtin_entries, builtin_mesh
from comgrasp.catalog.entry import CatalogEntry, CatalogError, entry_from_mapping, read_entry
from comgrasp.catalog.spec import ObjectSpec, mass_properties, stl_bytes

#: Environment variable naming the catalogue folder of commands given no ``--catalog``.
CATALOG_ENV: Final = "COMGRASP_OBJECTS"
#: Folder of a catalogue holding what the twin derives from its STLs (convex decompositions).
CACHE_DIR: Final = ".cache"
#: An object's longest side must lie in this range (m): outside it the units are wrong.
EXTENT_RANGE_M: Final = (0.005, 1.0)
#: Tolerance of the table face (the lowest point of the mesh at z = 0), m.
TABLE_FACE_TOL_M: Final = 5e-4
_HULL_TOL_M: Final = 1e-6


class UnknownObjectError(CatalogError):
    """An object name that the catalogue does not hold (the message lists the known ones)."""


def sha256_hex(data: bytes) -> str:
    """Hex SHA-256 of bytes (an STL's identity in a session's object record)."""
    return hashlib.sha256(data).hexdigest()


def mesh_of_stl(data: bytes, *, units: str, where: str) -> trimesh.Trimesh:
    """A checked, watertight mesh in metres from STL bytes; CatalogError naming ``where``."""
    try:
        mesh = trimesh.load(io.BytesIO(data), file_type="stl", force="mesh")
    except Exception as err:  # trimesh raises several types for a bad file
        raise CatalogError(f"{where}: not a readable STL ({err})".splitlines()[0]) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise CatalogError(f"{where}: the STL holds no triangles")
    scale = {"m": 1.0, "mm": 0.001}[units]
    if scale != 1.0:
        mesh.apply_scale(scale)  # type: ignore[no-untyped-call]
    check_mesh(mesh, units=units, where=where)
    return mesh


def check_mesh(mesh: trimesh.Trimesh, *, units: str, where: str) -> None:
    """CatalogError unless the mesh is a closed solid of a graspable size on the table face."""
    if not mesh.is_watertight:
        raise CatalogError(f"{where}: the STL is not watertight (open edges or holes)")
    volume = float(mesh.volume)
    if not volume > 1e-12:
        raise CatalogError(f"{where}: the STL encloses no volume ({volume:.3g} m^3; inside out?)")
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    longest = float(np.max(hi - lo))
    low, high = EXTENT_RANGE_M
    if not low <= longest <= high:
        other = "mm" if units == "m" else "m"
        raise CatalogError(
            f"{where}: the object is {longest:.4g} m long with units {units}; graspable objects "
            f"are {1000 * low:.0f} mm to {high:.0f} m (are the units {other}?)"
        )
    if abs(float(lo[2])) > TABLE_FACE_TOL_M:
        raise CatalogError(
            f"{where}: the lowest point is at z = {1000 * float(lo[2]):.2f} mm; the object frame "
            "puts the table face at z = 0 (move the STL onto its build plate)"
        )


def _inside_hull(mesh: trimesh.Trimesh, point: Sequence[float]) -> bool:
    hull = mesh.convex_hull
    p = np.asarray(point, dtype=np.float64)
    offsets = np.einsum("ij,ij->i", hull.face_normals, p - hull.triangles[:, 0])
    return bool(np.all(offsets <= _HULL_TOL_M))


def build_spec(
    entry: CatalogEntry,
    mesh: trimesh.Trimesh,
    *,
    filled: Sequence[str] | None = None,
    stl_sha256: str = "",
    object_id: str | None = None,
) -> ObjectSpec:
    """The physical object of an entry on its mesh, with ``filled`` slots (default: the
    entry's); CatalogError when the CoM or a slot lies outside the object or the mass is not
    positive."""
    where = entry.source or entry.name
    occupied = entry.check_filled(entry.filled if filled is None else list(filled))
    if entry.body_density_kg_m3 is not None:
        density = entry.body_density_kg_m3
    else:
        assert entry.body_mass_kg is not None  # the reader asks for one of the two
        solid = float(mesh.volume) - sum(s.volume_m3 for s in entry.slots)
        if not solid > 0.0:
            raise CatalogError(f"{where}: the slots' pockets are larger than the object")
        density = entry.body_mass_kg / solid
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    for slot in entry.slots:
        half = np.full(3, slot.radius_m)
        half["xyz".index(slot.axis)] = slot.length_m / 2.0
        centre = np.asarray(slot.centre_m, dtype=np.float64)
        if not (
            _inside_hull(mesh, slot.centre_m)
            and np.all(centre - half >= lo - _HULL_TOL_M)
            and np.all(centre + half <= hi + _HULL_TOL_M)
        ):
            raise CatalogError(
                f"{where}: slot {slot.name} at {_mm(slot.centre_m)} mm lies outside the object"
            )
    body_com = None
    if entry.body_com_m is not None:
        if not _inside_hull(mesh, entry.body_com_m):
            raise CatalogError(
                f"{where}: com_m {_mm(entry.body_com_m)} mm lies outside the object's hull"
            )
        body_com = np.asarray(entry.body_com_m, dtype=np.float64)
    props = mass_properties(mesh, density, entry.slots, occupied, body_com_m=body_com)
    if not props.mass_kg > 0.0:
        raise CatalogError(f"{where}: the object's mass is not positive ({props.mass_kg:.4g} kg)")
    return ObjectSpec(
        object_id=object_id or entry.name,
        family=entry.family,
        mesh=mesh,
        mass_kg=props.mass_kg,
        com_m=props.com_m,
        inertia_kgm2=props.inertia_kgm2,
        description=entry.description,
        geometry_id=entry.geometry_id,
        weights=occupied,
        slots=entry.slots,
        body_density_kg_m3=density,
        collision=entry.collision,
        friction=dict(entry.friction),
        stl_sha256=stl_sha256,
    )


def _mm(values: Sequence[float]) -> str:
    return "(" + ", ".join(f"{1000.0 * v:.1f}" for v in values) + ")"


_BUILTIN: dict[str, CatalogEntry] = {}


def _builtins() -> dict[str, CatalogEntry]:
    if not _BUILTIN:
        for name, data in builtin_entries().items():
            _BUILTIN[name] = entry_from_mapping(data, source=f"built-in object {name}")
    return _BUILTIN


class Catalog:
    """The objects a command may use: the built-ins, then a lab folder's entries."""

    def __init__(self, folder: Path | None = None) -> None:
        self.folder = folder
        self._entries: dict[str, CatalogEntry] = dict(_builtins())
        self._lab: list[str] = []
        if folder is None:
            return
        if not folder.is_dir():
            raise CatalogError(f"{folder}: the object catalogue is not a folder")
        for path in sorted(folder.glob("*.yaml")):
            entry = read_entry(path)
            if entry.name in self._entries:
                clash = "a built-in object" if entry.name in _builtins() else "another entry"
                raise CatalogError(f"{path}: the name {entry.name!r} is taken by {clash}")
            self._entries[entry.name] = entry
            self._lab.append(entry.name)

    @property
    def lab_names(self) -> list[str]:
        """The folder's own entries, by file name order."""
        return list(self._lab)

    def names(self) -> list[str]:
        """Every object: the built-ins first (their order), then the folder's."""
        return list(self._entries)

    def is_builtin(self, name: str) -> bool:
        """Whether ``name`` is one of the built-in objects."""
        return name in _builtins() and name not in self._lab

    def entry(self, name: str) -> CatalogEntry:
        """The entry ``name``; UnknownObjectError lists the known names otherwise."""
        found = self._entries.get(name)
        if found is None:
            where = "" if self.folder is None else f" in {self.folder} or the built-ins"
            msg = f"unknown object {name!r}{where}; known: {', '.join(self._entries)}"
            raise UnknownObjectError(msg)
        return found

    def stl_path(self, name: str) -> Path | None:
        """The STL file of a folder entry (None for a built-in)."""
        if self.is_builtin(name) or self.folder is None:
            return None
        return self.folder / self.entry(name).stl

    def stl_file(self, name: str) -> bytes:
        """The bytes of the entry's STL (a built-in's: its float32 export, in metres)."""
        entry = self.entry(name)
        path = self.stl_path(name)
        if path is None:
            return stl_bytes(builtin_mesh(entry.geometry_id), entry.geometry_id)
        try:
            return path.read_bytes()
        except OSError as err:
            where = entry.source or name
            raise CatalogError(
                f"{where}: its STL {path} cannot be read: {err.strerror or err}"
            ) from None

    def stl_sha256(self, name: str) -> str:
        """SHA-256 of the entry's STL file."""
        return sha256_hex(self.stl_file(name))

    def mesh(self, name: str) -> trimesh.Trimesh:
        """The entry's mesh in metres, checked (a fresh copy: callers may mutate it)."""
        entry = self.entry(name)
        if self.is_builtin(name):
            return builtin_mesh(entry.geometry_id)
        data = self.stl_file(name)
        digest = sha256_hex(data)
        where = entry.source or name
        if entry.stl_sha256 and entry.stl_sha256 != digest:
            raise CatalogError(
                f"{where}: {entry.stl} changed since the entry was written (sha256 "
                f"{digest[:12]}, the entry says {entry.stl_sha256[:12]}); add the object again"
            )
        return mesh_of_stl(data, units=entry.units, where=f"{where}: {entry.stl}")

    def spec(self, name: str, filled: Sequence[str] | None = None) -> ObjectSpec:
        """The physical object ``name`` with ``filled`` slots (default: the entry's)."""
        entry = self.entry(name)
        return build_spec(entry, self.mesh(name), filled=filled, stl_sha256=self.stl_sha256(name))

    def find_sha256(self, digest: str) -> CatalogEntry | None:
        """The first entry whose STL has this SHA-256 (a session's mesh found by hash)."""
        for name in self._entries:
            entry = self._entries[name]
            if entry.stl_sha256 == digest:
                return entry
            if not entry.stl_sha256:
                try:
                    if self.stl_sha256(name) == digest:
                        return entry
                except CatalogError:
                    continue
        return None

    def geometry_specs(self) -> dict[str, ObjectSpec]:
        """One object per geometry (its first entry), by geometry id: a perception database."""
        out: dict[str, ObjectSpec] = {}
        for name, entry in self._entries.items():
            if entry.geometry_id not in out:
                out[entry.geometry_id] = self.spec(name)
        return out

    def cache_dir(self) -> Path | None:
        """Where the twin caches what it derives from the folder's STLs (None: built-ins)."""
        return None if self.folder is None else self.folder / CACHE_DIR


def catalog_folder(folder: str | Path | None) -> Path | None:
    """The folder given, else ``$COMGRASP_OBJECTS``, else None (the built-ins alone)."""
    if folder is not None and str(folder) != "":
        return Path(folder)
    env = os.environ.get(CATALOG_ENV, "")
    return Path(env) if env else None


def open_catalog(folder: str | Path | None = None) -> Catalog:
    """The catalogue in use: ``folder`` or ``$COMGRASP_OBJECTS`` over the built-ins."""
    return Catalog(catalog_folder(folder))


def object_record(spec: ObjectSpec, catalog: Catalog) -> dict[str, Any]:
    """What a session records of its object's entry: enough to find the mesh by hash and to
    notice an entry that changed since (name, STL SHA-256, mass, CoM, slots filled)."""
    entry = catalog.entry(spec.object_id)
    return {
        "name": entry.name,
        "builtin": catalog.is_builtin(entry.name),
        "stl": entry.stl,
        "stl_sha256": spec.stl_sha256,
        "units": entry.units,
        "mass_kg": spec.mass_kg,
        "com_m": [float(v) for v in spec.com_m],
        "filled": list(spec.weights),
    }


def check_record(record: Any, catalog: Catalog, *, where: str) -> CatalogEntry:
    """The entry a session's object record names, CatalogError when it is absent or its STL
    changed since the session used it (the message names the hash)."""
    if not isinstance(record, dict) or not record.get("stl_sha256"):
        raise CatalogError(f"{where}: the session records no catalogue entry for its object")
    digest = str(record["stl_sha256"])
    found = catalog.find_sha256(digest)
    name = str(record.get("name", ""))
    if found is not None and (
        catalog.is_builtin(found.name) or catalog.stl_sha256(found.name) == digest
    ):
        return found
    if found is not None:  # the entry says the hash, its STL was edited in place since
        name = found.name
    if name in catalog.names():
        raise CatalogError(
            f"{where}: the STL of {name!r} changed since the session used it (the session's "
            f"sha256 {digest}, now {catalog.stl_sha256(name)})"
        )
    raise CatalogError(
        f"{where}: no mesh with sha256 {digest} ({name!r}) in the session or the catalogue"
    )


def record_mesh_stl(record: Any, catalog: Catalog, *, where: str) -> tuple[str, bytes]:
    """(entry name, STL bytes in metres) of the object a session's record names, found by
    the STL's hash; CatalogError naming the hash when the catalogue does not hold it."""
    entry = check_record(record, catalog, where=where)
    return entry.name, stl_bytes(catalog.mesh(entry.name), entry.name)


__all__ = [
    "CACHE_DIR",
    "CATALOG_ENV",
    "EXTENT_RANGE_M",
    "Catalog",
    "UnknownObjectError",
    "build_spec",
    "catalog_folder",
    "check_mesh",
    "check_record",
    "mesh_of_stl",
    "object_record",
    "open_catalog",
    "record_mesh_stl",
    "sha256_hex",
]
