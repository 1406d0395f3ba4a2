"""One catalogue entry: the small YAML file a lab keeps per object, read and checked.

An entry names its STL (beside it, in ``mm`` or ``m``), the printed body's mass (weighed with
every pocket empty) or density, and either the body's measured CoM or its weight slots (a
slug's position, size and mass; which slots hold one is chosen per session, ``filled`` being
the default). Friction and the twin's collision method are optional. Every problem is one
:class:`CatalogError` line naming the file.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import yaml

from comgrasp.catalog.builtin import ENTRY_FORMAT_NAME
from comgrasp.catalog.spec import COLLISION_CONVEX, COLLISION_METHODS, WeightSlot
from comgrasp.errors import ComgraspError

#: Length units an STL may be in, as metres per unit.
UNITS: Final = {"m": 1.0, "mm": 0.001}
#: Friction defaults an entry may set (the twin's ``PhysicsParams.friction_*``).
FRICTION_KEYS: Final = ("sliding", "torsional", "rolling")
FAMILIES: Final = ("single-axis", "multi-axis")
_KEYS: Final = {
    "format",
    "name",
    "description",
    "family",
    "geometry",
    "stl",
    "stl_sha256",
    "units",
    "body",
    "slots",
    "filled",
    "friction",
    "collision",
}
_SLOT_KEYS: Final = {
    "name",
    "centre_m",
    "radius_m",
    "length_m",
    "axis",
    "slug_mass_kg",
    "slug_density_kg_m3",
}


class CatalogError(ComgraspError, ValueError):
    """A catalogue entry, its STL or a lookup that cannot be used (one line: file, reason)."""


@dataclass(frozen=True)
class CatalogEntry:
    """One object of a catalogue, as its file states it (the mesh is read by the catalogue)."""

    name: str
    stl: str  # file name, relative to the entry's folder
    units: str = "m"
    body_mass_kg: float | None = None
    body_density_kg_m3: float | None = None
    body_com_m: tuple[float, float, float] | None = None
    slots: tuple[WeightSlot, ...] = ()
    filled: tuple[str, ...] = ()
    description: str = ""
    family: str = "single-axis"
    geometry: str = ""
    stl_sha256: str = ""
    friction: Mapping[str, float] = field(default_factory=dict)
    collision: str = COLLISION_CONVEX
    source: str = ""  # the file it was read from (for messages)

    @property
    def geometry_id(self) -> str:
        """Entries sharing a geometry differ only in their weights."""
        return self.geometry or self.name

    @property
    def scale(self) -> float:
        """Metres per STL unit."""
        return UNITS[self.units]

    def check_filled(self, filled: Sequence[str]) -> tuple[str, ...]:
        """``filled`` as a tuple, CatalogError naming an unknown slot."""
        names = [s.name for s in self.slots]
        unknown = [f for f in filled if f not in names]
        if unknown:
            known = ", ".join(names) or "none"
            msg = f"{self.source or self.name}: no slot {', '.join(unknown)} (slots: {known})"
            raise CatalogError(msg)
        return tuple(filled)

    def to_mapping(self) -> dict[str, Any]:
        """What the entry's YAML file holds (the inverse of :func:`entry_from_mapping`)."""
        body: dict[str, Any] = {}
        if self.body_mass_kg is not None:
            body["mass_kg"] = self.body_mass_kg
        if self.body_density_kg_m3 is not None:
            body["density_kg_m3"] = self.body_density_kg_m3
        if self.body_com_m is not None:
            body["com_m"] = list(self.body_com_m)
        out: dict[str, Any] = {
            "format": ENTRY_FORMAT_NAME,
            "name": self.name,
            "description": self.description,
            "family": self.family,
            "stl": self.stl,
            "stl_sha256": self.stl_sha256,
            "units": self.units,
            "body": body,
            "collision": self.collision,
        }
        if self.geometry:
            out["geometry"] = self.geometry
        if self.slots:
            out["slots"] = [
                {
                    "name": s.name,
                    "centre_m": list(s.centre_m),
                    "radius_m": s.radius_m,
                    "length_m": s.length_m,
                    "axis": s.axis,
                    "slug_mass_kg": s.slug_mass_kg,
                }
                for s in self.slots
            ]
            out["filled"] = list(self.filled)
        if self.friction:
            out["friction"] = dict(self.friction)
        return out


