"""One physical object: a watertight mesh with its true mass, CoM and inertia, and its slots.

The thesis's printed objects (seed file 000_9de0d789c8269500.txt, chapter 4) change their
mass distribution by steel slugs in cylindrical pockets; which pockets hold a slug is chosen
per session. :func:`mass_properties` combines the printed body (uniform density, pockets
empty) with the slugs inserted, so the twin and the truth columns use one set of numbers.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import trimesh
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Effective density of the printed bodies (PLA at ~20 % infill with walls), kg/m^3.
BODY_DENSITY_KG_M3: Final = 250.0
#: Density of the steel inserts, kg/m^3.
STEEL_DENSITY_KG_M3: Final = 7850.0

#: How the twin collides an object: ``boxes`` (a voxel union of boxes, the built-ins) or
#: ``convex`` (its convex hull when convex, else a V-HACD convex decomposition).
COLLISION_BOXES: Final = "boxes"
COLLISION_CONVEX: Final = "convex"
COLLISION_METHODS: Final = (COLLISION_BOXES, COLLISION_CONVEX)


@dataclass(frozen=True)
class WeightSlot:
    """A cylindrical pocket in the body; an inserted slug fills it exactly."""

    name: str
    centre_m: tuple[float, float, float]  # object frame
    radius_m: float
    length_m: float
    axis: str  # "x" or "z": the cylinder's axis in the object frame
    slug_density_kg_m3: float = STEEL_DENSITY_KG_M3

    def __post_init__(self) -> None:
        if not (self.radius_m > 0.0 and self.length_m > 0.0):
            msg = f"slot {self.name}: radius and length must be positive"
            raise ValueError(msg)
        if self.axis not in ("x", "y", "z"):
            msg = f"slot {self.name}: axis must be 'x', 'y' or 'z', got {self.axis!r}"
            raise ValueError(msg)
        if not (math.isfinite(self.slug_density_kg_m3) and self.slug_density_kg_m3 > 0.0):
            msg = f"slot {self.name}: the slug's mass must be positive"
            raise ValueError(msg)

    @property
    def volume_m3(self) -> float:
        """Volume of the pocket (m^3)."""
        return math.pi * self.radius_m**2 * self.length_m

    @property
    def slug_mass_kg(self) -> float:
        """Mass of the slug that fills the pocket."""
        return self.slug_density_kg_m3 * self.volume_m3

    def inertia_about_centre(self, mass_kg: float) -> FloatArray:
        """Inertia (3 x 3, kg m^2) of a solid cylinder of ``mass_kg`` about its centre."""
        axial = 0.5 * mass_kg * self.radius_m**2
        transverse = mass_kg * (3.0 * self.radius_m**2 + self.length_m**2) / 12.0
        diagonal = [transverse, transverse, transverse]
        diagonal["xyz".index(self.axis)] = axial
        return np.diag(diagonal)


@dataclass(frozen=True)
class ObjectSpec:
    """One physical configuration of one geometry (a geometry with weights in given slots)."""

    object_id: str
    family: str  # "single-axis" | "multi-axis"
    mesh: trimesh.Trimesh  # watertight, object frame, metres
    mass_kg: float
    com_m: NDArray[np.float64]  # (3,), object frame
    inertia_kgm2: NDArray[np.float64]  # (3, 3) about the CoM, object-frame axes
    description: str = ""
    geometry_id: str = ""  # objects sharing a geometry differ only in their weights
    weights: tuple[str, ...] = field(default=())  # names of the occupied slots
    slots: tuple[WeightSlot, ...] = field(default=())  # every slot of the geometry
    body_density_kg_m3: float = BODY_DENSITY_KG_M3
    collision: str = COLLISION_BOXES
    friction: Mapping[str, float] = field(default_factory=dict)  # PhysicsParams friction_*
    stl_sha256: str = ""  # of the catalogue's STL file the mesh was read from

    def __post_init__(self) -> None:
        if not self.mass_kg > 0.0:
            msg = f"{self.object_id}: mass must be positive, got {self.mass_kg}"
            raise ValueError(msg)
        if np.shape(self.com_m) != (3,) or np.shape(self.inertia_kgm2) != (3, 3):
            msg = f"{self.object_id}: com_m must be (3,) and inertia_kgm2 (3, 3)"
            raise ValueError(msg)
        if self.collision not in COLLISION_METHODS:
            msg = f"{self.object_id}: collision must be one of {', '.join(COLLISION_METHODS)}"
            raise ValueError(msg)


@dataclass(frozen=True)
class MassProperties:
    """Mass (kg), CoM (m, object frame) and inertia about the CoM (kg m^2)."""

    mass_kg: float
    com_m: FloatArray
    inertia_kgm2: FloatArray


def mass_properties(
    mesh: trimesh.Trimesh,
    body_density_kg_m3: float,
    slots: Sequence[WeightSlot],
    filled: Sequence[str],
    *,
    body_com_m: FloatArray | None = None,
) -> MassProperties:
    """The printed body (uniform density, every pocket empty) plus the slugs in ``filled``.

    ``body_com_m`` replaces the body's CoM by a measured one (the inertia keeps the shape's).
    Sets ``mesh.density``. The operations are those the twin has always used, so the built-in
    objects keep their bits.
    """
    mesh.density = body_density_kg_m3
    body_mass = float(mesh.mass)
    centre = mesh.center_mass if body_com_m is None else body_com_m
    parts: list[tuple[float, FloatArray, FloatArray]] = [
        (
            body_mass,
            np.asarray(centre, dtype=np.float64),
            np.asarray(mesh.moment_inertia, dtype=np.float64),
        )
    ]
    for slot in slots:
        slot_centre = np.asarray(slot.centre_m, dtype=np.float64)
        density = slot.slug_density_kg_m3 if slot.name in filled else 0.0
        # the pocket's printed material is absent; a slug (if any) fills it
        delta = (density - body_density_kg_m3) * slot.volume_m3
        parts.append((delta, slot_centre, slot.inertia_about_centre(delta)))
    mass = sum(m for m, _, _ in parts)
    com = sum((m * c for m, c, _ in parts), np.zeros(3))
    com = com / mass
    inertia = np.zeros((3, 3), dtype=np.float64)
    for m, c, i_c in parts:
        d = c - com
        inertia += i_c + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return MassProperties(float(mass), com, inertia)


def stl_bytes(mesh: trimesh.Trimesh, label: str) -> bytes:
    """Binary STL of a mesh in metres: the same mesh gives the same bytes."""
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0.0)
    record = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
    data = np.zeros(len(tri), dtype=record)
    data["normal"] = normals
    data["vertices"] = tri
    header = f"comgrasp object {label} (metres)".encode("ascii", "replace")[:80].ljust(80, b" ")
    return header + struct.pack("<I", len(tri)) + data.tobytes()


__all__ = [
    "BODY_DENSITY_KG_M3",
    "COLLISION_BOXES",
    "COLLISION_CONVEX",
    "COLLISION_METHODS",
    "STEEL_DENSITY_KG_M3",
    "MassProperties",
    "ObjectSpec",
    "WeightSlot",
    "mass_properties",
    "stl_bytes",
]
