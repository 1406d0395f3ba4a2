"""Objects of the twin: the catalogue's objects (:mod:`comgrasp.catalog`) as the twin sees them.

Every object lives in its own frame: x along the major (long) axis, z up, z = 0 on the table
face. Ground truth (mass, CoM, inertia) comes from the printed body plus the inserted weights.
The built-in set (parametric meshes like the thesis's 3D-printed objects) is the default
catalogue; a lab's folder of entries is layered over it.
"""

from __future__ import annotations

from comgrasp.catalog import Catalog, ObjectSpec, UnknownObjectError, WeightSlot, open_catalog
from comgrasp.catalog.builtin import DEFAULT_GRID_OBJECT, DEFAULT_MAJOR_AXIS_OBJECT, builtin_ids
from comgrasp.catalog.describe import describe
from comgrasp.catalog.shapes import Box, Rect, box_mesh, box_union_mesh, hex_bar_mesh, prism_mesh
from comgrasp.catalog.spec import BODY_DENSITY_KG_M3, STEEL_DENSITY_KG_M3, stl_bytes


def catalogue(catalog: Catalog | None = None) -> dict[str, ObjectSpec]:
    """Every object of the catalogue in use, by id, in a fixed order (fresh meshes)."""
    cat = catalog or open_catalog(None)
    return {name: cat.spec(name) for name in cat.names()}


def object_ids(catalog: Catalog | None = None) -> list[str]:
    """Ids of :func:`catalogue`, in its order (cheap: builds no mesh)."""
    return builtin_ids() if catalog is None else catalog.names()


def get_object(object_id: str, catalog: Catalog | None = None) -> ObjectSpec:
    """The object ``object_id``; :class:`UnknownObjectError` lists the known ids otherwise.

    Without ``catalog``: the built-ins only (``$COMGRASP_OBJECTS`` is read by commands).
    """
    return (catalog or Catalog(None)).spec(object_id)


def weight_slots(
    object_id: str, catalog: Catalog | None = None
) -> tuple[tuple[WeightSlot, bool], ...]:
    """The slots of an object's geometry and whether each holds a slug."""
    entry = (catalog or Catalog(None)).entry(object_id)
    return tuple((slot, slot.name in entry.filled) for slot in entry.slots)


def write_stl(spec: ObjectSpec) -> bytes:
    """Binary STL of the object's mesh (metres): the same object gives the same bytes."""
    return stl_bytes(spec.mesh, spec.object_id)


__all__ = [
    "BODY_DENSITY_KG_M3",
    "DEFAULT_GRID_OBJECT",
    "DEFAULT_MAJOR_AXIS_OBJECT",
    "STEEL_DENSITY_KG_M3",
    "Box",
    "ObjectSpec",
    "Rect",
    "UnknownObjectError",
    "WeightSlot",
    "box_mesh",
    "box_union_mesh",
    "catalogue",
    "describe",
    "get_object",
    "hex_bar_mesh",
    "object_ids",
    "prism_mesh",
    "weight_slots",
    "write_stl",
]
