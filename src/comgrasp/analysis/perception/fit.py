"""Scene perception: find which database object lies on the table, and where (pure).

Pipeline of the seed file 000_9de0d789c8269500.txt (chapter 4 opening, 4.0.1, 4.4.1): the
scene D455 cloud goes to ``link_base`` through TF, is cropped to the area of interest, the
table plane is removed (RANSAC), the rest is clustered by Euclidean distance and voxelized,
and each cluster is matched against the STL database in three stages: oriented-bounding-box
extents prune the candidates, ICP aligns the survivors, and SAC-IA-like global registration
on FPFH features (refined by ICP, coarse to fine) handles what ICP could not settle.

Determinism: every random draw (plane RANSAC, feature RANSAC, model sampling) comes from the
caller's ``numpy.random.Generator``; open3d is used only for its deterministic per-point
operations (DBSCAN, normals, FPFH), and the nearest-neighbour searches are scipy's
single-threaded KD-trees, so the same inputs and seed give the same detections bit for bit,
online and in replay.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError, cKDTree

from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.array_checks import matrix4, points3
from comgrasp.numerics import eigh_symmetric3, matvec
from comgrasp.transforms import invert

FloatArray = NDArray[np.float64]
Order = Literal["pruned", "literal"]

STATUS_FOUND = "found"
STATUS_NOT_FOUND = "not_found"
STATUS_AMBIGUOUS = "ambiguous"

STAGE_INPUT = "input"
STAGE_PLANE = "plane"
STAGE_CLUSTER = "cluster"
STAGE_OBB = "obb"
STAGE_ICP = "icp"
STAGE_FPFH = "fpfh_ransac+icp"

#: Rotations about the object's vertical axis tried as symmetries of a model (degrees).
_SYMMETRY_CANDIDATES_DEG = (90.0, 180.0, 270.0)

#: Pruned order: flips whose coarse ICP fitness trails the best by more are not refined.
_SCREEN_MARGIN = 0.15


# ---------------------------------------------------------------------------------------------
# Records


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """One database object: its mesh and what matching needs, precomputed once."""

    object_id: str
    mesh: trimesh.Trimesh  # object frame, metres, z = 0 on the table face
    points_m: FloatArray  # (N, 3) voxelized surface samples, object frame
    normals: FloatArray  # (N, 3) outward unit normals
    features: FloatArray  # (N, 33) FPFH
    extents_m: tuple[float, float, float]  # footprint length, width; height over the table
    object_from_box: FloatArray  # (4, 4) footprint rectangle frame (x major, z up, z = 0)
    symmetries: tuple[FloatArray, ...]  # object-frame rotations mapping the mesh onto itself
    geometry_key: str  # equal keys: identical geometry, indistinguishable by perception
    tree: cKDTree = field(repr=False)

    def __post_init__(self) -> None:
        if not self.object_id:
            msg = "object_id must not be empty"
            raise ValueError(msg)
        n = self.points_m.shape[0]
        if self.points_m.shape != (n, 3) or n < 10:
            msg = f"{self.object_id}: model needs (N >= 10, 3) points, got {self.points_m.shape}"
            raise ValueError(msg)
        if self.normals.shape != (n, 3) or self.features.shape[0] != n:
            msg = f"{self.object_id}: normals/features must match the {n} model points"
            raise ValueError(msg)

    @property
    def obb_extents_m(self) -> tuple[float, float, float]:
        """The extents sorted in decreasing order."""
        a, b, c = sorted(self.extents_m, reverse=True)
        return (a, b, c)


@dataclass(frozen=True)
class CandidateScore:
    """How one database object fared against one cluster."""

    object_id: str
    stage: str  # stage of the best pose found for this object ("obb" when pruned there)
    passed_obb: bool
    fitness: float
    rmse_m: float
    coverage: float
    accepted: bool  # passes every threshold
    reason: str
    visible_fraction: float = 0.0  # share of the camera-facing model that was in view

    @property
    def score(self) -> float:
        """Ranking key: share of the cluster explained times share of the view explained."""
        return self.fitness * self.coverage

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: every field, in declaration order (all plain values)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> CandidateScore:
        """Inverse of :meth:`to_dict`."""
        rmse = values["rmse_m"]
        return cls(
            object_id=str(values["object_id"]),
            stage=str(values["stage"]),
            passed_obb=bool(values["passed_obb"]),
            fitness=float(values["fitness"]),
            rmse_m=math.inf if rmse is None else float(rmse),
            coverage=float(values["coverage"]),
            accepted=bool(values["accepted"]),
            reason=str(values["reason"]),
            visible_fraction=float(values.get("visible_fraction", 0.0)),
        )


def _vec3(value: Any) -> tuple[float, float, float] | None:
    if value is None:
        return None
    x, y, z = (float(v) for v in value)
    return (x, y, z)


@dataclass(frozen=True, eq=False)
class Detection:
    """The outcome for one cluster (or for the whole scene when nothing could be clustered).

    ``status`` is ``found`` (``object_id`` and ``base_from_object`` set), ``ambiguous`` (the
    best guess is set, but another object fits within the margin) or ``not_found`` (both None).
    ``alternatives`` lists other poses of the same object that fit as well (symmetry); a
    pose is then only known up to them and ``reason`` says ``symmetric``.
    """

    status: str
    reason: str
    stage: str
    object_id: str | None = None
    base_from_object: FloatArray | None = None
    fitness: float = 0.0
    rmse_m: float = math.inf
    coverage: float = 0.0
    candidates: tuple[CandidateScore, ...] = ()
    alternatives: tuple[FloatArray, ...] = ()
    cluster_size: int = 0
    cluster_centroid_m: tuple[float, float, float] | None = None
    cluster_extents_m: tuple[float, float, float] | None = None
    visible_fraction: float = 0.0  # share of the object's camera-facing surface in view

    def __post_init__(self) -> None:
        if self.status not in (STATUS_FOUND, STATUS_NOT_FOUND, STATUS_AMBIGUOUS):
            msg = f"unknown detection status {self.status!r}"
            raise ValueError(msg)
        if self.status == STATUS_NOT_FOUND:
            if self.object_id is not None or self.base_from_object is not None:
                msg = "a not_found detection carries no object_id or pose"
                raise ValueError(msg)
        elif self.object_id is None or self.base_from_object is None:
            msg = f"a {self.status} detection needs an object_id and a pose"
            raise ValueError(msg)

    @property
    def found(self) -> bool:
        """True when the object's identity is decided."""
        return self.status == STATUS_FOUND

    @property
    def decision(self) -> tuple[str, str | None]:
        """What two runs must agree on: (status, object_id), the id only when found.

        An ambiguous detection's best guess is not a decision, so it is left out.
        """
        return (self.status, self.object_id if self.status == STATUS_FOUND else None)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (matrices as nested lists, row-major)."""
        return {
            "status": self.status,
            "reason": self.reason,
            "stage": self.stage,
            "object_id": self.object_id,
            "base_from_object": None
            if self.base_from_object is None
            else self.base_from_object.tolist(),
            "fitness": self.fitness,
            "rmse_m": None if math.isinf(self.rmse_m) else self.rmse_m,
            "coverage": self.coverage,
            "candidates": [c.to_dict() for c in self.candidates],
            "alternatives": [a.tolist() for a in self.alternatives],
            "cluster_size": self.cluster_size,
            "visible_fraction": self.visible_fraction,
            "cluster_centroid_m": None
            if self.cluster_centroid_m is None
            else list(self.cluster_centroid_m),
            "cluster_extents_m": None
            if self.cluster_extents_m is None
            else list(self.cluster_extents_m),
        }

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> Detection:
        """Inverse of :meth:`to_dict` (floats survive JSON exactly, so replays compare bits)."""
        pose = values.get("base_from_object")
        rmse = values.get("rmse_m")
        return cls(
            status=str(values["status"]),
            reason=str(values["reason"]),
            stage=str(values["stage"]),
            object_id=None if values.get("object_id") is None else str(values["object_id"]),
            base_from_object=None if pose is None else np.asarray(pose, dtype=np.float64),
            fitness=float(values.get("fitness", 0.0)),
            rmse_m=math.inf if rmse is None else float(rmse),
            coverage=float(values.get("coverage", 0.0)),
            candidates=tuple(CandidateScore.from_dict(c) for c in values.get("candidates", ())),
            alternatives=tuple(
                np.asarray(a, dtype=np.float64) for a in values.get("alternatives", ())
            ),
            cluster_size=int(values.get("cluster_size", 0)),
            visible_fraction=float(values.get("visible_fraction", 0.0)),
            cluster_centroid_m=_vec3(values.get("cluster_centroid_m")),
            cluster_extents_m=_vec3(values.get("cluster_extents_m")),
        )


# ---------------------------------------------------------------------------------------------
# Small geometry helpers (numpy)


def _rot_z(angle_rad: float) -> FloatArray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    m = np.eye(4, dtype=np.float64)
    m[:2, :2] = [[c, -s], [s, c]]
    return m


def _kabsch(src: FloatArray, dst: FloatArray) -> FloatArray:
    """4 x 4 rigid transform minimising sum |T src - dst|^2 (both (N, 3))."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    h = (src - cs).T @ (dst - cd)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d if d != 0.0 else 1.0]) @ u.T
    m = np.eye(4, dtype=np.float64)
    m[:3, :3] = r
    m[:3, 3] = cd - r @ cs
    return m


