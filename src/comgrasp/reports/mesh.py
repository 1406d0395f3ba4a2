"""Object meshes from a session's STL attachments, for outlines and the 3-D view."""

from __future__ import annotations

import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from comgrasp.wellknown import ATTACHMENT_MESH_PREFIX

_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])


def parse_stl(data: bytes) -> NDArray[np.float64]:
    """Triangles (T, 3, 3) in metres from binary or ASCII STL bytes; ValueError if neither."""
    if len(data) >= 84:
        (count,) = struct.unpack_from("<I", data, 80)
        if len(data) == 84 + 50 * count:
            rec = np.frombuffer(data, dtype=_STL_RECORD, count=count, offset=84)
            return np.asarray(rec["vertices"], dtype=np.float64).reshape(count, 3, 3)
    text = data.decode("ascii", errors="replace")
    if not text.lstrip().startswith("solid"):
        msg = f"not an STL mesh ({len(data)} bytes, neither binary nor ASCII)"
        raise ValueError(msg)
    values: list[float] = []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[0] == "vertex":
            try:
                values += [float(p) for p in parts[1:]]
            except ValueError:
                msg = f"bad STL vertex line {line.strip()!r}"
                raise ValueError(msg) from None
    if len(values) % 9:
        msg = "ASCII STL with a vertex count that is not a multiple of 3"
        raise ValueError(msg)
    return np.asarray(values, dtype=np.float64).reshape(-1, 3, 3)


def footprint_outline(tri: NDArray[np.float64], *, tol_m: float = 1e-6) -> NDArray[np.float64]:
    """Outline segments (S, 2, 2) of the mesh seen from above: boundary edges of its up faces.

    An edge of the upward-facing triangles that only one of them uses lies on the rim of a
    top face; projected on xy these draw the object's outline (and steps between heights).
    """
    if tri.ndim != 3 or tri.shape[1:] != (3, 3):
        msg = f"triangles must have shape (T, 3, 3), got {tri.shape}"
        raise ValueError(msg)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normals, axis=1)
    up = tri[(length > 0) & (normals[:, 2] > 0.5 * np.maximum(length, 1e-300))]
    if not up.shape[0]:
        return np.zeros((0, 2, 2))
    xy = np.round(up[:, :, :2] / tol_m).astype(np.int64)
    edges = np.concatenate([xy[:, [0, 1]], xy[:, [1, 2]], xy[:, [2, 0]]], axis=0)
    ordered = np.where(
        (edges[:, 0, 0] < edges[:, 1, 0])
        | ((edges[:, 0, 0] == edges[:, 1, 0]) & (edges[:, 0, 1] <= edges[:, 1, 1]))
    )[0]
    swapped = np.setdiff1d(np.arange(edges.shape[0]), ordered)
    canon = edges.copy()
    canon[swapped] = edges[swapped][:, ::-1]
    flat = canon.reshape(-1, 4)
    uniq, counts = np.unique(flat, axis=0, return_counts=True)
    rim = uniq[counts == 1].reshape(-1, 2, 2)
    rim = rim[np.any(rim[:, 0] != rim[:, 1], axis=1)]
    out: NDArray[np.float64] = rim.astype(np.float64) * tol_m
    return out


def with_catalog_mesh(
    attachments: Mapping[str, bytes],
    object_info: Mapping[str, Any] | None,
    catalog_dir: str | Path | None = None,
) -> Mapping[str, bytes]:
    """The session's attachments, with its object's mesh from the catalogue when the session
    attaches none (a lab session): found by the STL hash its ``catalog_entry`` records;
    CatalogError naming the hash when the catalogue (``catalog_dir``, ``$COMGRASP_OBJECTS``
    or the built-ins) does not hold it."""
    if any(n.startswith(ATTACHMENT_MESH_PREFIX) for n in attachments):
        return attachments
    record = (object_info or {}).get("catalog_entry")
    if not isinstance(record, Mapping):
        return attachments
    # the catalogue brings trimesh (about 1.5 s to import): only when a mesh is looked up
    from comgrasp.catalog import open_catalog, record_mesh_stl

    object_id = str((object_info or {}).get("object_id") or record.get("name"))
    _, stl = record_mesh_stl(dict(record), open_catalog(catalog_dir), where=f"object {object_id}")
    return {**attachments, f"{ATTACHMENT_MESH_PREFIX}{object_id}.stl": stl}


def object_mesh(
    attachments: Mapping[str, bytes], object_info: Mapping[str, Any] | None
) -> tuple[str, NDArray[np.float64]] | None:
    """(attachment name, triangles) of the session's object mesh, or None when absent/bad.

    Prefers ``mesh/<object_id>.stl``; else the first mesh attachment by name.
    """
    names = sorted(n for n in attachments if n.startswith(ATTACHMENT_MESH_PREFIX))
    if not names:
        return None
    object_id = (object_info or {}).get("object_id")
    wanted = f"{ATTACHMENT_MESH_PREFIX}{object_id}.stl"
    name = wanted if wanted in attachments else names[0]
    try:
        tri = parse_stl(attachments[name])
    except ValueError:
        return None
    return (name, tri) if tri.shape[0] else None


__all__ = ["footprint_outline", "object_mesh", "parse_stl", "with_catalog_mesh"]
