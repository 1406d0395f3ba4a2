"""Validation of SAFE/GRASP pairs: reach, IK, table and object collisions, too wide."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from comgrasp.grasping import candidates as cg
from comgrasp.grasping import validation as val
from comgrasp.records import GraspCandidate, Pose
from comgrasp.robot.kinematics import base_from_tcp, default_placement
from comgrasp.sim.objects import DEFAULT_GRID_OBJECT, DEFAULT_MAJOR_AXIS_OBJECT, get_object
from comgrasp.transforms import matrix_from_tq, quat_from_matrix


def _validator(object_id: str, placement: np.ndarray, **kw: object) -> val.CellValidator:
    spec = get_object(object_id)
    return val.CellValidator(spec.mesh.vertices, spec.mesh.faces, placement, **kw)  # type: ignore[arg-type]


def _moved(c: GraspCandidate, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0) -> GraspCandidate:
    def shift(p: Pose) -> Pose:
        x, y, z = p.position
        return Pose((x + dx, y + dy, z + dz), p.orientation_xyzw)

    return dataclasses.replace(c, safe=shift(c.safe), grasp=shift(c.grasp))


def test_default_major_axis_object_has_the_thesis_shape() -> None:
    """Actions 0-2 valid, 3-4 invalid: the wide end stop does not fit between the fingers."""
    spec = get_object(DEFAULT_MAJOR_AXIS_OBJECT)
    placement = default_placement()
    raw = cg.major_axis_candidates(spec.mesh.vertices, spec.mesh.faces, placement)
    checked = val.validate_candidates(raw, spec.mesh.vertices, spec.mesh.faces, placement)
    assert [c.is_valid for c in checked] == [True, True, True, False, False]
    assert [c.invalid_reason for c in checked] == ["", "", "", "too_wide", "too_wide"]
    assert [c.grasp for c in checked] == [c.grasp for c in raw]  # validation changes no pose


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_default_grid_object_has_several_invalid_cells(seed: int) -> None:
    spec = get_object(DEFAULT_GRID_OBJECT)
    placement = default_placement()
    validator = _validator(DEFAULT_GRID_OBJECT, placement)
    cands = cg.grid_candidates(
        spec.mesh.vertices,
        spec.mesh.faces,
        placement,
        rng=np.random.default_rng(seed),
        validate=validator,
    )
    invalid = [c for c in cands if not c.is_valid]
    assert len(invalid) >= 2
    assert len(cands) - len(invalid) >= 5
    assert {c.invalid_reason for c in invalid} <= set(val.INVALID_REASONS)


def test_joint_solutions_reach_both_poses() -> None:
    placement = default_placement()
    validator = _validator("handle_b_center", placement)
    spec = get_object("handle_b_center")
    cand = cg.major_axis_candidates(spec.mesh.vertices, spec.mesh.faces, placement)[2]
    check = validator.check(cand)
    assert check.candidate.is_valid and check.q_safe is not None and check.q_grasp is not None
    for q, pose in ((check.q_safe, cand.safe), (check.q_grasp, cand.grasp)):
        target = matrix_from_tq(pose.position, pose.orientation_xyzw)
        assert np.allclose(base_from_tcp(q)[:3, 3], target[:3, 3], atol=1e-4)
    # the descent SAFE -> GRASP stays on one IK branch: a small joint change
    assert float(np.max(np.abs(check.q_safe - check.q_grasp))) < 0.8


def test_each_reason_in_order() -> None:
    spec = get_object("handle_b_center")
    placement = default_placement()
    validator = _validator("handle_b_center", placement)
    good = cg.major_axis_candidates(spec.mesh.vertices, spec.mesh.faces, placement)[2]
    assert validator(good).is_valid
    # farther than the xArm6's 0.7 m reach
    far_placement = default_placement(x_m=0.9)
    far = cg.major_axis_candidates(spec.mesh.vertices, spec.mesh.faces, far_placement)[2]
    assert _validator("handle_b_center", far_placement)(far).invalid_reason == "reach"
    # a SAFE pose over the base's own axis, which the IK cannot solve
    inside = Pose((0.0, 0.0, 0.1), good.safe.orientation_xyzw)
    assert validator(dataclasses.replace(good, safe=inside)).invalid_reason == "ik_safe"
    assert validator(dataclasses.replace(good, grasp=inside)).invalid_reason == "ik_grasp"
    # fingertips into the table: GRASP 2 cm lower
    low = dataclasses.replace(good, grasp=_moved(good, dz=-0.02).grasp)
    assert validator(low).invalid_reason == "collision_table"
    # a finger lands on the 28 mm handle when the TCP is 4 cm beside it
    beside = _moved(good, dy=0.04)
    assert validator(beside).invalid_reason == "collision_object"
    # turned by 90 deg the jaws would have to straddle the handle's 220 mm length
    turned = _quat(good.yaw_rad + math.pi / 2.0)
    rot = dataclasses.replace(
        good, safe=Pose(good.safe.position, turned), grasp=Pose(good.grasp.position, turned)
    )
    assert validator(rot).invalid_reason == "too_wide"


def _quat(yaw: float) -> tuple[float, float, float, float]:
    return quat_from_matrix(cg.gripper_rotation(yaw))


def test_cross_section_width_measures_between_the_fingers() -> None:
    placement = default_placement()
    validator = _validator("bar_a_center", placement)
    spec = get_object("bar_a_center")
    cands = cg.major_axis_candidates(spec.mesh.vertices, spec.mesh.faces, placement)
    widths = [
        validator.cross_section_width_m(matrix_from_tq(c.grasp.position, c.grasp.orientation_xyzw))
        for c in cands
    ]
    assert widths[0] == pytest.approx(0.028, abs=1e-6)  # the square bar
    assert widths[4] == pytest.approx(0.096, abs=1e-6)  # the end stop
    above = _moved(cands[0], dz=0.2)
    pose = matrix_from_tq(above.grasp.position, above.grasp.orientation_xyzw)
    assert validator.cross_section_width_m(pose) == 0.0


def test_validation_is_deterministic_and_rejects_bad_params() -> None:
    spec = get_object(DEFAULT_GRID_OBJECT)
    placement = default_placement(yaw_rad=0.4)

    def run() -> list[GraspCandidate]:
        v = _validator(DEFAULT_GRID_OBJECT, placement)
        return cg.grid_candidates(
            spec.mesh.vertices, spec.mesh.faces, placement, rng=np.random.default_rng(9), validate=v
        )

    assert run() == run()
    with pytest.raises(ValueError, match="reach_m"):
        val.ValidationParams(reach_m=0.0)
    with pytest.raises(ValueError, match="table_clearance_m"):
        val.ValidationParams(table_clearance_m=-0.1)
    with pytest.raises(ValueError, match="CellValidator"):
        val.CellValidator(spec.mesh.vertices, spec.mesh.faces, np.eye(3))


def test_plan_candidates_gives_the_logged_set_and_joint_solutions() -> None:
    spec = get_object(DEFAULT_GRID_OBJECT)
    placement = default_placement()
    checks = val.plan_candidates(
        "grid", spec.mesh.vertices, spec.mesh.faces, placement, rng=np.random.default_rng(4)
    )
    direct = cg.grid_candidates(
        spec.mesh.vertices,
        spec.mesh.faces,
        placement,
        rng=np.random.default_rng(4),
        validate=_validator(DEFAULT_GRID_OBJECT, placement),
    )
    assert [ch.candidate for ch in checks] == direct
    for ch in checks:
        if ch.candidate.is_valid:
            assert ch.q_safe is not None and ch.q_grasp is not None
    major = val.plan_candidates("major-axis", spec.mesh.vertices, spec.mesh.faces, placement)
    assert len(major) == 5
    with pytest.raises(ValueError, match="Generator"):
        val.plan_candidates("grid", spec.mesh.vertices, spec.mesh.faces, placement)
    with pytest.raises(ValueError, match="strategy"):
        val.plan_candidates("random", spec.mesh.vertices, spec.mesh.faces, placement)


def test_major_axis_validity_does_not_depend_on_the_placement() -> None:
    spec = get_object(DEFAULT_MAJOR_AXIS_OBJECT)
    for x_m, yaw in ((0.35, -2.5), (0.45, 0.7), (0.30, 1.6)):
        placement = default_placement(x_m=x_m, y_m=0.05, yaw_rad=yaw)
        checks = val.plan_candidates("major-axis", spec.mesh.vertices, spec.mesh.faces, placement)
        assert [c.candidate.invalid_reason for c in checks] == ["", "", "", "too_wide", "too_wide"]
