"""An object's ground truth as plain JSON (the session's ``comgrasp.object`` record)."""

from __future__ import annotations

from typing import Any

from comgrasp.catalog.spec import ObjectSpec
from comgrasp.wellknown import ATTACHMENT_MESH_PREFIX


def describe(spec: ObjectSpec) -> dict[str, Any]:
    """Ground truth of an object as plain JSON-able values (session metadata, ``--json``)."""
    lo, hi = spec.mesh.bounds
    slots = []
    for slot in spec.slots:
        filled = slot.name in spec.weights
        slots.append(
            {
                "slot": slot.name,
                "centre_m": [float(v) for v in slot.centre_m],
                "radius_m": slot.radius_m,
                "length_m": slot.length_m,
                "axis": slot.axis,
                "filled": filled,
                "mass_kg": slot.slug_density_kg_m3 * slot.volume_m3 if filled else 0.0,
            }
        )
    return {
        "object_id": spec.object_id,
        "family": spec.family,
        "geometry_id": spec.geometry_id,
        "description": spec.description,
        "mass_kg": spec.mass_kg,
        "com_m": [float(v) for v in spec.com_m],
        "inertia_kgm2": [[float(v) for v in row] for row in spec.inertia_kgm2],
        "dimensions_m": [float(v) for v in (hi - lo)],
        "bounds_m": [[float(v) for v in lo], [float(v) for v in hi]],
        "body_density_kg_m3": spec.body_density_kg_m3,
        "weights": slots,
        "mesh": f"{ATTACHMENT_MESH_PREFIX}{spec.object_id}.stl",
    }


__all__ = ["describe"]