def _kabsch_batch(src: FloatArray, dst: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotations (B, 3, 3) and translations (B, 3) aligning src (B, K, 3) onto dst."""
    cs, cd = src.mean(axis=1), dst.mean(axis=1)
    h = np.einsum("bki,bkj->bij", src - cs[:, None, :], dst - cd[:, None, :])
    u, _, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, 1, 2)
    d = np.sign(np.linalg.det(v @ np.swapaxes(u, 1, 2)))
    d[d == 0.0] = 1.0
    fix = np.tile(np.eye(3), (src.shape[0], 1, 1))
    fix[:, 2, 2] = d
    r = v @ fix @ np.swapaxes(u, 1, 2)
    t = cd - np.einsum("bij,bj->bi", r, cs)
    return r, t


def _transform(m: FloatArray, points: FloatArray) -> FloatArray:
    return points @ m[:3, :3].T + m[:3, 3]


def _rotation_angle_deg(r: FloatArray) -> float:
    cos = (float(np.trace(r)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cos))))


def voxel_downsample(points_m: FloatArray, voxel_size_m: float) -> FloatArray:
    """Centroid of the points in each occupied voxel, voxels in lexicographic order.

    numpy rather than open3d's hash map, so the output order never depends on the build.
    """
    if points_m.shape[0] == 0:
        return points_m.reshape(0, 3)
    keys = np.floor(points_m / voxel_size_m).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((counts.shape[0], 3), dtype=np.float64)
    np.add.at(sums, inverse, points_m)
    out: FloatArray = sums / counts[:, None]
    return out


def _footprint_rectangle(
    xy: FloatArray, trim: float = 0.0
) -> tuple[FloatArray, FloatArray, float, float]:
    """Minimum-area rectangle of 2-D points: centre (2,), major axis (2,), length, width.

    With ``trim`` > 0 the extents along the rectangle's axes are the [trim, 1 - trim]
    quantiles of the points, so a few stray sensor points do not widen the box.
    """
    try:
        hull = xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):
        hull = xy
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2.0))
    if angles.size == 0:
        angles = np.zeros(1)
    best: tuple[float, FloatArray, FloatArray, float, float] | None = None
    for angle in angles:
        axis = np.array([math.cos(angle), math.sin(angle)])
        perp = np.array([-axis[1], axis[0]])
        u, v = hull @ axis, hull @ perp
        du, dv = float(u.max() - u.min()), float(v.max() - v.min())
        area = du * dv
        if best is None or area < best[0] - 1e-12:
            centre = axis * (u.max() + u.min()) / 2.0 + perp * (v.max() + v.min()) / 2.0
            best = (area, centre, axis, du, dv) if du >= dv else (area, centre, perp, dv, du)
    assert best is not None
    _, centre, major, length, width = best
    if trim > 0.0:
        minor = np.array([-major[1], major[0]])
        u_lo, u_hi = np.quantile(xy @ major, [trim, 1.0 - trim])
        v_lo, v_hi = np.quantile(xy @ minor, [trim, 1.0 - trim])
        length, width = float(u_hi - u_lo), float(v_hi - v_lo)
        centre = major * (u_lo + u_hi) / 2.0 + minor * (v_lo + v_hi) / 2.0
        if width > length:
            major, length, width = minor, width, length
    # Canonical sign, so the same points always give the same frame.
    if major[0] < -1e-12 or (abs(major[0]) <= 1e-12 and major[1] < 0.0):
        major = -major
    return centre, major, length, width


def _box_frame(centre_xy: FloatArray, major_xy: FloatArray) -> FloatArray:
    """4 x 4 frame in the plane's 2-D basis: x along the major axis, z up, origin on the plane."""
    m = np.eye(4, dtype=np.float64)
    m[:2, 0] = major_xy
    m[:2, 1] = [-major_xy[1], major_xy[0]]
    m[:2, 3] = centre_xy
    return m


# ---------------------------------------------------------------------------------------------
# Object database


def _estimate_normals(points_m: FloatArray, params: PerceptionParams) -> FloatArray:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_m))
    pcd.estimate_normals(
        o3d.geometry.KDTreeSearchParamHybrid(
            radius=params.normal_radius_m, max_nn=params.normal_max_nn
        )
    )
    return np.asarray(pcd.normals, dtype=np.float64).copy()


