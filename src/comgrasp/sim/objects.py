"""Objects of the twin: parametric meshes like the thesis's 3D-printed set, with weight slots.

Every object lives in its own frame: x along the major (long) axis, z up, origin at the
centre of the footprint with z = 0 on the table face. Ground truth (mass, CoM, inertia)
comes from the printed body plus the inserted weights.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
import trimesh
from numpy.typing import NDArray

from comgrasp.errors import ComgraspError
from comgrasp.wellknown import ATTACHMENT_MESH_PREFIX

FloatArray = NDArray[np.float64]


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

    def __post_init__(self) -> None:
        if self.mass_kg <= 0.0:
            msg = f"{self.object_id}: mass must be positive, got {self.mass_kg}"
            raise ValueError(msg)
        if np.shape(self.com_m) != (3,) or np.shape(self.inertia_kgm2) != (3, 3):
            msg = f"{self.object_id}: com_m must be (3,) and inertia_kgm2 (3, 3)"
            raise ValueError(msg)


# Building blocks --------------------------------------------------------------------------

Box = tuple[tuple[float, float, float], tuple[float, float, float]]  # (lower, upper) corners, m

#: Effective density of the printed bodies (PLA at ~20 % infill with walls), kg/m^3.
BODY_DENSITY_KG_M3: Final = 250.0
#: Density of the steel inserts, kg/m^3.
STEEL_DENSITY_KG_M3: Final = 7850.0


@dataclass(frozen=True)
class WeightSlot:
    """A cylindrical pocket in the body; an inserted steel slug fills it exactly."""

    name: str
    centre_m: tuple[float, float, float]  # object frame
    radius_m: float
    length_m: float
    axis: str  # "x" or "z": the cylinder's axis in the object frame

    def __post_init__(self) -> None:
        if self.radius_m <= 0.0 or self.length_m <= 0.0:
            msg = f"slot {self.name}: radius and length must be positive"
            raise ValueError(msg)
        if self.axis not in ("x", "z"):
            msg = f"slot {self.name}: axis must be 'x' or 'z', got {self.axis!r}"
            raise ValueError(msg)

    @property
    def volume_m3(self) -> float:
        """Volume of the pocket (m^3)."""
        return math.pi * self.radius_m**2 * self.length_m

    def inertia_about_centre(self, mass_kg: float) -> FloatArray:
        """Inertia (3 x 3, kg m^2) of a solid cylinder of ``mass_kg`` about its centre."""
        axial = 0.5 * mass_kg * self.radius_m**2
        transverse = mass_kg * (3.0 * self.radius_m**2 + self.length_m**2) / 12.0
        if self.axis == "x":
            return np.diag([axial, transverse, transverse])
        return np.diag([transverse, transverse, axial])


@dataclass(frozen=True)
class _Geometry:
    geometry_id: str
    family: str
    description: str
    mesh_fn: Callable[[], trimesh.Trimesh]
    slots: tuple[WeightSlot, ...]
    configurations: tuple[tuple[str, tuple[str, ...]], ...]  # (object_id, occupied slots)


def box_union_mesh(boxes: Sequence[Box]) -> trimesh.Trimesh:
    """Watertight mesh of a union of axis-aligned boxes (no boolean engine needed).

    The boxes' faces cut space into a rectilinear grid; the boundary between occupied and
    empty cells becomes the surface, so neighbouring quads share vertices (no T-junctions).
    Boxes must not touch along an edge only (that would make the union non-manifold).
    """
    if not boxes:
        msg = "box_union_mesh needs at least one box"
        raise ValueError(msg)
    lo = np.array([b[0] for b in boxes], dtype=np.float64)
    hi = np.array([b[1] for b in boxes], dtype=np.float64)
    if np.any(hi <= lo):
        msg = "every box needs upper > lower on all axes"
        raise ValueError(msg)
    cuts = [np.unique(np.round(np.concatenate([lo[:, a], hi[:, a]]), 9)) for a in range(3)]
    centres = [(c[:-1] + c[1:]) / 2.0 for c in cuts]
    gx, gy, gz = np.meshgrid(*centres, indexing="ij")
    occ = np.zeros(gx.shape, dtype=bool)
    for b_lo, b_hi in zip(lo, hi, strict=True):
        occ |= (
            (gx > b_lo[0])
            & (gx < b_hi[0])
            & (gy > b_lo[1])
            & (gy < b_hi[1])
            & (gz > b_lo[2])
            & (gz < b_hi[2])
        )
    dims = tuple(len(c) for c in cuts)

    def vid(i: int, j: int, k: int) -> int:
        return (i * dims[1] + j) * dims[2] + k

    padded = np.pad(occ, 1)
    faces: list[tuple[int, int, int]] = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        for idx in zip(*np.nonzero(occ), strict=True):
            cell = np.array(idx)
            for direction in (-1, 1):
                nb = cell + 1
                nb[axis] += direction
                if padded[tuple(nb)]:
                    continue
                base = cell.copy()
                if direction == 1:
                    base[axis] += 1
                corners = []
                for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                    c = base.copy()
                    c[u] += du
                    c[v] += dv
                    corners.append(vid(int(c[0]), int(c[1]), int(c[2])))
                # (u, v, axis) is right-handed for axis 0, 2 and left-handed for axis 1
                outward = direction if axis != 1 else -direction
                if outward < 0:
                    corners.reverse()
                faces.append((corners[0], corners[1], corners[2]))
                faces.append((corners[0], corners[2], corners[3]))
    gvx, gvy, gvz = np.meshgrid(*cuts, indexing="ij")
    vertices = np.stack([gvx.ravel(), gvy.ravel(), gvz.ravel()], axis=1)
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.array(faces), process=True)
    mesh.remove_unreferenced_vertices()
    if not mesh.is_watertight or mesh.volume <= 0.0:
        msg = "box union did not give a closed, outward-facing mesh"
        raise ValueError(msg)
    return mesh


Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 (m)


def prism_mesh(
    rects: Sequence[Rect], outline: Sequence[tuple[float, float]], height_m: float
) -> trimesh.Trimesh:
    """Prism of a rectilinear footprint: caps from ``rects``, sides from the CCW ``outline``.

    Centred on its footprint's bounding box, z = 0 on the table face (the object frame).
    """
    verts: list[tuple[float, float, float]] = []
    faces: list[tuple[int, int, int]] = []

    def add(v: tuple[float, float, float]) -> int:
        verts.append(v)
        return len(verts) - 1

    for x0, y0, x1, y1 in rects:
        for z, up in ((height_m, True), (0.0, False)):
            a, b, c, d = add((x0, y0, z)), add((x1, y0, z)), add((x1, y1, z)), add((x0, y1, z))
            faces += [(a, b, c), (a, c, d)] if up else [(a, c, b), (a, d, c)]
    for i, p in enumerate(outline):
        q = outline[(i + 1) % len(outline)]
        a0, b0 = add((p[0], p[1], 0.0)), add((q[0], q[1], 0.0))
        a1, b1 = add((p[0], p[1], height_m)), add((q[0], q[1], height_m))
        faces += [(a0, b0, b1), (a0, b1, a1)]
    mesh = trimesh.Trimesh(np.array(verts), np.array(faces), process=True)
    lo, hi = mesh.bounds
    mesh.apply_translation((-(lo[0] + hi[0]) / 2.0, -(lo[1] + hi[1]) / 2.0, 0.0))
    return mesh


def box_mesh(length_m: float, width_m: float, height_m: float) -> trimesh.Trimesh:
    """A bar: x along the length, z = 0 on the table face."""
    x, y = length_m / 2.0, width_m / 2.0
    return prism_mesh([(-x, -y, x, y)], [(-x, -y), (x, -y), (x, y), (-x, y)], height_m)


def hex_bar_mesh(length_m: float, across_flats_m: float) -> trimesh.Trimesh:
    """Hexagonal prism along x, flats on the table (z = 0) and on top, centred in x and y."""
    r = across_flats_m / math.sqrt(3.0)
    angles = np.radians(np.arange(0.0, 360.0, 60.0))
    ring = np.stack([r * np.cos(angles), r * np.sin(angles) + across_flats_m / 2.0], axis=1)
    # ring points in the (y, z) plane; x = -L/2 (0..5) and +L/2 (6..11)
    half = length_m / 2.0
    vertices = np.concatenate(
        [
            np.column_stack([np.full(6, -half), ring]),
            np.column_stack([np.full(6, half), ring]),
        ]
    )
    faces: list[tuple[int, int, int]] = []
    for i in range(1, 5):
        faces.append((0, i + 1, i))  # -x cap, normal -x
        faces.append((6, 6 + i, 6 + i + 1))  # +x cap, normal +x
    for i in range(6):
        j = (i + 1) % 6
        faces.append((i, j, 6 + j))
        faces.append((i, 6 + j, 6 + i))
    vertices = np.round(vertices, 12) + 0.0  # exact zero on the table face
    mesh = trimesh.Trimesh(vertices=vertices, faces=np.array(faces), process=True)
    if not mesh.is_watertight or mesh.volume <= 0.0:
        msg = "hex bar mesh is not closed"
        raise ValueError(msg)
    return mesh


# The set ------------------------------------------------------------------------------------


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


def _build(geometry: _Geometry, object_id: str, occupied: tuple[str, ...]) -> ObjectSpec:
    mesh = geometry.mesh_fn()
    mesh.density = BODY_DENSITY_KG_M3
    body_mass = float(mesh.mass)
    parts: list[tuple[float, FloatArray, FloatArray]] = [
        (
            body_mass,
            np.asarray(mesh.center_mass, dtype=np.float64),
            np.asarray(mesh.moment_inertia, dtype=np.float64),
        )
    ]
    for slot in geometry.slots:
        centre = np.asarray(slot.centre_m, dtype=np.float64)
        density = STEEL_DENSITY_KG_M3 if slot.name in occupied else 0.0
        # the pocket's printed material is absent; a slug (if any) fills it
        delta = (density - BODY_DENSITY_KG_M3) * slot.volume_m3
        parts.append((delta, centre, slot.inertia_about_centre(delta)))
    mass = sum(m for m, _, _ in parts)
    com = sum((m * c for m, c, _ in parts), np.zeros(3))
    com = com / mass
    inertia = np.zeros((3, 3), dtype=np.float64)
    for m, c, i_c in parts:
        d = c - com
        inertia += i_c + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    return ObjectSpec(
        object_id=object_id,
        family=geometry.family,
        mesh=mesh,
        mass_kg=float(mass),
        com_m=com,
        inertia_kgm2=inertia,
        description=geometry.description,
        geometry_id=geometry.geometry_id,
        weights=occupied,
    )


def catalogue() -> dict[str, ObjectSpec]:
    """Every object of the twin, by id, in a fixed order (fresh meshes: callers may mutate)."""
    return {
        object_id: _build(geometry, object_id, occupied)
        for geometry in _GEOMETRIES
        for object_id, occupied in geometry.configurations
    }


def object_ids() -> list[str]:
    """Ids of :func:`catalogue`, in its order (cheap: builds no mesh)."""
    return [oid for g in _GEOMETRIES for oid, _ in g.configurations]


class UnknownObjectError(ComgraspError, ValueError):
    """An object id that the catalogue does not hold (the message lists the known ids)."""


def get_object(object_id: str) -> ObjectSpec:
    """The object ``object_id``; :class:`UnknownObjectError` lists the known ids otherwise."""
    for geometry in _GEOMETRIES:
        for oid, occupied in geometry.configurations:
            if oid == object_id:
                return _build(geometry, oid, occupied)
    msg = f"unknown object {object_id!r}; known: {', '.join(object_ids())}"
    raise UnknownObjectError(msg)


def weight_slots(object_id: str) -> tuple[tuple[WeightSlot, bool], ...]:
    """The slots of an object's geometry and whether each holds a steel slug."""
    for geometry in _GEOMETRIES:
        for oid, occupied in geometry.configurations:
            if oid == object_id:
                return tuple((slot, slot.name in occupied) for slot in geometry.slots)
    msg = f"unknown object {object_id!r}; known: {', '.join(object_ids())}"
    raise UnknownObjectError(msg)


