"""Validation of SAFE/GRASP pairs (seed 4.1.3): reach, IK, and collision of the gripper.

A candidate is valid when both its poses lie within the arm's reach of link_base, both have
an IK solution within the joint limits, the open gripper stays above the table at both, the
object's cross-section between the open fingers fits their stroke, and neither the fingers
nor the palm intersect the object. The first failing check names the reason, one of
:data:`INVALID_REASONS`, checked in that order. The gripper is the twin's
:class:`comgrasp.robot.gripper.GripperGeometry` (the xArm Gripper's stroke and size), fully
open. Arm links other than the gripper are not checked for collision.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray

from comgrasp.array_checks import matrix4
from comgrasp.grasping.candidates import (
    GridParams,
    MajorAxisParams,
    grid_candidates,
    major_axis_candidates,
)
from comgrasp.records import GraspCandidate, Pose
from comgrasp.robot.gripper import GripperBox, GripperGeometry
from comgrasp.robot.kinematics import HOME_Q_RAD, REACH_M, TABLE_Z_M, IKParams, ik
from comgrasp.transforms import apply, invert, matrix_from_tq
from comgrasp.wellknown import STRATEGY_GRID, STRATEGY_MAJOR_AXIS

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Why a candidate is invalid, in the order the checks run.
INVALID_REASONS: Final = (
    "reach",  # SAFE or GRASP farther than reach_m from the link_base origin
    "ik_safe",  # no IK solution within the joint limits for SAFE
    "ik_grasp",  # none for GRASP (seeded from SAFE's solution: a straight descent)
    "collision_table",  # the open gripper reaches below table_z_m + clearance at SAFE or GRASP
    "too_wide",  # the object between the open fingers is wider than the stroke allows
    "collision_object",  # a finger or the palm intersects the object at SAFE or GRASP
)


@dataclass(frozen=True)
class ValidationParams:
    """Tolerances of the checks (metres)."""

    reach_m: float = REACH_M
    table_z_m: float = TABLE_Z_M
    table_clearance_m: float = 0.002
    collision_margin_m: float = 0.001  # contact closer than this is not a collision
    width_margin_m: float = 0.004  # the cross-section must be this much narrower than the stroke
    surface_spacing_m: float = 0.003  # spacing of the object's surface samples
    ik: IKParams = field(default_factory=IKParams)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name == "ik":
                continue
            value = float(getattr(self, f.name))
            if not math.isfinite(value):
                msg = f"{f.name} must be finite, got {value}"
                raise ValueError(msg)
            if f.name != "table_z_m" and value < 0.0:
                msg = f"{f.name} must be >= 0, got {value}"
                raise ValueError(msg)
        if self.reach_m <= 0.0 or self.surface_spacing_m <= 0.0:
            msg = "reach_m and surface_spacing_m must be positive"
            raise ValueError(msg)


@dataclass(frozen=True)
class CandidateCheck:
    """A validated candidate with the joint solutions the checks found (None where absent)."""

    candidate: GraspCandidate
    q_safe: FloatArray | None
    q_grasp: FloatArray | None


def _box_grid(box: GripperBox, inset_m: float, spacing_m: float) -> FloatArray:
    """Points (K, 3) filling a box (in link_tcp), inset from its faces."""
    axes = []
    for h in box.half_extents_m:
        half = max(h - inset_m, 0.0)
        n = max(2, math.ceil(2.0 * half / spacing_m) + 1)
        axes.append(np.linspace(-half, half, n))
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    local = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    return apply(box.tcp_from_box, local)


def _box_corners(box: GripperBox) -> FloatArray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return apply(box.tcp_from_box, signs * np.asarray(box.half_extents_m))


def _inside_box(points_tcp: FloatArray, box: GripperBox, margin_m: float) -> bool:
    rotation = box.tcp_from_box[:3, :3]
    if np.array_equal(rotation, np.eye(3)):
        local = points_tcp - box.tcp_from_box[:3, 3]  # the usual axis-aligned box
    else:
        local = apply(invert(box.tcp_from_box), points_tcp)
    half = np.asarray(box.half_extents_m) - margin_m
    return bool(np.any(np.all(np.abs(local) < half, axis=1)))


class CellValidator:
    """Checks candidates against one object placement; callable as a grid ``validate``.

    Built once per episode: the object's surface samples and an occupancy scene in
    link_base are precomputed, so each check costs two IK solves and a few array ops.
    """

    def __init__(
        self,
        vertices: FloatArray,
        faces: IntArray,
        base_from_object: FloatArray,
        *,
        gripper: GripperGeometry | None = None,
        params: ValidationParams | None = None,
        q_seed: FloatArray | None = None,
    ) -> None:
        self.params = params if params is not None else ValidationParams()
        self.gripper = gripper if gripper is not None else GripperGeometry()
        self.q_seed = np.array(HOME_Q_RAD if q_seed is None else q_seed, dtype=np.float64)
        m = matrix4(base_from_object, "CellValidator's base_from_object", finite=False)
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            msg = "CellValidator needs vertices (N, 3), faces (M, 3)"
            raise ValueError(msg)
        v_base = apply(m, v)
        fine_v, _ = trimesh.remesh.subdivide_to_size(  # type: ignore[no-untyped-call]
            v_base, f, max_edge=self.params.surface_spacing_m, max_iter=12
        )
        self.surface_in_base = np.asarray(fine_v, dtype=np.float64)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(_tensor(v_base.astype(np.float32)), _tensor(f.astype(np.uint32)))
        self._boxes = self.gripper.boxes(self.gripper.stroke_m)
        self._checks: dict[GraspCandidate, CandidateCheck] = {}
        self._box_points = [
            _box_grid(b, self.params.collision_margin_m, 0.005) for b in self._boxes
        ]

    # individual checks ------------------------------------------------------------------

    def _below_table(self, base_from_tcp: FloatArray) -> bool:
        lowest = min(float(apply(base_from_tcp, _box_corners(b))[:, 2].min()) for b in self._boxes)
        return lowest < self.params.table_z_m + self.params.table_clearance_m

    def cross_section_width_m(self, base_from_tcp: FloatArray) -> float:
        """Width (along the closing axis) of the object between the open fingers; 0 if none."""
        pts = apply(invert(base_from_tcp), self.surface_in_base)
        g = self.gripper
        half_w = g.pad_width_m / 2.0
        sel = (
            (np.abs(pts[:, 0]) <= half_w)
            & (pts[:, 2] <= g.tip_z_m)
            & (pts[:, 2] >= g.palm_bottom_z_m)
        )
        if not np.any(sel):
            return 0.0
        y = pts[sel, 1]
        return float(y.max() - y.min())

    def _hits_object(self, base_from_tcp: FloatArray) -> bool:
        pts_tcp = apply(invert(base_from_tcp), self.surface_in_base)
        margin = self.params.collision_margin_m
        if any(_inside_box(pts_tcp, b, margin) for b in self._boxes):
            return True
        query = np.concatenate([apply(base_from_tcp, p) for p in self._box_points])
        occ = self._scene.compute_occupancy(
            _tensor(query.astype(np.float32)), nthreads=1, nsamples=3
        )
        return bool(np.any(occ.numpy() > 0.5))

    # the pipeline -----------------------------------------------------------------------

    def check(self, candidate: GraspCandidate) -> CandidateCheck:
        """Run every check in order; the first failure sets ``invalid_reason`` (memoized)."""
        cached = self._checks.get(candidate)
        if cached is None:
            cached = self._check(candidate)
            self._checks[candidate] = cached
        return cached

    def _check(self, candidate: GraspCandidate) -> CandidateCheck:
        safe = _matrix(candidate.safe)
        grasp = _matrix(candidate.grasp)

        def invalid(reason: str, q_s: FloatArray | None, q_g: FloatArray | None) -> CandidateCheck:
            c = dataclasses.replace(candidate, is_valid=False, invalid_reason=reason)
            return CandidateCheck(candidate=c, q_safe=q_s, q_grasp=q_g)

        for pose in (safe, grasp):
            if float(np.linalg.norm(pose[:3, 3])) > self.params.reach_m:
                return invalid("reach", None, None)
        r_safe = ik(safe, self.q_seed, params=self.params.ik)
        if not r_safe.success:
            return invalid("ik_safe", None, None)
        r_grasp = ik(grasp, r_safe.q, params=self.params.ik)
        if not r_grasp.success:
            return invalid("ik_grasp", r_safe.q, None)
        if self._below_table(safe) or self._below_table(grasp):
            return invalid("collision_table", r_safe.q, r_grasp.q)
        stroke_free = self.gripper.stroke_m - self.params.width_margin_m
        if self.cross_section_width_m(grasp) > stroke_free:
            return invalid("too_wide", r_safe.q, r_grasp.q)
        if self._hits_object(safe) or self._hits_object(grasp):
            return invalid("collision_object", r_safe.q, r_grasp.q)
        c = dataclasses.replace(candidate, is_valid=True, invalid_reason="")
        return CandidateCheck(candidate=c, q_safe=r_safe.q, q_grasp=r_grasp.q)

    def __call__(self, candidate: GraspCandidate) -> GraspCandidate:
        """The checked candidate (``is_valid`` and ``invalid_reason`` set)."""
        return self.check(candidate).candidate


def _tensor(array: NDArray[Any]) -> o3d.core.Tensor:
    return o3d.core.Tensor.from_numpy(np.ascontiguousarray(array)).clone()


def _matrix(pose: Pose) -> FloatArray:
    return matrix_from_tq(pose.position, pose.orientation_xyzw)


def validate_candidates(
    candidates: Sequence[GraspCandidate],
    vertices: FloatArray,
    faces: IntArray,
    base_from_object: FloatArray,
    *,
    gripper: GripperGeometry | None = None,
    params: ValidationParams | None = None,
) -> list[GraspCandidate]:
    """Each candidate checked against the object at ``base_from_object`` (order kept)."""
    validator = CellValidator(vertices, faces, base_from_object, gripper=gripper, params=params)
    return [validator(c) for c in candidates]


def plan_candidates(
    strategy: str,
    vertices: FloatArray,
    faces: IntArray,
    base_from_object: FloatArray,
    *,
    rng: np.random.Generator | None = None,
    major_axis: MajorAxisParams | None = None,
    grid: GridParams | None = None,
    gripper: GripperGeometry | None = None,
    params: ValidationParams | None = None,
) -> list[CandidateCheck]:
    """Candidates of ``strategy`` ("major-axis" or "grid"), validated, with their IK solutions.

    What an online loop needs for one episode: the candidate set to log and, for each valid
    candidate, the joint angles at SAFE and GRASP. The grid strategy needs ``rng``.
    """
    validator = CellValidator(vertices, faces, base_from_object, gripper=gripper, params=params)
    if strategy == STRATEGY_MAJOR_AXIS:
        raw = major_axis_candidates(vertices, faces, base_from_object, params=major_axis)
    elif strategy == STRATEGY_GRID:
        if rng is None:
            msg = "the grid strategy needs an explicit numpy Generator (rng)"
            raise ValueError(msg)
        raw = grid_candidates(
            vertices, faces, base_from_object, rng=rng, params=grid, validate=validator
        )
    else:
        msg = f"strategy must be {STRATEGY_MAJOR_AXIS!r} or {STRATEGY_GRID!r}, got {strategy!r}"
        raise ValueError(msg)
    return [validator.check(dataclasses.replace(c, is_valid=True, invalid_reason="")) for c in raw]


__all__ = [
    "INVALID_REASONS",
    "CandidateCheck",
    "CellValidator",
    "ValidationParams",
    "plan_candidates",
    "validate_candidates",
]