def _fpfh(points_m: FloatArray, normals: FloatArray, params: PerceptionParams) -> FloatArray:
    """FPFH descriptors (N, 33) of points with normals (open3d, per point, deterministic)."""
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_m))
    pcd.normals = o3d.utility.Vector3dVector(normals)
    compute: Any = o3d.pipelines.registration.compute_fpfh_feature  # stubs demand indices
    feature = compute(
        pcd,
        o3d.geometry.KDTreeSearchParamHybrid(
            radius=params.fpfh_radius_m, max_nn=params.fpfh_max_nn
        ),
    )
    return np.asarray(feature.data, dtype=np.float64).T.copy()


def _self_fit_rmse(mesh: trimesh.Trimesh, points_m: FloatArray, transform: FloatArray) -> float:
    """RMS distance from the moved model points to the mesh surface (0 for a true symmetry)."""
    vertices: Any = np.asarray(mesh.vertices, dtype=np.float32)
    triangles: Any = np.asarray(mesh.faces, dtype=np.uint32)
    moved: Any = _transform(transform, points_m).astype(np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    tensor: Any = o3d.core.Tensor  # the stubs demand dtype and device; numpy input sets both
    scene.add_triangles(tensor(vertices), tensor(triangles))
    dist = scene.compute_distance(tensor(moved), nthreads=1).numpy()
    return float(np.sqrt(np.mean(np.square(dist.astype(np.float64)))))


def build_object_model(
    object_id: str,
    mesh: trimesh.Trimesh,
    *,
    params: PerceptionParams,
    rng: np.random.Generator,
) -> ObjectModel:
    """Sample, voxelize and describe one STL mesh (object frame, z = 0 on the table face)."""
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        msg = f"{object_id}: mesh must be a trimesh.Trimesh with faces"
        raise ValueError(msg)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.all(np.isfinite(vertices)):
        msg = f"{object_id}: mesh has non-finite vertices"
        raise ValueError(msg)
    seed = int(rng.integers(0, 2**63 - 1))
    samples, face_index = trimesh.sample.sample_surface(mesh, params.model_samples, seed=seed)
    samples = np.asarray(samples, dtype=np.float64)
    points = voxel_downsample(samples, params.voxel_size_m)
    if points.shape[0] < 10:
        msg = f"{object_id}: mesh too small for voxel_size_m={params.voxel_size_m}"
        raise ValueError(msg)
    normals = _estimate_normals(points, params)
    # Orient outward: agree with the face normal of the nearest original sample.
    sample_tree = cKDTree(samples)
    _, nearest = sample_tree.query(points, workers=1)
    face_normals = np.asarray(mesh.face_normals, dtype=np.float64)[np.asarray(face_index)[nearest]]
    flip = np.sum(normals * face_normals, axis=1) < 0.0
    normals[flip] *= -1.0
    features = _fpfh(points, normals, params)
    centre, major, length, width = _footprint_rectangle(vertices[:, :2])
    height = float(vertices[:, 2].max() - max(0.0, float(vertices[:, 2].min())))
    object_from_box = _box_frame(centre, major)
    tree = cKDTree(points)
    symmetries: list[FloatArray] = []
    for angle_deg in _SYMMETRY_CANDIDATES_DEG:
        about_centre = object_from_box @ _rot_z(math.radians(angle_deg)) @ invert(object_from_box)
        if _self_fit_rmse(mesh, points, about_centre) <= params.symmetry_rmse_m:
            symmetries.append(about_centre)
    digest = hashlib.sha256()
    digest.update(np.round(vertices, 5).astype(np.float64).tobytes())
    digest.update(np.asarray(mesh.faces, dtype=np.int64).tobytes())
    return ObjectModel(
        object_id=object_id,
        mesh=mesh,
        points_m=points,
        normals=normals,
        features=features,
        extents_m=(length, width, height),
        object_from_box=object_from_box,
        symmetries=tuple(symmetries),
        geometry_key=digest.hexdigest()[:16],
        tree=tree,
    )


def build_object_database(
    meshes: Mapping[str, trimesh.Trimesh],
    *,
    params: PerceptionParams,
    rng: np.random.Generator,
) -> tuple[ObjectModel, ...]:
    """Models of every mesh, in sorted id order (so the database never depends on dict order)."""
    if not meshes:
        msg = "the object database needs at least one mesh"
        raise ValueError(msg)
    return tuple(
        build_object_model(object_id, meshes[object_id], params=params, rng=rng)
        for object_id in sorted(meshes)
    )


# ---------------------------------------------------------------------------------------------
# Scene stages


@dataclass(frozen=True)
class _Plane:
    normal: FloatArray  # (3,) unit, n_z > 0
    offset_m: float  # n . p + offset = signed height over the table
    inliers: int


def _fit_plane(
    points_m: FloatArray, params: PerceptionParams, rng: np.random.Generator
) -> _Plane | None:
    """RANSAC table plane (seed 4.3's settings), hypotheses from ``rng``, refit on inliers."""
    n_points = points_m.shape[0]
    if n_points < params.plane_min_points:
        return None
    score_count = min(n_points, 4000)
    score_idx = np.sort(rng.choice(n_points, size=score_count, replace=False))
    score_pts = points_m[score_idx]
    samples = rng.integers(0, n_points, size=(params.plane_iterations, params.plane_ransac_n))
    a = points_m[samples[:, 0]]
    b = points_m[samples[:, 1]]
    c = points_m[samples[:, 2]]
    normals = np.cross(b - a, c - a)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    normals[ok] /= norms[ok, None]
    cos_tilt = math.cos(math.radians(params.plane_max_tilt_deg))
    ok &= np.abs(normals[:, 2]) >= cos_tilt
    if not np.any(ok):
        return None
    hyp_n = normals[ok]
    hyp_d = -np.sum(hyp_n * a[ok], axis=1)
    counts = np.empty(hyp_n.shape[0], dtype=np.int64)
    chunk = 200
    for start in range(0, hyp_n.shape[0], chunk):
        dist = np.abs(score_pts @ hyp_n[start : start + chunk].T + hyp_d[start : start + chunk])
        counts[start : start + chunk] = np.sum(dist <= params.plane_distance_m, axis=0)
    best = int(np.argmax(counts))
    normal, offset = hyp_n[best], float(hyp_d[best])
    for _ in range(2):  # least-squares refit on the inliers of the whole cloud
        inliers = np.abs(points_m @ normal + offset) <= params.plane_distance_m
        if int(inliers.sum()) < params.plane_min_points:
            return None
        inlier_pts = points_m[inliers]
        centroid = inlier_pts.mean(axis=0)
        _, _, vt = np.linalg.svd(inlier_pts - centroid, full_matrices=False)
        normal = vt[2] if vt[2, 2] >= 0.0 else -vt[2]
        offset = -float(normal @ centroid)
    if normal[2] < cos_tilt:
        return None
    inliers = np.abs(points_m @ normal + offset) <= params.plane_distance_m
    return _Plane(normal=normal, offset_m=offset, inliers=int(inliers.sum()))


def _plane_basis(normal: FloatArray) -> FloatArray:
    """3 x 3 rows (e1, e2, n): e1 is link_base x projected on the plane."""
    e1 = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.array([0.0, 1.0, 0.0]) - normal[1] * normal
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    return np.stack([e1, e2, normal])


@dataclass(frozen=True, eq=False)
class _Cluster:
    raw_size: int
    points_m: FloatArray  # voxelized, link_base
    tree: cKDTree
    extents_m: tuple[float, float, float]
    base_from_box: FloatArray
    centroid_m: FloatArray


def _describe_cluster(raw_points: FloatArray, plane: _Plane, params: PerceptionParams) -> _Cluster:
    points = voxel_downsample(raw_points, params.voxel_size_m)
    tree = cKDTree(points)
    # Extents from the well-supported points only: isolated (mixed-pixel) points are dropped.
    neighbours = np.asarray(
        tree.query_ball_point(points, 2.0 * params.voxel_size_m, return_length=True)
    )
    core = points[neighbours >= 4] if int(np.sum(neighbours >= 4)) >= 10 else points
    basis = _plane_basis(plane.normal)
    local = core @ basis.T  # (e1, e2, n) coordinates; n coordinate = height - offset
    heights = core @ plane.normal + plane.offset_m
    centre, major, length, width = _footprint_rectangle(local[:, :2], trim=0.01)
    height = float(np.quantile(heights, 0.99))
    plane_from_box = _box_frame(centre, major)
    plane_from_box[2, 3] = -plane.offset_m  # origin on the table surface
    base_from_plane = np.eye(4, dtype=np.float64)
    base_from_plane[:3, :3] = basis.T
    return _Cluster(
        raw_size=int(raw_points.shape[0]),
        points_m=points,
        tree=tree,
        extents_m=(length, width, height),
        base_from_box=base_from_plane @ plane_from_box,
        centroid_m=points.mean(axis=0),
    )


def _obb_compatible(
    cluster: tuple[float, float, float], model: tuple[float, float, float], p: PerceptionParams
) -> tuple[bool, str]:
    """Stage 1: a partial view may be smaller than the model, never much larger."""
    names = ("length", "width", "height")
    for name, seen, known in zip(names, cluster, model, strict=True):
        if seen > known * (1.0 + p.obb_extent_tolerance) + p.obb_extent_slack_m:
            return False, f"{name} {seen * 1000:.0f} mm > model {known * 1000:.0f} mm"
        if seen < known * p.obb_min_fraction - p.obb_extent_slack_m:
            return False, f"{name} {seen * 1000:.0f} mm << model {known * 1000:.0f} mm"
    return True, "extents compatible"


# ---------------------------------------------------------------------------------------------
# Registration


@dataclass(frozen=True, eq=False)
class _Fit:
    object_from_base: FloatArray
    fitness: float
    rmse_m: float
    coverage: float
    upright: bool
    visible_fraction: float

    @property
    def score(self) -> float:
        return self.fitness * self.coverage


def _icp(
    source: FloatArray,
    model: ObjectModel,
    init: FloatArray,
    max_distance_m: float,
    params: PerceptionParams,
) -> FloatArray:
    """Point-to-point ICP of the cluster (link_base) onto the model; returns object_from_base."""
    transform = init.copy()
    previous: tuple[float, float] | None = None
    for _ in range(params.icp_iterations):
        moved = _transform(transform, source)
        step = _icp_step(moved, model, max_distance_m, previous, params)
        if step is None:
            break
        ok, idx, previous = step
        transform = _kabsch(moved[ok], model.points_m[idx[ok]]) @ transform
    return transform


def _icp_step(
    points: FloatArray,
    model: ObjectModel,
    max_distance_m: float,
    previous: tuple[float, float] | None,
    params: PerceptionParams,
) -> tuple[NDArray[np.bool_], NDArray[np.intp], tuple[float, float]] | None:
    """Correspondences of one ICP iteration: (matched mask, model indices, (fitness, rmse)),
    or None when too few points match or fitness and RMSE stopped changing."""
    dist, idx = model.tree.query(points, distance_upper_bound=max_distance_m, workers=1)
    ok = np.isfinite(dist)
    count = int(ok.sum())
    if count < 3:
        return None
    fitness = count / points.shape[0]
    rmse = float(np.sqrt(np.mean(np.square(dist[ok]))))
    if previous is not None and (
        abs(previous[0] - fitness) < params.icp_relative_tolerance
        and abs(previous[1] - rmse) < params.icp_relative_tolerance * max(rmse, 1e-12)
    ):
        return None
    return ok, idx, (fitness, rmse)


def _base_from_table(plane: _Plane) -> FloatArray:
    """Table frame: x is link_base x projected on the plane, z the normal, origin on the plane."""
    m = np.eye(4, dtype=np.float64)
    m[:3, :3] = _plane_basis(plane.normal).T
    m[:3, 3] = -plane.offset_m * plane.normal
    return m


def _rest_on_table(
    source: FloatArray,
    model: ObjectModel,
    object_from_base: FloatArray,
    plane: _Plane,
    params: PerceptionParams,
) -> FloatArray:
    """Snap a pose to the table (object z = normal, z = 0 on the plane), then refine x, y, yaw.

    Objects rest on their table face, so a thin or near-round object (a hex bar) is not left
    rolled or tilted by noise: the remaining fit is a 2-D Kabsch in the table plane.
    """
    base_from_table = _base_from_table(plane)
    table_from_object = invert(base_from_table) @ invert(object_from_base)
    yaw = math.atan2(table_from_object[1, 0], table_from_object[0, 0])
    pose = _rot_z(yaw)
    pose[:2, 3] = table_from_object[:2, 3]
    in_table = _transform(invert(base_from_table), source)
    previous: tuple[float, float] | None = None
    for _ in range(params.icp_iterations):
        in_object = _transform(invert(pose), in_table)
        step = _icp_step(in_object, model, params.icp_max_correspondence_m, previous, params)
        if step is None:
            break
        ok, idx, previous = step
        q = model.points_m[idx[ok], :2]
        target = in_table[ok, :2]
        cq, ct = q.mean(axis=0), target.mean(axis=0)
        h = (q - cq).T @ (target - ct)
        angle = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
        pose = _rot_z(angle)
        pose[:2, 3] = ct - pose[:2, :2] @ cq
    return invert(base_from_table @ pose)


#: Directions of the planar point-to-plane system weaker than this share of the strongest are
#: left where they are (a long side seen without its end face does not pin the length).
_SURFACE_MIN_EIGEN_SHARE = 1e-4


def _surface_scene(mesh: trimesh.Trimesh) -> Any:
    """Embree BVH of the mesh triangles (open3d), for closest-point queries."""
    tensor: Any = o3d.core.Tensor  # the stubs demand dtype and device; numpy input sets both
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        tensor(np.asarray(mesh.vertices, dtype=np.float32)),
        tensor(np.asarray(mesh.faces, dtype=np.uint32)),
    )
    return scene


