"""The twin's grasp physics: determinism, frames, and that pitch and drops come out of physics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray

from comgrasp.robot.gripper import GripperGeometry
from comgrasp.sim.camera import grasp_scene_meshes, render_frame
from comgrasp.sim.mjcf import collision_boxes
from comgrasp.sim.objects import ObjectSpec
from comgrasp.sim.physics import GraspExecution, clear_model_cache, execute_grasp
from comgrasp.sim.physics_params import PhysicsParams
from comgrasp.sim.realsense import in_hand_d415
from comgrasp.transforms import invert, rpy_matrix

FloatArray = NDArray[np.float64]

BAR_LENGTH_M = 0.20
BAR_WIDTH_M = 0.03
BAR_HEIGHT_M = 0.03


def _shifted_inertia(inertia: FloatArray, mass_kg: float, offset_m: FloatArray) -> FloatArray:
    """Parallel-axis theorem."""
    return inertia + mass_kg * (offset_m @ offset_m * np.eye(3) - np.outer(offset_m, offset_m))


def weighted_bar(weight_x_m: float, weight_kg: float, body_kg: float = 0.10) -> ObjectSpec:
    """A 200 x 30 x 30 mm bar with a point-like weight inside at ``weight_x_m``."""
    length, width, height = BAR_LENGTH_M, BAR_WIDTH_M, BAR_HEIGHT_M
    mesh = trimesh.creation.box(extents=(length, width, height))
    mesh.apply_translation((0.0, 0.0, height / 2.0))
    body_com = np.array([0.0, 0.0, height / 2.0])
    body_inertia = (
        np.diag([width**2 + height**2, length**2 + height**2, length**2 + width**2])
        * body_kg
        / 12.0
    )
    weight_at = np.array([weight_x_m, 0.0, height / 2.0])
    mass = body_kg + weight_kg
    com = (body_kg * body_com + weight_kg * weight_at) / mass
    inertia = _shifted_inertia(body_inertia, body_kg, body_com - com) + _shifted_inertia(
        np.eye(3) * 1e-6, weight_kg, weight_at - com
    )
    return ObjectSpec(
        f"bar_{weight_x_m:+.2f}_{weight_kg:.2f}", "single-axis", mesh, mass, com, inertia
    )


def _pose(rotation: FloatArray, translation: tuple[float, float, float]) -> FloatArray:
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = translation
    return m


def grasp_along_bar(
    spec: ObjectSpec,
    x_m: float,
    *,
    params: PhysicsParams | None = None,
    base_from_object: FloatArray | None = None,
) -> GraspExecution:
    """Top grasp across the bar at object-frame x, TCP at CoM height, RPY (pi, 0, pi)."""
    base_from_object = np.eye(4) if base_from_object is None else base_from_object
    object_from_grasp = _pose(rpy_matrix(np.pi, 0.0, np.pi), (x_m, 0.0, float(spec.com_m[2])))
    grasp = base_from_object @ object_from_grasp
    safe = grasp.copy()
    safe[2, 3] += 0.10
    return execute_grasp(
        spec,
        base_from_object=base_from_object,
        base_from_tcp_safe=safe,
        base_from_tcp_grasp=grasp,
        params=params or PhysicsParams(),
    )


def test_params_reject_nonsense() -> None:
    with pytest.raises(ValueError, match="gripper_force_n"):
        PhysicsParams(gripper_force_n=-1.0)
    with pytest.raises(ValueError, match="contact_condim"):
        PhysicsParams(contact_condim=5)
    with pytest.raises(ValueError, match="timestep_s"):
        PhysicsParams(timestep_s=0.05)
    with pytest.raises(ValueError, match="opening"):
        GripperGeometry().boxes(0.2)


def test_bad_pose_is_a_clear_error() -> None:
    spec = weighted_bar(0.0, 0.05)
    with pytest.raises(ValueError, match="base_from_tcp_grasp"):
        execute_grasp(
            spec,
            base_from_object=np.eye(4),
            base_from_tcp_safe=np.eye(4),
            base_from_tcp_grasp=np.zeros((3, 3)),
            params=PhysicsParams(),
        )


def test_same_inputs_same_bits() -> None:
    spec = weighted_bar(0.06, 0.10)
    first = grasp_along_bar(spec, -0.02)
    clear_model_cache()  # a freshly compiled model gives the same bits
    second = grasp_along_bar(spec, -0.02)
    for f in dataclasses.fields(GraspExecution):
        a, b = getattr(first, f.name), getattr(second, f.name)
        if f.name == "trajectory":
            assert len(a) == len(b)
            for sa, sb in zip(a, b, strict=True):
                assert sa.stamp_ns == sb.stamp_ns
                assert np.array_equal(sa.base_from_object, sb.base_from_object)
        elif isinstance(a, np.ndarray):
            assert np.array_equal(a, b), f.name
        else:
            assert a == b, f.name


def test_grasp_at_the_com_lifts_cleanly() -> None:
    spec = weighted_bar(0.0, 0.10)
    result = grasp_along_bar(spec, 0.0)
    assert not result.dropped and not result.contact_lost
    assert abs(result.pitch_in_hand_deg) < 1.0
    assert result.slip_m < 0.003
    assert result.object_rise_m == pytest.approx(0.10, abs=0.005)
    assert result.opening_m_at_grasp == pytest.approx(BAR_WIDTH_M, abs=0.002)
    assert result.object_moved_at_approach_m < 1e-3
    assert result.sim_time_ns_at_grasp < result.sim_time_ns_at_lift <= result.sim_time_ns_end
    # Frames are consistent: base_from_object = base_from_tcp @ tcp_from_object.
    np.testing.assert_allclose(
        result.base_from_tcp_at_lift @ result.object_in_tcp_at_lift,
        result.base_from_object_at_lift,
        atol=1e-12,
    )
    np.testing.assert_allclose(
        result.base_from_tcp_at_lift[:3, 3] - result.base_from_tcp_at_grasp[:3, 3],
        [0.0, 0.0, 0.10],
        atol=1e-12,
    )
    stamps = [s.stamp_ns for s in result.trajectory]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert stamps[-1] <= result.sim_time_ns_end


def test_missing_the_object_drops_it() -> None:
    spec = weighted_bar(0.0, 0.05)
    result = grasp_along_bar(spec, 0.16)  # 6 cm past the bar's end
    assert result.contact_lost and result.dropped
    assert result.opening_m_at_grasp < 0.005  # jaws closed on nothing


@pytest.mark.parametrize(("weight_x_m", "weight_kg"), [(0.06, 0.10), (-0.06, 0.10), (0.04, 0.20)])
def test_off_com_grasps_pitch_and_the_sign_flips_across_the_com(
    weight_x_m: float, weight_kg: float
) -> None:
    spec = weighted_bar(weight_x_m, weight_kg)
    com_x = float(spec.com_m[0])
    near = [grasp_along_bar(spec, com_x + d) for d in (-0.01, 0.0, 0.01)]
    for result in near:
        assert not result.dropped
        assert abs(result.pitch_in_hand_deg) < 2.0
    # Far grasps still on the bar: the weight's side sags (strong pitch) or the bar drops.
    far_offsets = [d for d in (-0.07, 0.07) if abs(com_x + d) < BAR_LENGTH_M / 2 - 0.015]
    assert far_offsets
    for d in far_offsets:
        result = grasp_along_bar(spec, com_x + d)
        assert result.dropped or abs(result.pitch_in_hand_deg) > 10.0
    before = grasp_along_bar(spec, com_x - 0.03).pitch_in_hand_deg
    after = grasp_along_bar(spec, com_x + 0.03).pitch_in_hand_deg
    assert abs(before) > 0.5 and abs(after) > 0.5
    assert np.sign(before) == -np.sign(after)


def test_moving_the_weight_moves_the_stable_region() -> None:
    offsets = np.linspace(-0.08, 0.08, 9)

    def stable_offsets(spec: ObjectSpec) -> list[float]:
        stable = []
        for x in offsets:
            result = grasp_along_bar(spec, float(x))
            if not result.dropped and abs(result.pitch_in_hand_deg) < 5.0:
                stable.append(float(x))
        return stable

    left = stable_offsets(weighted_bar(-0.07, 0.15))
    right = stable_offsets(weighted_bar(0.07, 0.15))
    assert left and right
    assert np.mean(left) < -0.02 < 0.02 < np.mean(right)


def test_weaker_grip_pitches_more() -> None:
    spec = weighted_bar(0.06, 0.10)
    strong = grasp_along_bar(spec, -0.02, params=PhysicsParams(gripper_force_n=20.0))
    weak = grasp_along_bar(
        spec, -0.02, params=PhysicsParams(gripper_force_n=4.0, friction_sliding=0.3)
    )
    assert weak.dropped or abs(weak.pitch_in_hand_deg) > abs(strong.pitch_in_hand_deg) + 5.0
    assert abs(strong.pitch_in_hand_deg) < 2.0


def test_result_does_not_depend_on_where_the_object_lies() -> None:
    spec = weighted_bar(0.06, 0.10)
    here = grasp_along_bar(spec, -0.03)
    placed = _pose(rpy_matrix(0.0, 0.0, 0.8), (0.35, -0.12, 0.0))
    there = grasp_along_bar(spec, -0.03, base_from_object=placed)
    assert there.pitch_in_hand_deg == pytest.approx(here.pitch_in_hand_deg, abs=1.0)
    assert there.dropped == here.dropped
    np.testing.assert_allclose(
        invert(placed) @ there.base_from_object_at_grasp,
        here.base_from_object_at_grasp,
        atol=2e-3,
    )


def test_collision_boxes_of_a_tee_made_of_overlapping_parts() -> None:
    stem = trimesh.creation.box(extents=(0.16, 0.03, 0.03))
    stem.apply_translation((0.0, 0.0, 0.015))
    bar = trimesh.creation.box(extents=(0.03, 0.12, 0.03))
    bar.apply_translation((0.08, 0.0, 0.015))  # overlaps the stem's end
    tee = trimesh.util.concatenate([stem, bar])
    assert isinstance(tee, trimesh.Trimesh)
    boxes = collision_boxes(tee)
    volume = sum(8.0 * np.prod(b.half_extents_m) for b in boxes)
    true_volume = 0.16 * 0.03 * 0.03 + 0.03 * 0.12 * 0.03 - 0.015 * 0.03 * 0.03
    assert volume == pytest.approx(true_volume, rel=0.02)
    assert len(boxes) <= 4


def _roi_points_by_mesh(result: GraspExecution, spec: ObjectSpec) -> dict[int, int]:
    """In-hand D415 view at lift (70 mm beside the palm, 190 mm behind the TCP), ROI of 4.3."""
    tcp_from_camera = np.eye(4)
    tcp_from_camera[:3, 3] = (0.07, 0.0, -0.19)
    meshes, colours = grasp_scene_meshes(
        spec.mesh,
        result.base_from_object_at_lift,
        gripper=PhysicsParams().gripper,
        base_from_tcp=result.base_from_tcp_at_lift,
        opening_m=result.opening_m_at_lift,
    )
    frame = render_frame(
        in_hand_d415(),
        result.base_from_tcp_at_lift @ tcp_from_camera,
        meshes,
        np.random.default_rng(0),
        colours=colours,
    )
    p = frame.points
    roi = (
        np.isfinite(p[..., 2])
        & (np.abs(p[..., 0]) <= 0.15)
        & (np.abs(p[..., 1]) <= 0.15)
        & (p[..., 2] >= 0.157)
        & (p[..., 2] <= 0.27)
    )
    return {i: int(np.sum(roi & (frame.mesh_index == i))) for i in range(len(meshes))}


def test_in_hand_view_at_lift_sees_a_held_object_and_misses_a_dropped_one() -> None:
    spec = weighted_bar(0.0, 0.05)
    held = _roi_points_by_mesh(grasp_along_bar(spec, 0.0), spec)
    missed = _roi_points_by_mesh(grasp_along_bar(spec, 0.16), spec)
    assert held[0] > 1800  # the thesis's "object present" threshold
    assert missed[0] < 1800
    assert held[1] == 0 and missed[1] == 0  # the table is 10 cm further: beyond the ROI


def test_impossible_inertia_is_a_clear_error() -> None:
    bar = weighted_bar(0.0, 0.05)
    bad = ObjectSpec(
        "bad_bar", "single-axis", bar.mesh, bar.mass_kg, bar.com_m, np.diag([1e-3, 1e-6, 1e-6])
    )
    with pytest.raises(ValueError, match="bad_bar: MuJoCo rejected"):
        grasp_along_bar(bad, 0.0)


def test_raised_table() -> None:
    spec = weighted_bar(0.0, 0.05)
    lifted = _pose(np.eye(3), (0.3, 0.0, 0.05))
    object_from_grasp = _pose(rpy_matrix(np.pi, 0.0, np.pi), (0.0, 0.0, float(spec.com_m[2])))
    grasp = lifted @ object_from_grasp
    safe = grasp.copy()
    safe[2, 3] += 0.1
    result = execute_grasp(
        spec,
        base_from_object=lifted,
        base_from_tcp_safe=safe,
        base_from_tcp_grasp=grasp,
        params=PhysicsParams(),
        table_z_m=0.05,
    )
    assert result.base_from_object_at_grasp[2, 3] == pytest.approx(0.05, abs=2e-3)
    assert not result.dropped and abs(result.pitch_in_hand_deg) < 1.0


def test_noslip_solver_removes_creep_during_the_hold() -> None:
    spec = weighted_bar(0.06, 0.10)
    x_m = float(spec.com_m[0]) - 0.03  # inside the stable region

    def pitch(hold_s: float, noslip_iterations: int) -> float:
        params = PhysicsParams(hold_s=hold_s, noslip_iterations=noslip_iterations)
        return grasp_along_bar(spec, x_m, params=params).pitch_in_hand_deg

    # Default soft contacts creep slowly under the gravity torque (about 1 deg/s here).
    assert abs(pitch(1.0, 0)) > abs(pitch(0.2, 0)) + 0.3
    assert pitch(1.0, 5) == pytest.approx(pitch(0.2, 5), abs=0.05)
