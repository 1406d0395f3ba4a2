"""Depth frames of the twin's RealSense cameras by raycasting (open3d, CPU only).

Each pixel casts one pinhole ray in the camera optical frame (z forward, x right, y down). The
hit's z is perturbed along the ray with the stereo noise sigma(z) ∝ z^2 of the camera model;
pixels without a hit, outside [min_z, max_z], at grazing incidence or randomly dropped (hole
rate) are NaN, as a RealSense reports holes. The result is an organized (H, W, 3) float32
cloud, the layout the recorder writes as an organized PointCloud2.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray

from comgrasp import pinhole
from comgrasp.array_checks import matrix4
from comgrasp.robot.gripper import GripperGeometry
from comgrasp.sim.realsense import CameraModel
from comgrasp.transforms import invert, look_at

FloatArray = NDArray[np.float64]


def _tensor(array: NDArray[Any]) -> Any:
    """open3d tensor holding its own copy of ``array``."""
    return o3d.core.Tensor.from_numpy(np.ascontiguousarray(array)).clone()


MeshPlacement = tuple[trimesh.Trimesh, FloatArray]  # (mesh in its own frame, world_from_mesh)
Colour = tuple[int, int, int]

#: Colours of the grasp scene (RGB) for the optional colour image.
OBJECT_COLOUR: Colour = (230, 120, 40)
TABLE_COLOUR: Colour = (150, 150, 150)
GRIPPER_COLOUR: Colour = (45, 45, 50)

#: Shading of the optional colour image: ambient share + diffuse share (Lambert, headlight).
_AMBIENT = 0.35


@dataclass(frozen=True)
class RenderedFrame:
    """One depth frame: organized cloud, optional colour, and which mesh each pixel shows."""

    points: NDArray[np.float32]  # (H, W, 3) optical frame, metres, NaN holes
    rgb: NDArray[np.uint8] | None  # (H, W, 3) or None when no colours were given
    mesh_index: NDArray[np.int32]  # (H, W) index into the meshes argument, -1 where no hit

    def __post_init__(self) -> None:
        h, w = self.mesh_index.shape
        if self.points.shape != (h, w, 3):
            msg = f"points must be ({h}, {w}, 3), got {self.points.shape}"
            raise ValueError(msg)
        if self.rgb is not None and self.rgb.shape != (h, w, 3):
            msg = f"rgb must be ({h}, {w}, 3), got {self.rgb.shape}"
            raise ValueError(msg)

    @property
    def valid_fraction(self) -> float:
        """Share of pixels with a depth value."""
        return float(np.mean(np.isfinite(self.points[..., 2])))


def pixel_rays(camera: CameraModel) -> NDArray[np.float32]:
    """Ray directions (H, W, 3) with z = 1 of every pixel, so a ray's hit distance is its z."""
    return pinhole.pixel_rays(
        camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy
    )


@lru_cache(maxsize=16)
def _unit_rays(camera: CameraModel) -> NDArray[np.float32]:
    """Unit ray directions (H, W, 3), for the incidence angle."""
    rays = pixel_rays(camera).astype(np.float64)
    norm: NDArray[np.float64] = np.linalg.norm(rays, axis=-1, keepdims=True)
    unit: NDArray[np.float32] = (rays / norm).astype(np.float32)
    unit.setflags(write=False)
    return unit


@lru_cache(maxsize=16)
def _ray_tensor(camera: CameraModel) -> Any:
    """open3d ray tensor (H, W, 6): origin at the optical centre, directions of pixel_rays."""
    rays = np.zeros((camera.height, camera.width, 6), dtype=np.float32)
    rays[..., 3:] = pixel_rays(camera)
    return _tensor(rays)