def _refine_on_surface(
    source: FloatArray,
    model: ObjectModel,
    object_from_base: FloatArray,
    plane: _Plane,
    params: PerceptionParams,
) -> FloatArray:
    """Refine x, y and yaw (in the table plane) on the distance to the mesh surface.

    ICP on the voxelized model matches against a 4 mm lattice in the object frame; along a
    long object whose length only the one visible end face pins, that cost dips at every voxel
    step. The distance to the triangles (closest points from open3d's Embree BVH, one thread)
    has no lattice. Each step is a Gauss-Newton step on the inliers' distances (point to plane
    where the closest point is inside a face, point to edge beyond it), about their centroid; a
    direction the view does not constrain (eigenvalue under ``_SURFACE_MIN_EIGEN_SHARE`` of the
    largest) is left unchanged. At most ``surface_iterations`` steps, fewer once a step moves
    the object less than ``surface_tolerance_m``. The normal equations are summed by numpy's
    fixed-order pairwise sums and solved by the CPU-independent Jacobi solver, not LAPACK.
    """
    base_from_table = _base_from_table(plane)
    pose = invert(base_from_table) @ invert(object_from_base)  # table_from_object
    in_table = _transform(invert(base_from_table), source)
    scene = _surface_scene(model.mesh)
    face_normals = np.asarray(model.mesh.face_normals, dtype=np.float64)
    tensor: Any = o3d.core.Tensor
    for _ in range(params.surface_iterations):
        in_object = _transform(invert(pose), in_table)
        hit = scene.compute_closest_points(tensor(in_object.astype(np.float32)), nthreads=1)
        closest = hit["points"].numpy().astype(np.float64)
        faces = hit["primitive_ids"].numpy().astype(np.int64)
        offset = in_object - closest
        dist = np.sqrt(np.sum(np.square(offset), axis=1))
        ok = dist <= params.inlier_distance_m
        if int(ok.sum()) < 10:
            break
        # The distance's gradient: along the offset (beyond an edge it points at the edge, so
        # a face's rim pins the sliding along it), the face normal where the point is on it.
        apart = dist[ok] > 1e-6
        grad = np.where(
            apart[:, None],
            offset[ok] / np.where(apart, dist[ok], 1.0)[:, None],
            face_normals[faces[ok]],
        )
        c = _transform(pose, closest[ok])  # closest surface points, table frame
        n = grad @ pose[:3, :3].T
        r = np.sum(n * (in_table[ok] - c), axis=1)
        centre = np.array([np.mean(c[:, 0]), np.mean(c[:, 1])])
        arm = c[:, :2] - centre
        length = math.sqrt(float(np.mean(np.sum(np.square(arm), axis=1)))) or 1.0
        jac = np.stack([(arm[:, 0] * n[:, 1] - arm[:, 1] * n[:, 0]) / length, n[:, 0], n[:, 1]])
        a = np.array([[float(np.sum(jac[i] * jac[j])) for j in range(3)] for i in range(3)])
        b = np.array([float(np.sum(jac[i] * r)) for i in range(3)])
        values, vectors = eigh_symmetric3(a)
        if not (np.all(np.isfinite(values)) and values[2] > 0.0):
            break
        keep = values > _SURFACE_MIN_EIGEN_SHARE * values[2]
        coeffs = np.where(keep, matvec(vectors.T, b) / np.where(keep, values, 1.0), 0.0)
        step = matvec(vectors, coeffs)
        angle = float(step[0]) / length
        move = _rot_z(angle)
        move[:2, 3] = centre + step[1:] - move[:2, :2] @ centre
        pose = move @ pose
        if math.hypot(float(step[1]), float(step[2])) + abs(float(step[0])) < (
            params.surface_tolerance_m
        ):
            break
    return invert(base_from_table @ pose)