def describe(spec: ObjectSpec) -> dict[str, Any]:
    """Ground truth of an object as plain JSON-able values (session metadata, ``--json``)."""
    lo, hi = spec.mesh.bounds
    slots = []
    for slot, filled in weight_slots(spec.object_id):
        slots.append(
            {
                "slot": slot.name,
                "centre_m": [float(v) for v in slot.centre_m],
                "radius_m": slot.radius_m,
                "length_m": slot.length_m,
                "axis": slot.axis,
                "filled": filled,
                "mass_kg": STEEL_DENSITY_KG_M3 * slot.volume_m3 if filled else 0.0,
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
        "body_density_kg_m3": BODY_DENSITY_KG_M3,
        "weights": slots,
        "mesh": f"{ATTACHMENT_MESH_PREFIX}{spec.object_id}.stl",
    }


def write_stl(spec: ObjectSpec) -> bytes:
    """Binary STL of the object's mesh (metres): the same object gives the same bytes."""
    mesh = spec.mesh
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0.0)
    record = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
    data = np.zeros(len(tri), dtype=record)
    data["normal"] = normals
    data["vertices"] = tri
    header = f"comgrasp object {spec.object_id} (metres)".encode("ascii")[:80].ljust(80, b" ")
    return header + struct.pack("<I", len(tri)) + data.tobytes()