def render_frame(
    camera: CameraModel,
    world_from_camera_optical: FloatArray,
    meshes: Sequence[MeshPlacement],
    rng: np.random.Generator,
    *,
    colours: Sequence[Colour] | None = None,
    nthreads: int = 1,
) -> RenderedFrame:
    """Raycast one frame of ``camera`` seeing ``meshes``; noise and holes come from ``rng``.

    ``rng`` is always advanced by the same amount for a given resolution (one normal and one
    uniform draw per pixel), whatever the scene shows, so later consumers of the same generator
    do not depend on the scene.
    """
    world_from_cam = matrix4(world_from_camera_optical, "world_from_camera_optical")
    if colours is not None and len(colours) != len(meshes):
        msg = f"got {len(colours)} colours for {len(meshes)} meshes"
        raise ValueError(msg)
    cam_from_world = invert(world_from_cam)
    scene = o3d.t.geometry.RaycastingScene()
    for index, (mesh, world_from_mesh) in enumerate(meshes):
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            msg = f"mesh {index} must be a trimesh.Trimesh with faces"
            raise ValueError(msg)
        cam_from_mesh = cam_from_world @ matrix4(world_from_mesh, f"pose of mesh {index}")
        vertices = np.asarray(mesh.vertices, dtype=np.float64) @ cam_from_mesh[:3, :3].T
        vertices += cam_from_mesh[:3, 3]
        scene.add_triangles(
            _tensor(vertices.astype(np.float32)),
            _tensor(np.asarray(mesh.faces, dtype=np.uint32)),
        )
    hit = scene.cast_rays(_ray_tensor(camera), nthreads=nthreads)
    z_m = hit["t_hit"].numpy()  # (H, W) float32; rays have unit z, so the hit distance is z
    geometry_ids = hit["geometry_ids"].numpy()
    normals = hit["primitive_normals"].numpy()  # (H, W, 3) float32

    noise = rng.standard_normal(z_m.shape, dtype=np.float32)
    dropped = rng.random(z_m.shape, dtype=np.float32) < camera.hole_rate

    hit_mask = np.isfinite(z_m)
    mesh_index = np.where(hit_mask, geometry_ids.astype(np.int32), np.int32(-1))
    cos_incidence = np.abs(np.einsum("hwk,hwk->hw", normals, _unit_rays(camera)))
    z_safe = np.where(hit_mask, z_m, np.float32(0.0))
    sigma_per_z2 = np.float32(camera.subpixel / (camera.fx * camera.baseline_m))
    z_noisy = z_safe + sigma_per_z2 * z_safe * z_safe * noise
    if camera.depth_unit_m > 0.0:  # the camera reports integer depth counts
        unit = np.float32(camera.depth_unit_m)
        z_noisy = np.round(z_noisy / unit) * unit
    max_z = camera.max_z_m if camera.clip_distance_m <= 0.0 else camera.clip_distance_m
    valid = (
        hit_mask
        & (z_noisy >= camera.min_z_m)
        & (z_noisy <= max_z)
        & (cos_incidence >= camera.min_incidence_cos)
        & ~dropped
    )
    points = pixel_rays(camera) * z_noisy[..., np.newaxis]
    points[~valid] = np.nan

    rgb: NDArray[np.uint8] | None = None
    if colours is not None:
        palette = np.zeros((len(meshes) + 1, 3), dtype=np.float64)  # last row: background
        for index, colour in enumerate(colours):
            palette[index] = colour
        shade = _AMBIENT + (1.0 - _AMBIENT) * np.clip(cos_incidence.astype(np.float64), 0.0, 1.0)
        shaded = palette[mesh_index] * shade[..., np.newaxis]
        rgb = np.clip(np.rint(shaded), 0, 255).astype(np.uint8)
    return RenderedFrame(points=points, rgb=rgb, mesh_index=mesh_index)


def render_depth_cloud(
    camera: CameraModel,
    world_from_camera_optical: FloatArray,
    meshes: Sequence[MeshPlacement],
    rng: np.random.Generator,
) -> NDArray[np.float32]:
    """Organized cloud (H, W, 3) float32 in the optical frame of ``camera``, NaN holes."""
    return render_frame(camera, world_from_camera_optical, meshes, rng).points


@lru_cache(maxsize=4)
def table_mesh(size_m: float = 1.2, thickness_m: float = 0.02) -> trimesh.Trimesh:
    """A square table slab whose top face is its z = 0 plane."""
    slab: trimesh.Trimesh = trimesh.creation.box(extents=(size_m, size_m, thickness_m))
    slab.apply_translation((0.0, 0.0, -thickness_m / 2.0))
    return slab


def grasp_scene_meshes(
    object_mesh: trimesh.Trimesh,
    base_from_object: FloatArray,
    *,
    table_z_m: float = 0.0,
    gripper: GripperGeometry | None = None,
    base_from_tcp: FloatArray | None = None,
    opening_m: float | None = None,
) -> tuple[list[MeshPlacement], list[Colour]]:
    """Meshes and colours of the cell seen by the cameras: object (index 0), table (1), gripper.

    The gripper (palm, then the two fingers) is included when ``gripper``, ``base_from_tcp``
    and ``opening_m`` are given, so in-hand views show the fingers as the lab's did.
    """
    table_pose = np.eye(4, dtype=np.float64)
    table_pose[2, 3] = table_z_m
    meshes: list[MeshPlacement] = [
        (object_mesh, matrix4(base_from_object, "base_from_object")),
        (table_mesh(), table_pose),
    ]
    colours: list[Colour] = [OBJECT_COLOUR, TABLE_COLOUR]
    if gripper is not None and base_from_tcp is not None and opening_m is not None:
        base_from_tcp = matrix4(base_from_tcp, "base_from_tcp")
        for mesh, tcp_from_mesh in gripper.meshes(opening_m):
            meshes.append((mesh, base_from_tcp @ tcp_from_mesh))
            colours.append(GRIPPER_COLOUR)
    return meshes, colours


__all__ = [
    "MeshPlacement",
    "RenderedFrame",
    "grasp_scene_meshes",
    "look_at",
    "pixel_rays",
    "render_depth_cloud",
    "render_frame",
    "table_mesh",
]
