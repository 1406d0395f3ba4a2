"""MJCF text of one grasp scene: table, the object as a free body, the mocap-driven gripper.

A built-in object collides as a union of boxes from a voxelization of its STL (MuJoCo would
collide a mesh as its convex hull, which fills the inside corner of a T, L or hammer); slots
open at the top are filled column-wise, as the inserted weights fill them. A catalogue object
collides as the convex pieces of :mod:`comgrasp.sim.collision` (mesh assets). The body carries
the object's true mass, CoM and full inertia.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray

from comgrasp.catalog.spec import ObjectSpec
from comgrasp.sim.physics_params import PhysicsParams

FloatArray = NDArray[np.float64]


def _tensor(array: NDArray[Any]) -> Any:
    """open3d tensor holding its own copy of ``array``."""
    return o3d.core.Tensor.from_numpy(np.ascontiguousarray(array)).clone()


#: Upper bound on the number of collision boxes of one object (coarser voxels beyond it).
MAX_COLLISION_BOXES = 48

_BOX_CACHE: dict[tuple[str, float], tuple[CollisionBox, ...]] = {}


@dataclass(frozen=True)
class CollisionBox:
    """An axis-aligned box in the object frame: centre and half extents (m)."""

    centre_m: tuple[float, float, float]
    half_extents_m: tuple[float, float, float]


def mesh_key(mesh: trimesh.Trimesh) -> str:
    """Content hash of a mesh (vertices and faces), for caches."""
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return digest.hexdigest()


def _occupancy(
    mesh: trimesh.Trimesh, pitch_m: float
) -> tuple[NDArray[np.bool_], FloatArray, FloatArray]:
    """Voxel occupancy (nx, ny, nz) on a grid spanning the mesh bounds exactly; lower, step."""
    lower, upper = np.asarray(mesh.bounds, dtype=np.float64)
    extent = upper - lower
    counts = np.maximum(1, np.ceil(extent / pitch_m - 1e-9)).astype(np.int64)
    step = extent / counts
    axes = [lower[a] + (np.arange(counts[a]) + 0.5) * step[a] for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    query = _tensor(grid.astype(np.float32))
    occ_flat = np.zeros(len(grid), dtype=bool)
    # One shell at a time: overlapping shells (parts concatenated, not unioned) would break the
    # parity of the inside test.
    for part in mesh.split(only_watertight=False):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            _tensor(np.asarray(part.vertices, dtype=np.float32)),
            _tensor(np.asarray(part.faces, dtype=np.uint32)),
        )
        occ_flat |= scene.compute_occupancy(query, nthreads=1).numpy().astype(bool)
    occ = occ_flat.reshape(tuple(int(c) for c in counts))
    # Fill each (x, y) column between its lowest and highest occupied voxel (weight slots).
    any_z: NDArray[np.bool_] = np.any(occ, axis=2)
    first: NDArray[np.intp] = np.argmax(occ, axis=2)
    last: NDArray[np.intp] = occ.shape[2] - 1 - np.argmax(occ[:, :, ::-1], axis=2)
    k = np.arange(occ.shape[2])[np.newaxis, np.newaxis, :]
    filled = any_z[..., np.newaxis] & (k >= first[..., np.newaxis]) & (k <= last[..., np.newaxis])
    return filled, lower, step


def _merge_boxes(occ: NDArray[np.bool_]) -> list[tuple[tuple[int, int, int], tuple[int, int, int]]]:
    """Greedy merge of occupied voxels into boxes, growing along x, then y, then z."""
    free = occ.copy()
    nx, ny, nz = occ.shape
    boxes = []
    for k in range(nz):
        for j in range(ny):
            for i in range(nx):
                if not free[i, j, k]:
                    continue
                i2 = i + 1
                while i2 < nx and free[i2, j, k]:
                    i2 += 1
                j2 = j + 1
                while j2 < ny and free[i:i2, j2, k].all():
                    j2 += 1
                k2 = k + 1
                while k2 < nz and free[i:i2, j:j2, k2].all():
                    k2 += 1
                free[i:i2, j:j2, k:k2] = False
                boxes.append(((i, j, k), (i2, j2, k2)))
    return boxes


def collision_boxes(mesh: trimesh.Trimesh, *, pitch_m: float = 0.0025) -> tuple[CollisionBox, ...]:
    """Boxes approximating ``mesh`` (object frame); cached by mesh content and pitch."""
    if not (math.isfinite(pitch_m) and pitch_m > 0.0):
        msg = f"voxel pitch must be positive, got {pitch_m}"
        raise ValueError(msg)
    key = (mesh_key(mesh), pitch_m)
    cached = _BOX_CACHE.get(key)
    if cached is not None:
        return cached
    pitch = pitch_m
    while True:
        occ, lower, step = _occupancy(mesh, pitch)
        index_boxes = _merge_boxes(occ)
        if len(index_boxes) <= MAX_COLLISION_BOXES:
            break
        pitch *= 1.5
    if not index_boxes:
        msg = "mesh encloses no volume (is it watertight?)"
        raise ValueError(msg)
    boxes = []
    for start, stop in index_boxes:
        lo = lower + np.asarray(start) * step
        hi = lower + np.asarray(stop) * step
        centre = (lo + hi) / 2.0
        half = (hi - lo) / 2.0
        boxes.append(
            CollisionBox(
                centre_m=(float(centre[0]), float(centre[1]), float(centre[2])),
                half_extents_m=(float(half[0]), float(half[1]), float(half[2])),
            )
        )
    result = tuple(boxes)
    _BOX_CACHE[key] = result
    return result


def _fmt(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def scene_xml(
    spec: ObjectSpec,
    params: PhysicsParams,
    *,
    boxes: tuple[CollisionBox, ...],
    table_z_m: float,
    hulls: tuple[FloatArray, ...] = (),
) -> str:
    """MJCF of the grasp scene; object and gripper poses are set at run time (qpos, mocap).

    The object (``spec``'s mass, CoM and inertia) collides as ``boxes``, or as the convex
    ``hulls`` (vertices, object frame) of :mod:`comgrasp.sim.collision`; friction, force,
    solver and gripper come from ``params``, the fingers' damping from its jaw force over its
    free closing speed.
    """
    p = params
    inertia = np.asarray(spec.inertia_kgm2, dtype=np.float64)
    full = _fmt(
        inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]
    )
    pad_friction = _fmt(p.friction_sliding, p.friction_torsional, p.friction_rolling)
    table_friction = _fmt(p.table_friction_sliding, p.friction_torsional, p.friction_rolling)
    object_geoms = "\n".join(
        f'      <geom name="object_box_{n}" type="box" pos="{_fmt(*b.centre_m)}" '
        f'size="{_fmt(*b.half_extents_m)}" friction="{table_friction}" condim="3" '
        f'rgba="0.8 0.5 0.2 1"/>'
        for n, b in enumerate(boxes)
    )
    hull_geoms = "\n".join(
        f'      <geom name="object_hull_{n}" type="mesh" mesh="object_hull_{n}" '
        f'friction="{table_friction}" condim="3" rgba="0.8 0.5 0.2 1"/>'
        for n in range(len(hulls))
    )
    object_geoms = "\n".join(g for g in (object_geoms, hull_geoms) if g)
    assets = ""
    if hulls:
        meshes = "\n".join(
            f'    <mesh name="object_hull_{n}" vertex="{_fmt(*np.asarray(v).ravel())}"/>'
            for n, v in enumerate(hulls)
        )
        assets = f"  <asset>\n{meshes}\n  </asset>\n"
    gripper = p.gripper
    finger_damping_ns_per_m = p.gripper_force_n / p.closing_speed_mps
    palm, finger_left, finger_right = gripper.boxes(gripper.stroke_m)
    half_travel = gripper.stroke_m / 2.0
    fingers = []
    for box, sign in ((finger_left, 1.0), (finger_right, -1.0)):
        pos = box.tcp_from_box[:3, 3]
        fingers.append(
            f'      <body name="{box.name}" pos="{_fmt(*pos)}" gravcomp="1">\n'
            f'        <joint name="{box.name}" type="slide" axis="{_fmt(0.0, -sign, 0.0)}" '
            f'range="0 {half_travel!r}" limited="true" damping="{finger_damping_ns_per_m!r}"/>\n'
            f'        <geom name="{box.name}" type="box" size="{_fmt(*box.half_extents_m)}" '
            f'mass="{gripper.finger_mass_kg!r}" friction="{pad_friction}" '
            f'condim="{p.contact_condim}" priority="2" rgba="0.2 0.2 0.2 1"/>\n'
            f"      </body>"
        )
    finger_xml = "\n".join(fingers)
    force_range = _fmt(-p.gripper_force_n, p.gripper_force_n)
    return f"""<mujoco model="comgrasp_grasp_{spec.object_id}">
  <compiler angle="radian" inertiafromgeom="auto" autolimits="true"/>
  <option timestep="{p.timestep_s!r}" gravity="0 0 -9.81" integrator="implicitfast"
          cone="elliptic" impratio="{p.impratio!r}" noslip_iterations="{p.noslip_iterations}"/>
{assets}  <worldbody>
    <geom name="table" type="box" pos="0 0 {table_z_m - 0.025!r}" size="1.0 1.0 0.025"
          friction="{table_friction}" condim="3" priority="1" rgba="0.6 0.6 0.6 1"/>
    <body name="tcp_target" mocap="true"/>
    <body name="object">
      <freejoint name="object"/>
      <inertial pos="{_fmt(*np.asarray(spec.com_m, dtype=np.float64))}" mass="{spec.mass_kg!r}"
                fullinertia="{full}"/>
{object_geoms}
    </body>
    <body name="palm" gravcomp="1">
      <freejoint name="palm"/>
      <geom name="palm" type="box" pos="{_fmt(*palm.tcp_from_box[:3, 3])}"
            size="{_fmt(*palm.half_extents_m)}" mass="{gripper.palm_mass_kg!r}"
            rgba="0.3 0.3 0.3 1"/>
{finger_xml}
    </body>
  </worldbody>
  <contact>
    <exclude body1="finger_left" body2="finger_right"/>
  </contact>
  <equality>
    <weld name="palm_to_target" body1="palm" body2="tcp_target"
          solref="{p.weld_timeconst_s!r} 1"/>
    <joint name="fingers_coupled" joint1="finger_left" joint2="finger_right"
           polycoef="0 1 0 0 0"/>
  </equality>
  <actuator>
    <motor name="finger_left" joint="finger_left" ctrlrange="{force_range}"/>
    <motor name="finger_right" joint="finger_right" ctrlrange="{force_range}"/>
  </actuator>
</mujoco>
"""
