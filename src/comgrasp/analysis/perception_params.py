"""Every parameter of the scene perception pipeline, in one frozen, validated dataclass.

The seed file 000_9de0d789c8269500.txt (chapter 4 opening, 4.4.1) fixes the order of the
pipeline (base frame, area of interest, RANSAC table plane, Euclidean clustering,
voxelization, OBB pruning, ICP, SAC-IA with FPFH) but gives no numbers for it; the only
related constants it gives are those of the in-hand table plane of section 4.3 (RANSAC, 1000
iterations, 3 mm threshold), reused here for the scene plane. Every other value is ours, chosen
for the twin's D455 (424 x 240, 0.6-0.9 m from the table) and documented in docs/perception.md.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Final

import numpy as np

from comgrasp.assignments import split_assignments

Vec3 = tuple[float, float, float]

#: Random-stream constants (see docs/architecture.md, "Random numbers").
STREAM_PERCEPTION: Final = 47
STREAM_PERCEPTION_DATABASE: Final = 48


def perception_rng(seed: int, episode: int) -> np.random.Generator:
    """Generator of one episode's detection, rebuilt identically by the online twin and replay."""
    return np.random.default_rng([int(seed), STREAM_PERCEPTION, int(episode), 0])


def database_rng(seed: int) -> np.random.Generator:
    """Generator of the object database's model sampling (one per session)."""
    return np.random.default_rng([int(seed), STREAM_PERCEPTION_DATABASE])


