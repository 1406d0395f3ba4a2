"""Parametric meshes of printed test objects: box unions and prisms in the object frame.

The object frame: x along the major (long) axis, z up, origin at the centre of the footprint
with z = 0 on the table face.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import trimesh

Box = tuple[tuple[float, float, float], tuple[float, float, float]]  # (lower, upper) corners, m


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


__all__ = ["Box", "Rect", "box_mesh", "box_union_mesh", "hex_bar_mesh", "prism_mesh"]
