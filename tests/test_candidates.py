"""Candidate generators of the seed's 4.1: PCA geometry, major-axis rows and grid cells."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import trimesh

from comgrasp.grasping import candidates as cg
from comgrasp.grasping import geometry as geo
from comgrasp.records import GraspCandidate
from comgrasp.robot.kinematics import default_placement
from comgrasp.sim.objects import box_union_mesh, get_object
from comgrasp.transforms import matrix_from_quat, rpy_matrix


def _rotated_box(yaw: float) -> trimesh.Trimesh:
    mesh: trimesh.Trimesh = trimesh.creation.box(extents=[0.24, 0.03, 0.03])
    m = np.eye(4)
    m[:3, :3] = rpy_matrix(0.0, 0.0, yaw)
    mesh.apply_transform(m)
    return mesh


def test_principal_axes_of_a_box_follow_its_long_edge() -> None:
    for yaw in (0.0, 0.6, -1.2):
        mesh = _rotated_box(yaw)
        pa = geo.principal_axes(mesh.vertices, mesh.faces)
        expected = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        assert abs(float(pa.major_axis @ expected)) == pytest.approx(1.0, abs=1e-9)
        assert np.allclose(pa.centroid, 0.0, atol=1e-12)
        assert pa.variances[0] > pa.variances[1] >= pa.variances[2]
        assert np.linalg.det(pa.axes) == pytest.approx(1.0)


def test_surface_moments_equal_sampled_surface_statistics() -> None:
    spec = get_object("hammer_a")
    pa = geo.principal_axes(spec.mesh.vertices, spec.mesh.faces, weighting="surface")
    pts, _ = trimesh.sample.sample_surface(spec.mesh, 300_000, seed=5)
    assert np.allclose(pa.centroid, pts.mean(axis=0), atol=5e-4)
    cov = np.cov(pts.T, bias=True)
    assert np.allclose(np.sort(np.linalg.eigvalsh(cov))[::-1], pa.variances, rtol=0.02, atol=1e-6)
    # vertex weighting is the plain mean of the vertex list
    pv = geo.principal_axes(spec.mesh.vertices, weighting="vertices")
    assert np.allclose(pv.centroid, spec.mesh.vertices.mean(axis=0))
    with pytest.raises(ValueError, match="faces"):
        geo.principal_axes(spec.mesh.vertices)


def test_obb_longest_edge_is_the_major_axis() -> None:
    mesh = _rotated_box(0.3)
    obb = geo.pca_obb(mesh.vertices, mesh.faces)
    assert np.allclose(np.sort(obb.extents_m)[::-1], [0.24, 0.03, 0.03], atol=1e-9)
    assert obb.extents_m[0] == pytest.approx(0.24)


@pytest.mark.parametrize("yaw", [0.0, 0.5, -2.0])
def test_major_axis_row_along_the_axis_with_safe_above(yaw: float) -> None:
    spec = get_object("handle_b_center")
    placement = default_placement(x_m=0.38, y_m=0.05, yaw_rad=yaw)
    params = cg.MajorAxisParams()
    cands = cg.major_axis_candidates(spec.mesh.vertices, spec.mesh.faces, placement, params=params)
    assert [c.index for c in cands] == list(range(5))
    offsets = np.array([c.offset_m for c in cands])
    assert np.all(np.diff(offsets) > 0.0) and np.allclose(offsets, -offsets[::-1])
    assert offsets[-1] == pytest.approx(0.8 * 0.11)  # span fraction of the half length
    axis = np.array([math.cos(yaw), math.sin(yaw)])
    # the axis points along the object's +x, so its yaw is the placement's
    assert all(math.remainder(c.yaw_rad - yaw, 2 * math.pi) == pytest.approx(0.0) for c in cands)
    centroid = np.array([0.38, 0.05])
    for c in cands:
        g = np.array(c.grasp.position)
        s = np.array(c.safe.position)
        assert np.allclose(s, g + np.array([0.0, 0.0, params.dz_safe_m]))
        along = g[:2] - centroid
        assert abs(float(along @ np.array([-axis[1], axis[0]]))) < 1e-9  # on the axis
        assert abs(float(along @ axis)) == pytest.approx(abs(c.offset_m), abs=1e-9)
        assert g[2] == pytest.approx(0.014 + params.h_grasp_m, abs=1e-9)
        rot = matrix_from_quat(c.grasp.orientation_xyzw)
        assert np.allclose(rot, rpy_matrix(math.pi, 0.0, math.pi + c.yaw_rad), atol=1e-9)
        assert rot[2, 2] == pytest.approx(-1.0)  # approach straight down
        assert abs(float(rot[:2, 0] @ axis)) == pytest.approx(1.0)  # pads' width along the axis
        assert c.is_valid and c.cell_i == -1 and c.nx == 0


def test_grid_layout_follows_the_seed_formulas() -> None:
    spec = get_object("tee_a")
    p = cg.GridParams(n_target_x=4, n_target_y=10)
    layout = cg.grid_layout(spec.mesh.vertices, p)
    assert layout.cell_x_m == pytest.approx(0.22 / 4) and layout.nx == 4
    # 0.16 / 10 = 1.6 cm < 2.5 cm: the minimum cell size wins, n = ceil(0.16 / 0.025) = 7
    assert layout.cell_y_m == pytest.approx(0.025) and layout.ny == 7
    assert layout.x_min == pytest.approx(-0.11) and layout.y_min == pytest.approx(-0.08)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_grid_samples_are_jittered_inside_cells_that_meet_the_mesh(seed: int) -> None:
    spec = get_object("tee_a")
    placement = default_placement(yaw_rad=0.3)
    p = cg.GridParams(n_target_x=4, n_target_y=4)
    cands = cg.grid_candidates(
        spec.mesh.vertices, spec.mesh.faces, placement, rng=np.random.default_rng(seed), params=p
    )
    layout = cg.grid_layout(spec.mesh.vertices, p)
    cells = {(c.cell_i, c.cell_j) for c in cands}
    # the stem occupies the middle two columns in y, the cross bar the last row in x
    assert cells == {(i, j) for i in range(3) for j in (1, 2)} | {(3, j) for j in range(4)}
    inv = np.linalg.inv(placement)
    for c in cands:
        assert (c.nx, c.ny) == (layout.nx, layout.ny) and c.is_valid
        local = inv @ np.array([*c.grasp.position, 1.0])
        cx = layout.x_min + (c.cell_i + 0.5) * layout.cell_x_m
        cy = layout.y_min + (c.cell_j + 0.5) * layout.cell_y_m
        assert abs(local[0] - cx) <= 0.4 * layout.cell_x_m + 1e-12
        assert abs(local[1] - cy) <= 0.4 * layout.cell_y_m + 1e-12
        assert c.yaw_rad == pytest.approx(0.3)
    again = cg.grid_candidates(
        spec.mesh.vertices, spec.mesh.faces, placement, rng=np.random.default_rng(seed), params=p
    )
    assert again == cands
    other = cg.grid_candidates(
        spec.mesh.vertices,
        spec.mesh.faces,
        placement,
        rng=np.random.default_rng(seed + 50),
        params=p,
    )
    assert [c.grasp for c in other] != [c.grasp for c in cands]


def test_grid_keeps_the_first_feasible_yaw() -> None:
    spec = get_object("tee_a")
    placement = default_placement()
    calls: list[float] = []

    def reject_nominal(c: GraspCandidate) -> GraspCandidate:
        calls.append(c.yaw_rad)
        ok = abs(c.yaw_rad) > 1.0
        return dataclasses.replace(c, is_valid=ok, invalid_reason="" if ok else "collision_object")

    def reject_all(c: GraspCandidate) -> GraspCandidate:
        return dataclasses.replace(c, is_valid=False, invalid_reason="ik_grasp")

    p = cg.GridParams(n_target_x=4, n_target_y=4)
    rotated = cg.grid_candidates(
        spec.mesh.vertices,
        spec.mesh.faces,
        placement,
        rng=np.random.default_rng(0),
        params=p,
        validate=reject_nominal,
    )
    assert all(c.is_valid and c.yaw_rad == pytest.approx(math.pi / 2) for c in rotated)
    assert calls[:2] == pytest.approx([0.0, math.pi / 2])
    failed = cg.grid_candidates(
        spec.mesh.vertices,
        spec.mesh.faces,
        placement,
        rng=np.random.default_rng(0),
        params=p,
        validate=reject_all,
    )
    assert all(not c.is_valid and c.invalid_reason == "ik_grasp" for c in failed)
    assert all(c.yaw_rad == pytest.approx(0.0) for c in failed)
    assert [c.grasp.position for c in failed] == [c.grasp.position for c in rotated]


def test_projection_test_excludes_empty_and_line_contacts() -> None:
    mesh = box_union_mesh(
        [((-0.1, -0.1, 0.0), (0.1, -0.05, 0.02)), ((0.05, -0.05, 0.0), (0.1, 0.1, 0.02))]
    )
    lo = np.array([[-0.1, 0.0], [0.05, 0.0], [-0.1, -0.1], [0.0, -0.05], [0.1, 0.0]])
    hi = np.array([[0.0, 0.1], [0.1, 0.05], [-0.05, -0.05], [0.05, 0.0], [0.15, 0.05]])
    hits = geo.cells_touching_projection(mesh.vertices, mesh.faces, lo, hi)
    # empty quadrant; inside the short arm; inside the long arm; touches the outline along a
    # line only (the long arm's top edge); beside the mesh touching its side along a line
    assert hits.tolist() == [False, True, True, False, False]


def test_parameters_reject_nonsense() -> None:
    with pytest.raises(ValueError, match="kappa"):
        cg.GridParams(kappa=1.5)
    with pytest.raises(ValueError, match="min_cell_m"):
        cg.GridParams(min_cell_m=0.0)
    with pytest.raises(ValueError, match="n_offsets"):
        cg.MajorAxisParams(n_offsets=0)
    with pytest.raises(ValueError, match="span_fraction"):
        cg.MajorAxisParams(span_fraction=1.2)
    spec = get_object("tee_a")
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="rigid"):
        cg.major_axis_candidates(spec.mesh.vertices, spec.mesh.faces, bad)
