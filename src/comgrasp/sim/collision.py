"""Collision geometry of a catalogue object: its convex hull, or a V-HACD convex decomposition.

MuJoCo collides a mesh geom as its convex hull, which would fill the inside corner of a
concave part; a concave object therefore collides as the convex pieces of a V-HACD
decomposition (``trimesh.decomposition.convex_decomposition``, the ``vhacdx`` backend). It
takes seconds, so the pieces are cached beside the catalogue, keyed by the STL's SHA-256, the
decomposition's parameters and vhacdx's version; a convex object needs none. A cache file
carries the SHA-256 of its pieces: one that is damaged or edited is decomposed again (the
same pieces), never used. The built-in objects keep their
voxel boxes (:mod:`comgrasp.sim.mjcf`), so their sessions keep their bits.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
from pathlib import Path
from typing import Any, Final

import numpy as np
import trimesh
from numpy.typing import NDArray

from comgrasp.sim.mjcf import mesh_key
from comgrasp.sim.objects import ObjectSpec

FloatArray = NDArray[np.float64]

#: V-HACD settings (vhacdx's names): a few pieces of a printed part, single-threaded so that
#: the same STL gives the same pieces.
VHACD_PARAMS: Final[dict[str, Any]] = {
    "maxConvexHulls": 16,
    "resolution": 100_000,
    "minimumVolumePercentErrorAllowed": 1.0,
    "maxRecursionDepth": 10,
    "maxNumVerticesPerCH": 32,
    "asyncACD": False,
}
#: Version of the cache files' layout.
_CACHE_FORMAT: Final = "comgrasp.collision/2"
_MEMORY: dict[str, tuple[FloatArray, ...]] = {}


def _key(spec: ObjectSpec) -> str:
    digest = hashlib.sha256()
    digest.update((spec.stl_sha256 or mesh_key(spec.mesh)).encode("ascii"))
    digest.update(json.dumps(VHACD_PARAMS, sort_keys=True).encode("ascii"))
    digest.update(importlib.metadata.version("vhacdx").encode("ascii"))
    return digest.hexdigest()


def _pieces_sha256(pieces: list[Any]) -> str:
    """The checksum a cache file carries over its pieces (as written, canonical JSON)."""
    return hashlib.sha256(json.dumps(pieces).encode("ascii")).hexdigest()


def is_convex(mesh: trimesh.Trimesh) -> bool:
    """Whether the mesh is its own convex hull (to within 0.1 % of its volume)."""
    return bool(mesh.is_convex) or float(mesh.convex_hull.volume) <= 1.001 * float(mesh.volume)


def convex_pieces(spec: ObjectSpec, cache_dir: Path | None = None) -> tuple[FloatArray, ...]:
    """Vertices (object frame, m) of each convex piece the object collides as."""
    key = _key(spec)
    found = _MEMORY.get(key)
    if found is not None:
        return found
    if is_convex(spec.mesh):
        pieces: tuple[FloatArray, ...] = (
            np.asarray(spec.mesh.convex_hull.vertices, dtype=np.float64),
        )
    else:
        cached = None if cache_dir is None else _read(cache_dir / f"{key}.json")
        pieces = cached if cached is not None else _decompose(spec)
        if cached is None and cache_dir is not None:
            _write(cache_dir / f"{key}.json", pieces)
    _MEMORY[key] = pieces
    return pieces


def _decompose(spec: ObjectSpec) -> tuple[FloatArray, ...]:
    parts = trimesh.decomposition.convex_decomposition(spec.mesh, **VHACD_PARAMS)
    pieces = []
    for part in parts if isinstance(parts, list) else [parts]:
        vertices = part["vertices"] if isinstance(part, dict) else part.vertices
        hull = trimesh.Trimesh(vertices=np.asarray(vertices, dtype=np.float64)).convex_hull
        if float(hull.volume) > 1e-12:
            pieces.append(np.asarray(hull.vertices, dtype=np.float64))
    if not pieces:
        msg = f"{spec.object_id}: the convex decomposition gave no piece"
        raise ValueError(msg)
    return tuple(pieces)


def _read(path: Path) -> tuple[FloatArray, ...] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # absent or damaged: decompose again
    if not isinstance(data, dict) or data.get("format") != _CACHE_FORMAT:
        return None
    pieces = data.get("pieces")
    if not isinstance(pieces, list) or data.get("sha256") != _pieces_sha256(pieces):
        return None  # damaged or edited: decompose again
    try:
        return tuple(np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in data["pieces"])
    except (KeyError, TypeError, ValueError):
        return None


def _write(path: Path, pieces: tuple[FloatArray, ...]) -> None:
    """Write the cache file through a rename (a reader never sees half of it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    listed = [p.tolist() for p in pieces]
    data = {
        "format": _CACHE_FORMAT,
        "vhacd": VHACD_PARAMS,
        "vhacdx": importlib.metadata.version("vhacdx"),
        "pieces": listed,
        "sha256": _pieces_sha256(listed),
    }
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    tmp.write_text(json.dumps(data, sort_keys=True), encoding="utf-8")
    tmp.replace(path)


__all__ = ["VHACD_PARAMS", "convex_pieces", "is_convex"]