@dataclass(frozen=True)
class PerceptionParams:
    """Parameters of :func:`comgrasp.analysis.perception.fit.detect_objects` (metres, degrees)."""

    # Area of interest, axis-aligned in link_base (the twin's table in front of the arm).
    roi_min_m: Vec3 = (0.10, -0.50, -0.05)
    roi_max_m: Vec3 = (0.90, 0.50, 0.40)
    # Table plane: seed section 4.3's RANSAC settings (1000 iterations, 3 mm).
    plane_distance_m: float = 0.003
    plane_ransac_n: int = 3
    plane_iterations: int = 1000
    plane_min_points: int = 300
    plane_max_tilt_deg: float = 20.0  # the table normal must be within this of link_base +z
    height_above_plane_m: float = 0.006  # points lower than this over the table are table noise
    # Euclidean clustering (DBSCAN with min_points as the density floor).
    cluster_eps_m: float = 0.02
    cluster_min_points: int = 10
    cluster_min_size: int = 60  # smaller clusters are noise, not objects
    # Voxelization of clusters and models.
    voxel_size_m: float = 0.004
    model_samples: int = 6000  # surface samples of each STL before voxelization
    # Stage 1: OBB extents (length, width in the table plane; height over the table).
    obb_extent_tolerance: float = 0.25  # relative excess allowed over the model's extent
    obb_extent_slack_m: float = 0.008  # absolute excess allowed (noise, voxel)
    obb_min_fraction: float = 0.3  # a partial view still shows this share of each extent
    # Stage 2: ICP (point-to-point, scene cluster onto the model).
    icp_max_correspondence_m: float = 0.012
    icp_iterations: int = 40
    icp_relative_tolerance: float = 1e-6
    # Stage 3: FPFH features + RANSAC on feature correspondences (SAC-IA-like), then ICP.
    normal_radius_m: float = 0.010
    normal_max_nn: int = 30
    fpfh_radius_m: float = 0.025
    fpfh_max_nn: int = 100
    ransac_max_iterations: int = 4000
    ransac_batch: int = 500
    ransac_confidence: float = 0.999
    ransac_correspondence_m: float = 0.008
    ransac_edge_similarity: float = 0.9
    # Scoring and decision.
    inlier_distance_m: float = 0.006  # a scene point fits the model within this distance
    min_fitness: float = 0.85  # share of cluster points within inlier_distance_m of the model
    max_rmse_m: float = 0.0045  # RMS distance of those inliers
    min_coverage: float = 0.75  # share of the model's camera-facing points the cluster explains
    min_visible_fraction: float = 0.5  # less of the object in view: identity not certain
    visibility_tolerance_m: float = 0.01  # depth band in which the scene confirms a model point
    ambiguity_margin: float = 0.03  # score gap under which two objects are ambiguous
    upright_tolerance_deg: float = 20.0  # the object's z must stay this close to the table normal
    rest_on_table: bool = True  # final pose: z on the table normal, table face on the plane
    symmetry_rmse_m: float = 0.0015  # a model maps onto itself under a rotation within this
    # The selected fit, refined against the mesh surface (not the voxel lattice); 0: off (the
    # default: it fixes the long catalogue shapes but moves some built-ins, docs/perception.md).
    surface_iterations: int = 0  # point-to-plane steps on the mesh's closest points, at most
    surface_tolerance_m: float = 1e-6  # converged when a step moves the object less than this
    alternative_rotation_deg: float = 10.0  # poses further apart than this are distinct

    def __post_init__(self) -> None:
        for name in ("roi_min_m", "roi_max_m"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(float(v)) for v in value):
                msg = f"{name} must be 3 finite numbers, got {value!r}"
                raise ValueError(msg)
            object.__setattr__(self, name, tuple(float(v) for v in value))
        if not all(lo < hi for lo, hi in zip(self.roi_min_m, self.roi_max_m, strict=True)):
            msg = f"roi_min_m {self.roi_min_m} must be below roi_max_m {self.roi_max_m}"
            raise ValueError(msg)
        positive = (
            "plane_distance_m",
            "cluster_eps_m",
            "voxel_size_m",
            "obb_extent_slack_m",
            "icp_max_correspondence_m",
            "normal_radius_m",
            "fpfh_radius_m",
            "ransac_correspondence_m",
            "inlier_distance_m",
            "visibility_tolerance_m",
            "max_rmse_m",
            "symmetry_rmse_m",
            "icp_relative_tolerance",
            "surface_tolerance_m",
        )
        for name in positive:
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value > 0.0):
                msg = f"{name} must be positive and finite, got {value}"
                raise ValueError(msg)
        non_negative = ("height_above_plane_m", "obb_extent_tolerance", "ambiguity_margin")
        for name in non_negative:
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0.0):
                msg = f"{name} must be >= 0 and finite, got {value}"
                raise ValueError(msg)
        minimum_ints = {
            "plane_ransac_n": 3,
            "plane_iterations": 1,
            "plane_min_points": 3,
            "cluster_min_points": 1,
            "cluster_min_size": 3,
            "model_samples": 100,
            "icp_iterations": 1,
            "normal_max_nn": 3,
            "fpfh_max_nn": 3,
            "ransac_max_iterations": 1,
            "ransac_batch": 1,
            "surface_iterations": 0,
        }
        for name, low in minimum_ints.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                msg = f"{name} must be an integer >= {low}, got {value!r}"
                raise ValueError(msg)
        for name in ("obb_min_fraction", "min_fitness", "min_coverage", "min_visible_fraction"):
            value = float(getattr(self, name))
            if not (0.0 <= value <= 1.0):
                msg = f"{name} must lie in [0, 1], got {value}"
                raise ValueError(msg)
        if not (0.0 < self.ransac_confidence < 1.0):
            msg = f"ransac_confidence must lie in (0, 1), got {self.ransac_confidence}"
            raise ValueError(msg)
        if not (0.0 < self.ransac_edge_similarity < 1.0):
            msg = f"ransac_edge_similarity must lie in (0, 1), got {self.ransac_edge_similarity}"
            raise ValueError(msg)
        if not isinstance(self.rest_on_table, bool):
            msg = f"rest_on_table must be a bool, got {self.rest_on_table!r}"
            raise ValueError(msg)
        for name in ("plane_max_tilt_deg", "upright_tolerance_deg", "alternative_rotation_deg"):
            value = float(getattr(self, name))
            if not (0.0 < value <= 180.0):
                msg = f"{name} must lie in (0, 180], got {value}"
                raise ValueError(msg)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dict (what the session config stores): every field, except a field
        added later that holds its ``ADDED_LATER`` value, so sessions keep their bytes."""
        out = {k: v for k, v in asdict(self).items() if ADDED_LATER.get(k, _UNSET) != v}
        out["roi_min_m"] = list(self.roi_min_m)
        out["roi_max_m"] = list(self.roi_max_m)
        return out

    def with_values(self, **values: Any) -> PerceptionParams:
        """A copy with some fields replaced; unknown names raise ValueError."""
        unknown = sorted(set(values) - set(field_names()))
        if unknown:
            msg = f"unknown perception parameter(s) {unknown}; known: {list(field_names())}"
            raise ValueError(msg)
        coerced = {name: _coerce(name, value) for name, value in values.items()}
        return replace(self, **coerced)

    @classmethod
    def from_dict(cls, values: dict[str, Any] | None) -> PerceptionParams:
        """Build from a config mapping (e.g. ``config["perception"]``); unknown keys raise.

        A field missing from it takes its default; ``ADDED_LATER`` defaults reproduce what
        sessions recorded before the field existed did.
        """
        return cls().with_values(**dict(values or {}))

    def replace_from_strings(self, assignments: list[str] | tuple[str, ...]) -> PerceptionParams:
        """A copy with ``NAME=VALUE`` assignments applied (the CLI's ``--perception``)."""
        raw = split_assignments(assignments, known=field_names(), what="perception")
        return self.with_values(**{name: _parse(name, text) for name, text in raw.items()})


#: Fields added after sessions were recorded, with the value that reproduces those sessions.
ADDED_LATER: Final[dict[str, Any]] = {"surface_iterations": 0, "surface_tolerance_m": 1e-6}
_UNSET: Final = object()


def field_names() -> tuple[str, ...]:
    """Names of the perception parameters, in declaration order."""
    return tuple(f.name for f in fields(PerceptionParams))


_INT_FIELDS = frozenset(f.name for f in fields(PerceptionParams) if f.type in ("int", int))
_VEC_FIELDS = frozenset(("roi_min_m", "roi_max_m"))
_BOOL_FIELDS = frozenset(f.name for f in fields(PerceptionParams) if f.type in ("bool", bool))
_TRUE = frozenset(("1", "true", "yes", "on"))
_FALSE = frozenset(("0", "false", "no", "off"))


def _coerce(name: str, value: Any) -> Any:
    """Accept JSON shapes: lists for vectors, integral floats for ints."""
    if name in _VEC_FIELDS:
        return tuple(float(v) for v in value)
    if name in _BOOL_FIELDS:
        return value
    if name in _INT_FIELDS:
        if isinstance(value, float) and value.is_integer():
            return int(value)
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _parse(name: str, text: str) -> Any:
    """Parse the VALUE of ``--perception NAME=VALUE`` by the field's type."""
    if name in _BOOL_FIELDS:
        if text.lower() in _TRUE:
            return True
        if text.lower() in _FALSE:
            return False
        msg = f"cannot parse {name}={text!r}: expected true or false"
        raise ValueError(msg)
    try:
        if name in _VEC_FIELDS:
            parts = [p for p in text.strip("()[] ").split(",") if p.strip()]
            return tuple(float(p) for p in parts)
        if name in _INT_FIELDS:
            return int(text)
        return float(text)
    except ValueError:
        msg = f"cannot parse {name}={text!r}"
        raise ValueError(msg) from None