def _number(value: Any, what: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        msg = f"{what} must be a number, got {value!r}"
        raise ValueError(msg)
    number = float(value)
    if not math.isfinite(number) or (positive and number <= 0.0):
        msg = f"{what} must be {'positive' if positive else 'finite'}, got {value!r}"
        raise ValueError(msg)
    return number


def _vector(value: Any, what: str) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        msg = f"{what} must be three numbers [x, y, z], got {value!r}"
        raise ValueError(msg)
    x, y, z = (_number(v, what) for v in value)
    return (x, y, z)


def _slot(value: Any, index: int) -> WeightSlot:
    if not isinstance(value, Mapping):
        msg = f"slots[{index}] must be a mapping"
        raise ValueError(msg)
    unknown = set(value) - _SLOT_KEYS
    if unknown:
        msg = f"slots[{index}]: unknown keys {sorted(unknown)}"
        raise ValueError(msg)
    name = str(value.get("name") or "")
    if not name:
        msg = f"slots[{index}] needs a name"
        raise ValueError(msg)
    what = f"slot {name}"
    for key in ("centre_m", "radius_m", "length_m"):
        if key not in value:
            msg = f"{what}: {key} is missing"
            raise ValueError(msg)
    radius = _number(value["radius_m"], f"{what}: radius_m", positive=True)
    length = _number(value["length_m"], f"{what}: length_m", positive=True)
    volume = math.pi * radius**2 * length
    has_mass, has_density = "slug_mass_kg" in value, "slug_density_kg_m3" in value
    if has_mass == has_density:
        msg = f"{what}: give one of slug_mass_kg or slug_density_kg_m3"
        raise ValueError(msg)
    if has_mass:
        density = _number(value["slug_mass_kg"], f"{what}: slug_mass_kg", positive=True) / volume
    else:
        density = _number(value["slug_density_kg_m3"], f"{what}: slug_density_kg_m3", positive=True)
    return WeightSlot(
        name,
        _vector(value["centre_m"], f"{what}: centre_m"),
        radius,
        length,
        str(value.get("axis", "z")),
        slug_density_kg_m3=density,
    )


def entry_from_mapping(data: Any, *, source: str = "") -> CatalogEntry:
    """The entry a YAML mapping describes; CatalogError ``source: reason`` when it is bad."""
    where = source or "catalogue entry"
    try:
        return _entry(data, source)
    except (ValueError, TypeError) as err:
        if isinstance(err, CatalogError):
            raise
        raise CatalogError(f"{where}: {err}") from None


def _entry(data: Any, source: str) -> CatalogEntry:
    if not isinstance(data, Mapping):
        msg = "not a catalogue entry (a YAML mapping with name, stl, units and body)"
        raise ValueError(msg)
    unknown = set(data) - _KEYS
    if unknown:
        msg = f"unknown keys {sorted(unknown)}; known: {', '.join(sorted(_KEYS))}"
        raise ValueError(msg)
    if data.get("format", ENTRY_FORMAT_NAME) != ENTRY_FORMAT_NAME:
        msg = f"format must be {ENTRY_FORMAT_NAME!r}, got {data.get('format')!r}"
        raise ValueError(msg)
    name = str(data.get("name") or "")
    # a leading '.' would make the entry's files hidden ones (".." gives "...yaml")
    if not name or not name[0].isalnum() or not all(c.isalnum() or c in "_-." for c in name):
        msg = (
            "name must be letters, digits, '_', '-' or '.', starting with a letter or digit, "
            f"got {name!r}"
        )
        raise ValueError(msg)
    stl = str(data.get("stl") or "")
    if not stl:
        msg = "stl (the mesh file, beside the entry) is missing"
        raise ValueError(msg)
    units = str(data.get("units", ""))
    if units not in UNITS:
        msg = f"units must be mm or m (the STL's length unit), got {data.get('units')!r}"
        raise ValueError(msg)
    body = data.get("body")
    if not isinstance(body, Mapping) or set(body) - {"mass_kg", "density_kg_m3", "com_m"}:
        msg = "body must be a mapping of mass_kg (or density_kg_m3) and, without slots, com_m"
        raise ValueError(msg)
    if ("mass_kg" in body) == ("density_kg_m3" in body):
        msg = "body: give one of mass_kg (weighed, every pocket empty) or density_kg_m3"
        raise ValueError(msg)
    mass = None if "mass_kg" not in body else _number(body["mass_kg"], "mass_kg", positive=True)
    density = (
        None
        if "density_kg_m3" not in body
        else _number(body["density_kg_m3"], "density_kg_m3", positive=True)
    )
    com = None if body.get("com_m") is None else _vector(body["com_m"], "com_m")
    slots_in = data.get("slots") or []
    if not isinstance(slots_in, list):
        msg = "slots must be a list"
        raise ValueError(msg)
    slots = tuple(_slot(s, i) for i, s in enumerate(slots_in))
    if len({s.name for s in slots}) != len(slots):
        msg = "two slots share a name"
        raise ValueError(msg)
    if com is not None and slots:
        msg = "give either body.com_m or slots (the CoM then follows from the slugs), not both"
        raise ValueError(msg)
    filled_in = data.get("filled") or []
    if not isinstance(filled_in, list):
        msg = "filled must be a list of slot names"
        raise ValueError(msg)
    friction_in = data.get("friction") or {}
    if not isinstance(friction_in, Mapping) or set(friction_in) - set(FRICTION_KEYS):
        msg = f"friction must be a mapping of {', '.join(FRICTION_KEYS)}"
        raise ValueError(msg)
    friction = {
        k: _number(friction_in[k], f"friction.{k}", positive=k == "sliding")
        for k in FRICTION_KEYS
        if k in friction_in
    }
    if any(v < 0.0 for v in friction.values()):
        msg = "friction coefficients must not be negative"
        raise ValueError(msg)
    collision = str(data.get("collision", COLLISION_CONVEX))
    if collision not in COLLISION_METHODS:
        msg = f"collision must be one of {', '.join(COLLISION_METHODS)}, got {collision!r}"
        raise ValueError(msg)
    family = str(data.get("family", "single-axis"))
    if family not in FAMILIES:
        msg = f"family must be one of {', '.join(FAMILIES)}, got {family!r}"
        raise ValueError(msg)
    entry = CatalogEntry(
        name=name,
        stl=stl,
        units=units,
        body_mass_kg=mass,
        body_density_kg_m3=density,
        body_com_m=com,
        slots=slots,
        description=str(data.get("description") or ""),
        family=family,
        geometry=str(data.get("geometry") or ""),
        stl_sha256=str(data.get("stl_sha256") or ""),
        friction=friction,
        collision=collision,
        source=source,
    )
    return CatalogEntry(
        **{**entry.__dict__, "filled": entry.check_filled([str(f) for f in filled_in])}
    )


def read_entry(path: Path) -> CatalogEntry:
    """The entry of one YAML file; CatalogError naming the file otherwise."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise CatalogError(f"{path}: cannot read: {err.strerror or err}") from None
    except yaml.YAMLError as err:
        first = str(err).splitlines()[0] if str(err) else "syntax error"
        raise CatalogError(f"{path}: not valid YAML: {first}") from None
    return entry_from_mapping(data, source=str(path))


def entry_yaml(entry: CatalogEntry) -> str:
    """The YAML text of an entry (keys in a fixed order: same entry, same bytes)."""
    header = f"# comgrasp object catalogue entry: {entry.name}\n"
    return header + yaml.safe_dump(entry.to_mapping(), sort_keys=False, allow_unicode=True)


__all__ = [
    "FAMILIES",
    "FRICTION_KEYS",
    "UNITS",
    "CatalogEntry",
    "CatalogError",
    "entry_from_mapping",
    "entry_yaml",
    "read_entry",
]
