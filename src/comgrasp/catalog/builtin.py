"""The built-in catalogue: the ten parametric objects of the twin, as catalogue entries.

Like the thesis's 3D-printed set (seed file 000_9de0d789c8269500.txt, chapter 4): two
single-axis geometries with a slug in one of three slots, three multi-axis ones. Each object
is an entry of the same format as a lab's (:mod:`comgrasp.catalog.entry_file`); its STL is the
float32 export of a parametric mesh, and the twin uses that exact (float64) mesh, so sessions
recorded before the catalogue existed replay to the same bits.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

import trimesh

from comgrasp.catalog.shapes import box_union_mesh, hex_bar_mesh
from comgrasp.catalog.spec import BODY_DENSITY_KG_M3, COLLISION_BOXES, WeightSlot


@dataclass(frozen=True)
class _Geometry:
    geometry_id: str
    family: str
    description: str
    mesh_fn: Callable[[], trimesh.Trimesh]
    slots: tuple[WeightSlot, ...]
    configurations: tuple[tuple[str, tuple[str, ...]], ...]  # (object_id, occupied slots)


def _bar_a_mesh() -> trimesh.Trimesh:
    return box_union_mesh(
        [
            ((-0.130, -0.014, 0.0), (0.080, 0.014, 0.028)),  # slotted bar, 28 x 28 mm
            ((0.080, -0.048, 0.0), (0.130, 0.048, 0.032)),  # wide end stop, 96 mm > stroke
        ]
    )


def _handle_b_mesh() -> trimesh.Trimesh:
    return hex_bar_mesh(0.220, 0.028)


def _tee_a_mesh() -> trimesh.Trimesh:
    return box_union_mesh(
        [
            ((-0.110, -0.015, 0.0), (0.080, 0.015, 0.030)),  # stem
            ((0.080, -0.080, 0.0), (0.110, 0.080, 0.030)),  # cross bar
        ]
    )


def _ell_a_mesh() -> trimesh.Trimesh:
    return box_union_mesh(
        [
            ((-0.110, -0.070, 0.0), (0.110, -0.040, 0.028)),  # long arm along x
            ((0.080, -0.040, 0.0), (0.110, 0.070, 0.028)),  # short arm along y
        ]
    )


def _hammer_a_mesh() -> trimesh.Trimesh:
    return box_union_mesh(
        [
            ((-0.115, -0.0125, 0.0), (0.075, 0.0125, 0.025)),  # handle
            ((0.075, -0.060, 0.0), (0.115, 0.060, 0.036)),  # head
        ]
    )


def _x_slot(name: str, x_m: float, z_m: float, radius_m: float = 0.010) -> WeightSlot:
    return WeightSlot(name, (x_m, 0.0, z_m), radius_m, 0.040, "x")


def _z_slot(name: str, x_m: float, y_m: float, z_m: float, radius_m: float) -> WeightSlot:
    return WeightSlot(name, (x_m, y_m, z_m), radius_m, 0.022, "z")


_GEOMETRIES: Final = (
    _Geometry(
        "bar_a",
        "single-axis",
        "28 mm square bar with a 96 mm wide end stop; three slots for a 99 g steel slug",
        _bar_a_mesh,
        (
            _x_slot("left", -0.100, 0.014),
            _x_slot("center", -0.030, 0.014),
            _x_slot("right", 0.040, 0.014),
        ),
        (("bar_a_center", ("center",)), ("bar_a_left", ("left",)), ("bar_a_right", ("right",))),
    ),
    _Geometry(
        "handle_b",
        "single-axis",
        "hexagonal handle, 28 mm across flats; slots at -7, 0, +7 cm for an 80 g slug",
        _handle_b_mesh,
        (
            _x_slot("left", -0.070, 0.014, 0.009),
            _x_slot("center", 0.0, 0.014, 0.009),
            _x_slot("right", 0.070, 0.014, 0.009),
        ),
        (
            ("handle_b_left", ("left",)),
            ("handle_b_center", ("center",)),
            ("handle_b_right", ("right",)),
        ),
    ),
    _Geometry(
        "tee_a",
        "multi-axis",
        "T: 190 mm stem and 160 mm cross bar, 30 mm square; 54 g slug in one cross-bar end",
        _tee_a_mesh,
        (
            _z_slot("bar_end", 0.095, 0.055, 0.015, 0.010),
            _z_slot("stem", -0.070, 0.0, 0.015, 0.010),
        ),
        (("tee_a", ("bar_end",)), ("tee_a_stem", ("stem",))),
    ),
    _Geometry(
        "ell_a",
        "multi-axis",
        "L: 220 mm and 140 mm arms, 30 x 28 mm; 54 g slug at the corner",
        _ell_a_mesh,
        (_z_slot("corner", 0.095, -0.055, 0.014, 0.010),),
        (("ell_a", ("corner",)),),
    ),
    _Geometry(
        "hammer_a",
        "multi-axis",
        "hammer: 25 mm handle and a 120 mm head; 78 g slug in the head",
        _hammer_a_mesh,
        (_z_slot("head", 0.095, 0.0, 0.018, 0.0120),),
        (("hammer_a", ("head",)),),
    ),
)

#: Objects the twin uses by default: the single-axis one (major-axis) and the grid one.
DEFAULT_MAJOR_AXIS_OBJECT: Final = "bar_a_center"
DEFAULT_GRID_OBJECT: Final = "hammer_a"


def builtin_ids() -> list[str]:
    """Ids of the built-in objects, in the catalogue's order (cheap: builds no mesh)."""
    return [oid for g in _GEOMETRIES for oid, _ in g.configurations]


def builtin_mesh(geometry_id: str) -> trimesh.Trimesh:
    """A fresh copy of a built-in geometry's exact mesh (metres, object frame)."""
    for geometry in _GEOMETRIES:
        if geometry.geometry_id == geometry_id:
            return geometry.mesh_fn()
    msg = f"no built-in geometry {geometry_id!r}"
    raise KeyError(msg)


def _slot_mapping(slot: WeightSlot) -> dict[str, Any]:
    return {
        "name": slot.name,
        "centre_m": list(slot.centre_m),
        "radius_m": slot.radius_m,
        "length_m": slot.length_m,
        "axis": slot.axis,
        "slug_density_kg_m3": slot.slug_density_kg_m3,
    }


def builtin_entries() -> dict[str, dict[str, Any]]:
    """The built-in objects as entry mappings (what their YAML files hold), by id."""
    out: dict[str, dict[str, Any]] = {}
    for geometry in _GEOMETRIES:
        for object_id, occupied in geometry.configurations:
            out[object_id] = {
                "format": ENTRY_FORMAT_NAME,
                "name": object_id,
                "description": geometry.description,
                "family": geometry.family,
                "geometry": geometry.geometry_id,
                "stl": f"{geometry.geometry_id}.stl",
                "units": "m",
                "body": {"density_kg_m3": BODY_DENSITY_KG_M3},
                "slots": [_slot_mapping(s) for s in geometry.slots],
                "filled": list(occupied),
                "collision": COLLISION_BOXES,
            }
    return out


#: ``format`` of an entry file.
ENTRY_FORMAT_NAME: Final = "comgrasp.object/1"

__all__ = [
    "DEFAULT_GRID_OBJECT",
    "DEFAULT_MAJOR_AXIS_OBJECT",
    "ENTRY_FORMAT_NAME",
    "builtin_entries",
    "builtin_ids",
    "builtin_mesh",
]