@dataclass(frozen=True, eq=False)
class _View:
    """What the camera saw, indexed by ray: for visibility tests of a posed model."""

    camera_in_base: FloatArray  # (3,)
    camera_from_base: FloatArray  # (4, 4)
    tree: cKDTree  # over (x / z, y / z) of every finite scene point
    depth_m: FloatArray  # (N,) z of those points
    radius: float  # ray neighbourhood: 1.5 x the median spacing of neighbouring rays


def _make_view(points_in_camera: FloatArray, base_from_camera: FloatArray) -> _View:
    front = points_in_camera[points_in_camera[:, 2] > 1e-6]
    if front.shape[0] < 2:
        front = np.array([[0.0, 0.0, 1.0], [1e-3, 0.0, 1.0]])
    rays = front[:, :2] / front[:, 2:3]
    tree = cKDTree(rays)
    probe = rays[:: max(1, rays.shape[0] // 2000)]
    spacing, _ = tree.query(probe, k=2, workers=1)
    pitch = float(np.median(spacing[:, 1]))
    return _View(
        camera_in_base=base_from_camera[:3, 3].copy(),
        camera_from_base=invert(base_from_camera),
        tree=tree,
        depth_m=front[:, 2].copy(),
        radius=1.5 * max(pitch, 1e-9),
    )


def _coverage(
    candidates_in_base: FloatArray, view: _View, params: PerceptionParams
) -> tuple[float, float]:
    """Share of the model's camera-facing points that the scene confirms, occlusion aware.

    Along each model point's ray the scene is either at the same depth (seen), in front of it
    (occluded: no evidence, not counted), behind it (the camera sees through where the model
    claims a surface: counted against), or missing (a hole: not counted). When less than 30 %
    of the points can be judged, the share is taken over all of them. Also returns the share
    of points that could be judged at all (how much of the model was in view).
    """
    n = candidates_in_base.shape[0]
    if n == 0:
        return 0.0, 0.0
    in_cam = _transform(view.camera_from_base, candidates_in_base)
    z = in_cam[:, 2]
    front = z > 1e-6
    rays = in_cam[front, :2] / z[front, None]
    dist, idx = view.tree.query(rays, distance_upper_bound=view.radius, workers=1)
    hit = np.isfinite(dist)
    scene_z = view.depth_m[idx[hit]]
    model_z = z[front][hit]
    tol = params.visibility_tolerance_m
    seen = int(np.sum(np.abs(scene_z - model_z) <= tol))
    through = int(np.sum(scene_z > model_z + tol))
    judged = seen + through
    if judged < 0.3 * n:
        return seen / n, judged / n
    return seen / judged, judged / n


def _evaluate(
    object_from_base: FloatArray,
    cluster: _Cluster,
    model: ObjectModel,
    plane: _Plane,
    view: _View,
    params: PerceptionParams,
) -> _Fit:
    """Fitness and RMSE (cluster -> model), coverage (model -> what the camera saw), upright."""
    moved = _transform(object_from_base, cluster.points_m)
    dist, _ = model.tree.query(moved, distance_upper_bound=params.inlier_distance_m, workers=1)
    ok = np.isfinite(dist)
    fitness = float(ok.mean())
    rmse = float(np.sqrt(np.mean(np.square(dist[ok])))) if np.any(ok) else math.inf
    base_from_object = invert(object_from_base)
    model_pts = _transform(base_from_object, model.points_m)
    model_normals = model.normals @ base_from_object[:3, :3].T
    facing = np.sum(model_normals * (view.camera_in_base - model_pts), axis=1) > 0.0
    above = model_pts @ plane.normal + plane.offset_m > params.height_above_plane_m
    coverage, visible_fraction = _coverage(model_pts[facing & above], view, params)
    z_axis = base_from_object[:3, 2]
    upright = float(z_axis @ plane.normal) >= math.cos(math.radians(params.upright_tolerance_deg))
    return _Fit(object_from_base, fitness, rmse, coverage, upright, visible_fraction)


def _accepts(fit: _Fit, params: PerceptionParams) -> tuple[bool, str]:
    if not fit.upright:
        return False, f"pose tilted more than {params.upright_tolerance_deg:g} deg from upright"
    if fit.fitness < params.min_fitness:
        return False, f"fitness {fit.fitness:.3f} < {params.min_fitness:g}"
    if fit.rmse_m > params.max_rmse_m:
        return False, f"rmse {fit.rmse_m * 1000:.2f} mm > {params.max_rmse_m * 1000:.2f} mm"
    if fit.coverage < params.min_coverage:
        return False, f"coverage {fit.coverage:.3f} < {params.min_coverage:g}"
    return True, "accepted"


def _better(a: _Fit, b: _Fit | None, params: PerceptionParams) -> bool:
    """Acceptable fits first, then higher score, then lower RMSE; ties keep the earlier one."""
    if b is None:
        return True
    ka, kb = _accepts(a, params)[0], _accepts(b, params)[0]
    if ka != kb:
        return ka
    if a.score != b.score:
        return a.score > b.score
    return a.rmse_m < b.rmse_m


def _icp_stage(
    cluster: _Cluster,
    model: ObjectModel,
    plane: _Plane,
    view: _View,
    params: PerceptionParams,
    *,
    screen: bool,
) -> list[_Fit]:
    """Stage 2: ICP from the OBB frames aligned, under each flip of the footprint axes.

    With ``screen`` (the pruned order) the coarse pass runs on every third cluster point and
    only the flips whose coarse fitness is near the best one are refined at full resolution.
    """
    flips = [0.0, 180.0]
    for ext in (cluster.extents_m, model.extents_m):
        if ext[1] >= 0.8 * ext[0]:  # near-square footprint: the major axis is unreliable
            flips = [0.0, 90.0, 180.0, 270.0]
    box_from_object = invert(model.object_from_box)
    coarse_source = cluster.points_m[::3] if screen else cluster.points_m
    coarse_fits: list[tuple[FloatArray, float]] = []
    for angle in flips:
        base_from_object = cluster.base_from_box @ _rot_z(math.radians(angle)) @ box_from_object
        init = invert(base_from_object)
        coarse = _icp(coarse_source, model, init, 3.0 * params.icp_max_correspondence_m, params)
        dist, _ = model.tree.query(
            _transform(coarse, coarse_source),
            distance_upper_bound=params.inlier_distance_m,
            workers=1,
        )
        coarse_fits.append((coarse, float(np.isfinite(dist).mean())))
    best_coarse = max(f for _, f in coarse_fits)
    fits = []
    for coarse, coarse_fitness in coarse_fits:
        if screen and coarse_fitness < best_coarse - _SCREEN_MARGIN:
            continue
        fine = _icp(cluster.points_m, model, coarse, params.icp_max_correspondence_m, params)
        if params.rest_on_table:
            fine = _rest_on_table(cluster.points_m, model, fine, plane, params)
        fits.append(_evaluate(fine, cluster, model, plane, view, params))
    return fits


def _ransac_stage(
    cluster: _Cluster,
    cluster_features: FloatArray,
    model: ObjectModel,
    plane: _Plane,
    view: _View,
    params: PerceptionParams,
    rng: np.random.Generator,
) -> _Fit | None:
    """Stage 3: RANSAC on FPFH correspondences (SAC-IA-like), refined with ICP."""
    feature_tree = cKDTree(model.features)
    _, match = feature_tree.query(cluster_features, workers=1)
    src = cluster.points_m
    dst = model.points_m[match]
    m = src.shape[0]
    if m < 3:
        return None
    cos_up = math.cos(math.radians(params.upright_tolerance_deg))
    best_count, best_r, best_t = -1, np.eye(3), np.zeros(3)
    needed = params.ransac_max_iterations
    done = 0
    sim = params.ransac_edge_similarity
    while done < min(needed, params.ransac_max_iterations):
        batch = min(params.ransac_batch, params.ransac_max_iterations - done)
        idx = rng.integers(0, m, size=(batch, 3))
        done += batch
        p, q = src[idx], dst[idx]
        keep = np.ones(batch, dtype=bool)
        for i, j in ((0, 1), (1, 2), (0, 2)):
            lp = np.linalg.norm(p[:, i] - p[:, j], axis=1)
            lq = np.linalg.norm(q[:, i] - q[:, j], axis=1)
            keep &= (np.minimum(lp, lq) >= sim * np.maximum(lp, lq)) & (lp > 1e-6)
        if not np.any(keep):
            continue
        r, t = _kabsch_batch(p[keep], q[keep])
        # object_from_base rotation: the object's z in link_base is the third row.
        upright = r[:, 2, :] @ plane.normal >= cos_up
        if not np.any(upright):
            continue
        r, t = r[upright], t[upright]
        moved = np.einsum("bij,mj->bmi", r, src) + t[:, None, :]
        dist = np.linalg.norm(moved - dst[None, :, :], axis=2)
        counts = np.sum(dist <= params.ransac_correspondence_m, axis=1)
        k = int(np.argmax(counts))
        if int(counts[k]) > best_count:
            best_count, best_r, best_t = int(counts[k]), r[k], t[k]
            w = best_count / m
            if w >= 1.0:
                needed = done
            elif w > 0.0:
                needed = math.ceil(math.log(1.0 - params.ransac_confidence) / math.log(1.0 - w**3))
    if best_count < 3:
        return None
    init = np.eye(4, dtype=np.float64)
    init[:3, :3], init[:3, 3] = best_r, best_t
    coarse = _icp(src, model, init, 3.0 * params.icp_max_correspondence_m, params)
    fine = _icp(src, model, coarse, params.icp_max_correspondence_m, params)
    if params.rest_on_table:
        fine = _rest_on_table(src, model, fine, plane, params)
    return _evaluate(fine, cluster, model, plane, view, params)


# ---------------------------------------------------------------------------------------------
# Decision


def _distinct(a: FloatArray, b: FloatArray, params: PerceptionParams) -> bool:
    rel = a[:3, :3].T @ b[:3, :3]
    return (
        _rotation_angle_deg(rel) > params.alternative_rotation_deg
        or float(np.linalg.norm(a[:3, 3] - b[:3, 3])) > 2.0 * params.inlier_distance_m
    )


def _match_cluster(
    cluster: _Cluster,
    plane: _Plane,
    database: Sequence[ObjectModel],
    view: _View,
    params: PerceptionParams,
    rng: np.random.Generator,
    order: Order,
) -> Detection:
    scores: list[CandidateScore] = []
    best_fit: dict[str, tuple[_Fit, str]] = {}
    icp_fits: dict[str, list[_Fit]] = {}
    survivors = []
    for model in database:
        ok, why = _obb_compatible(cluster.extents_m, model.extents_m, params)
        if ok or order == "literal":
            survivors.append((model, ok, why))
        else:
            scores.append(
                CandidateScore(model.object_id, STAGE_OBB, False, 0.0, math.inf, 0.0, False, why)
            )
    for model, _, _ in survivors:
        fits = _icp_stage(cluster, model, plane, view, params, screen=order == "pruned")
        icp_fits[model.object_id] = fits
        best_icp: _Fit | None = None
        for fit in fits:
            if _better(fit, best_icp, params):
                best_icp = fit
        assert best_icp is not None
        best_fit[model.object_id] = (best_icp, STAGE_ICP)
    run_ransac = order == "literal" or not any(
        _accepts(fit, params)[0] for fit, _ in best_fit.values()
    )
    if run_ransac and survivors:
        normals = _estimate_normals(cluster.points_m, params)
        flip = np.sum(normals * (view.camera_in_base - cluster.points_m), axis=1) < 0.0
        normals[flip] *= -1.0
        features = _fpfh(cluster.points_m, normals, params)
        for model, _, _ in survivors:
            global_fit = _ransac_stage(cluster, features, model, plane, view, params, rng)
            if global_fit is not None and _better(global_fit, best_fit[model.object_id][0], params):
                best_fit[model.object_id] = (global_fit, STAGE_FPFH)
    for model, passed_obb, why_obb in survivors:
        fit, stage = best_fit[model.object_id]
        accepted, why = _accepts(fit, params)
        if not passed_obb:
            why = f"{why}; obb: {why_obb}"
        scores.append(
            CandidateScore(
                model.object_id,
                stage,
                passed_obb,
                fit.fitness,
                fit.rmse_m,
                fit.coverage,
                accepted,
                why,
                fit.visible_fraction,
            )
        )
    scores.sort(key=lambda s: [m.object_id for m in database].index(s.object_id))
    common = {
        "candidates": tuple(scores),
        "cluster_size": cluster.raw_size,
        "cluster_centroid_m": (
            float(cluster.centroid_m[0]),
            float(cluster.centroid_m[1]),
            float(cluster.centroid_m[2]),
        ),
        "cluster_extents_m": cluster.extents_m,
    }
    accepted_scores = [s for s in scores if s.accepted]
    if not accepted_scores:
        if not survivors:
            return Detection(
                status=STATUS_NOT_FOUND,
                reason="no database object has compatible OBB extents "
                f"(cluster {tuple(round(e * 1000) for e in cluster.extents_m)} mm)",
                stage=STAGE_OBB,
                **common,  # type: ignore[arg-type]
            )
        tried = [s for s in scores if s.stage != STAGE_OBB] or scores
        closest = max(tried, key=lambda s: s.score)
        return Detection(
            status=STATUS_NOT_FOUND,
            reason=f"no registration passed; best {closest.object_id}: {closest.reason}",
            stage=closest.stage,
            **common,  # type: ignore[arg-type]
        )
    # Rank accepted objects by score; ties keep database order (stable sort).
    ranked = sorted(accepted_scores, key=lambda s: -s.score)
    winner = ranked[0]
    model_by_id = {m.object_id: m for m in database}
    fit, stage = best_fit[winner.object_id]
    model = model_by_id[winner.object_id]
    ranked_fit = fit  # the pose the candidates were ranked on
    if params.surface_iterations > 0:
        surface = _refine_on_surface(cluster.points_m, model, fit.object_from_base, plane, params)
        refined = _evaluate(surface, cluster, model, plane, view, params)
        if _accepts(refined, params)[0]:
            fit = refined
    base_from_object = invert(fit.object_from_base)
    rivals = [s for s in ranked[1:] if s.score >= winner.score - params.ambiguity_margin]
    alternatives: list[FloatArray] = [base_from_object @ s for s in model.symmetries]
    near = []
    for other in icp_fits.get(winner.object_id, []):
        other_pose = invert(other.object_from_base)
        if (
            _accepts(other, params)[0]
            and other.score >= ranked_fit.score - params.ambiguity_margin
            and all(_distinct(other_pose, p, params) for p in [base_from_object, *alternatives])
        ):
            near.append(other_pose)
    alternatives.extend(near)
    notes = []
    if model.symmetries:
        angles = ", ".join(f"{_rotation_angle_deg(s[:3, :3]):.0f}" for s in model.symmetries)
        notes.append(f"symmetric: the model maps onto itself under {angles} deg about z")
    if near:
        notes.append(f"symmetric (near): {len(near)} other pose(s) fit within the margin")
    if rivals:
        same = [
            r.object_id
            for r in rivals
            if model_by_id[r.object_id].geometry_key == model.geometry_key
        ]
        names = ", ".join(f"{r.object_id} ({r.score:.3f})" for r in rivals)
        reason = (
            f"{winner.object_id} ({winner.score:.3f}) and {names} fit within the margin "
            f"{params.ambiguity_margin:g}"
        )
        if same:
            reason += f"; identical geometry: {', '.join(same)}"
        status = STATUS_AMBIGUOUS
    elif fit.visible_fraction < params.min_visible_fraction:
        reason = (
            f"{winner.object_id} fits, but only {100.0 * fit.visible_fraction:.0f} % of its "
            "camera-facing surface was in view (occluded or out of the image)"
        )
        status = STATUS_AMBIGUOUS
    else:
        reason = f"{winner.object_id} matched by {stage}"
        status = STATUS_FOUND
    if notes:
        reason = "; ".join([reason, *notes])
    return Detection(
        status=status,
        reason=reason,
        stage=stage,
        object_id=winner.object_id,
        base_from_object=base_from_object,
        fitness=fit.fitness,
        rmse_m=fit.rmse_m,
        coverage=fit.coverage,
        visible_fraction=fit.visible_fraction,
        alternatives=tuple(alternatives),
        **common,  # type: ignore[arg-type]
    )


# ---------------------------------------------------------------------------------------------
# Entry point


def _not_found(stage: str, reason: str) -> list[Detection]:
    return [Detection(status=STATUS_NOT_FOUND, reason=reason, stage=stage)]


def detect_objects(
    scene_points_in_camera: NDArray[np.floating[Any]],
    *,
    base_from_camera: FloatArray,
    database: Sequence[ObjectModel],
    params: PerceptionParams,
    rng: np.random.Generator,
    order: Order = "pruned",
) -> list[Detection]:
    """Detections of database objects in one scene cloud, one per object-sized cluster.

    ``scene_points_in_camera`` is (N, 3) or organized (H, W, 3) in the camera optical frame,
    NaN holes allowed. Bad scenes (empty, all NaN, no table plane, no clusters) give a single
    ``not_found`` detection with the reason, never an exception. ``order="pruned"`` prunes by
    OBB extents and runs the feature stage only when ICP settles nothing; ``"literal"`` runs
    all three stages on every database object (the seed's order, the benchmark's baseline).
    """
    points = points3(scene_points_in_camera, "scene points")
    base_from_cam = matrix4(base_from_camera, "base_from_camera")
    if order not in ("pruned", "literal"):
        msg = f"order must be 'pruned' or 'literal', got {order!r}"
        raise ValueError(msg)
    if not database:
        msg = "the object database is empty"
        raise ValueError(msg)
    flat = points.reshape(-1, 3).astype(np.float64)
    if flat.shape[0] == 0:
        return _not_found(STAGE_INPUT, "empty scene cloud")
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    if flat.shape[0] == 0:
        return _not_found(STAGE_INPUT, "scene cloud has no finite points")
    in_base = _transform(base_from_cam, flat)
    lo, hi = np.asarray(params.roi_min_m), np.asarray(params.roi_max_m)
    in_base = in_base[np.all((in_base >= lo) & (in_base <= hi), axis=1)]
    if in_base.shape[0] == 0:
        return _not_found(STAGE_INPUT, "no scene point inside the area of interest")
    plane = _fit_plane(in_base, params, rng)
    if plane is None:
        return _not_found(
            STAGE_PLANE,
            f"no table plane: fewer than {params.plane_min_points} points on a plane within "
            f"{params.plane_max_tilt_deg:g} deg of horizontal",
        )
    heights = in_base @ plane.normal + plane.offset_m
    above = in_base[heights > params.height_above_plane_m]
    if above.shape[0] < params.cluster_min_size:
        return _not_found(STAGE_CLUSTER, "nothing stands on the table (only the plane is seen)")
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(above))
    labels = np.asarray(
        pcd.cluster_dbscan(params.cluster_eps_m, params.cluster_min_points, False), dtype=np.int64
    )
    clusters = []
    for label in range(int(labels.max()) + 1 if labels.size else 0):
        member = above[labels == label]
        if member.shape[0] >= params.cluster_min_size:
            clusters.append(member)
    if not clusters:
        return _not_found(
            STAGE_CLUSTER,
            f"no cluster of at least {params.cluster_min_size} points above the table",
        )
    # Largest first; equal sizes by centroid, so the order never depends on DBSCAN labels.
    clusters.sort(key=lambda c: (-c.shape[0], *np.round(c.mean(axis=0), 6).tolist()))
    view = _make_view(flat, base_from_cam)
    detections = []
    for raw in clusters:
        cluster = _describe_cluster(raw, plane, params)
        detections.append(_match_cluster(cluster, plane, database, view, params, rng, order))
    return detections


def pose_error(
    base_from_object_estimated: FloatArray,
    base_from_object_true: FloatArray,
    symmetries: Sequence[FloatArray] = (),
) -> tuple[float, float]:
    """Translation (m) and rotation (deg) error of a pose, the least over the symmetries."""
    est = np.asarray(base_from_object_estimated, dtype=np.float64)
    true = np.asarray(base_from_object_true, dtype=np.float64)
    best: tuple[float, float] | None = None
    for sym in [np.eye(4), *symmetries]:
        candidate = est @ sym
        dt = float(np.linalg.norm(candidate[:3, 3] - true[:3, 3]))
        dr = _rotation_angle_deg(candidate[:3, :3].T @ true[:3, :3])
        if best is None or (dr, dt) < (best[1], best[0]):
            best = (dt, dr)
    assert best is not None
    return best
