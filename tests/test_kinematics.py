"""xArm6 kinematics: FK against UFactory's published poses, FK/IK round trips, the TF tree."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comgrasp import wellknown as wk
from comgrasp.grasping.candidates import major_axis_candidates
from comgrasp.robot import kinematics as k
from comgrasp.sim.objects import get_object
from comgrasp.transforms import apply, invert, matrix_from_tq, rpy_matrix


def test_dh_table_is_ufactorys() -> None:
    """a2 and the joint-2/3 offsets as derived in UFactory's xArm6 kinematics table.

    UFactory prints a2 = sqrt(284.5^2 + 53.5^2) = 289.48866 mm; the root is 289.48661 mm.
    The table's value is kept verbatim; the two differ by 2 micrometres.
    """
    assert k.DH_ROWS_MM[2][1] == 289.48866
    assert k.DH_ROWS_MM[2][1] == pytest.approx(math.hypot(284.5, 53.5), abs=0.005)
    assert k.DH_ROWS_MM[1][3] == pytest.approx(-math.atan(284.5 / 53.5), abs=1e-7)
    assert k.DH_ROWS_MM[2][3] == -k.DH_ROWS_MM[1][3]


def test_fk_matches_the_published_zero_pose() -> None:
    """UFactory xArm Studio reports the flange at [207, 0, 112] mm, RPY [180, 0, 0] deg at
    q = 0, and at [203.8552, 35.9452, 112] mm with joint 1 at 10 deg (UFactory forum thread
    "Roll Pitch Yaw calculation problem on xArm 6", values read from xArm Studio)."""
    flange = k.base_from_eef(np.zeros(6))
    assert np.allclose(flange[:3, 3], [0.207, 0.0, 0.112], atol=1e-6)
    assert np.allclose(flange[:3, :3], rpy_matrix(math.pi, 0.0, 0.0), atol=1e-9)
    flange10 = k.base_from_eef(np.radians([10.0, 0, 0, 0, 0, 0]))
    assert np.allclose(flange10[:3, 3], [0.2038552, 0.0359452, 0.112], atol=1e-6)


def test_tcp_is_the_gripper_offset_along_the_flange_axis() -> None:
    q = np.array([0.3, -0.2, -0.8, 0.4, 1.0, -0.5])
    tcp = k.base_from_tcp(q)
    flange = k.base_from_eef(q)
    assert k.TCP_OFFSET_M == 0.172
    assert np.allclose(tcp[:3, :3], flange[:3, :3])
    assert np.allclose(tcp[:3, 3], flange[:3, 3] + 0.172 * flange[:3, 2])
    frames = k.fk(q)
    assert len(frames) == 6 and np.array_equal(frames[-1], flange)


def _random_configs(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    lim = k.joint_limits()
    lim[[0, 3, 5]] = [-math.pi, math.pi]
    return [rng.uniform(lim[:, 0], lim[:, 1]) for _ in range(n)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fk_ik_round_trip_within_limits(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    limits = k.joint_limits()
    for q in _random_configs(15, seed):
        target = k.base_from_tcp(q)
        result = k.ik(target, q + rng.normal(0.0, 0.15, 6))
        assert result.success, result.reason
        assert result.position_error_m < 1e-4 and result.rotation_error_rad < 1e-3
        assert np.all(result.q >= limits[:, 0]) and np.all(result.q <= limits[:, 1])
        reached = k.base_from_tcp(result.q)
        assert np.allclose(reached[:3, 3], target[:3, 3], atol=1e-4)
        assert np.allclose(reached[:3, :3], target[:3, :3], atol=2e-3)


def test_ik_is_deterministic_and_reaches_table_grasps_from_home() -> None:
    target = np.eye(4)
    target[:3, :3] = rpy_matrix(math.pi, 0.0, math.pi + 0.4)
    target[:3, 3] = (0.42, 0.08, 0.02)
    a = k.ik(target)
    b = k.ik(target)
    assert a.success and np.array_equal(a.q, b.q)


def test_ik_reports_failure_with_a_reason() -> None:
    far = np.eye(4)
    far[:3, :3] = rpy_matrix(math.pi, 0.0, 0.0)
    far[:3, 3] = (1.2, 0.0, 0.1)
    result = k.ik(far)
    assert not result.success and result.position_error_m > 0.1
    assert "no solution" in result.reason
    with pytest.raises(ValueError, match="4 x 4"):
        k.ik(np.eye(3))


def test_ik_respects_tighter_limits() -> None:
    q = np.array([0.5, -0.3, -0.9, 0.2, 1.2, 0.3])
    limits = k.joint_limits()
    limits[0] = [-0.2, 0.2]  # joint 1 cannot turn to 0.5 rad
    result = k.ik(k.base_from_tcp(q), q, limits=limits)
    assert not result.success
    assert -0.2 <= result.q[0] <= 0.2


def test_tf_tree_frames_and_composition() -> None:
    q = np.array([0.2, -0.4, -0.6, 0.1, 1.1, -0.3])
    static, dynamic = k.tf_tree(q, 123)
    pairs = {(t.parent, t.child) for t in static}
    assert pairs == {
        (wk.FRAME_WORLD, wk.FRAME_BASE),
        ("link6", wk.FRAME_EEF),
        (wk.FRAME_EEF, wk.FRAME_TCP),
        (wk.FRAME_TCP, wk.FRAME_IN_HAND_OPTICAL),
        (wk.FRAME_WORLD, wk.FRAME_SCENE_OPTICAL),
    }
    assert [(t.parent, t.child) for t in dynamic] == [
        (wk.FRAME_BASE, "link1"),
        ("link1", "link2"),
        ("link2", "link3"),
        ("link3", "link4"),
        ("link4", "link5"),
        ("link5", "link6"),
    ]
    assert all(t.stamp_ns == 123 for t in static + dynamic)
    everything = static + dynamic
    assert np.allclose(k.compose_chain(everything, wk.FRAME_BASE, wk.FRAME_TCP), k.base_from_tcp(q))
    hop = next(t for t in static if t.child == wk.FRAME_IN_HAND_OPTICAL)
    assert np.allclose(matrix_from_tq(hop.translation, hop.rotation_xyzw), k.tcp_from_d415())
    # world -> link_base is configurable and composes in front of the arm
    wfb = np.eye(4)
    wfb[:3, 3] = (0.1, -0.2, 0.0)
    static2, dynamic2 = k.tf_tree(q, 0, world_from_base=wfb)
    world_tcp = k.compose_chain(static2 + dynamic2, wk.FRAME_WORLD, wk.FRAME_TCP)
    assert np.allclose(world_tcp, wfb @ k.base_from_tcp(q))
    with pytest.raises(ValueError):
        k.tf_tree(q, -1)


def test_in_hand_camera_sees_the_grasped_top_face_inside_the_stability_roi() -> None:
    """At GRASP of every major-axis candidate the bar's top face lies 0.157..0.27 m ahead."""
    spec = get_object("bar_a_center")
    placement = k.default_placement()
    top_z = float(spec.mesh.bounds[1][2]) - 0.004  # the 28 mm bar's top face (cap is taller)
    for cand in major_axis_candidates(spec.mesh.vertices, spec.mesh.faces, placement):
        base_from_tcp = matrix_from_tq(cand.grasp.position, cand.grasp.orientation_xyzw)
        optical = invert(base_from_tcp @ k.tcp_from_d415())
        on_top = np.array([cand.grasp.position[0], cand.grasp.position[1], top_z])
        # a point of the top face beside the palm, where the camera has a line of sight
        beside = on_top + base_from_tcp[:3, 0] * 0.04
        z = float(apply(optical, beside)[2])
        assert 0.157 <= z <= 0.27
        assert abs(float(apply(optical, beside)[0])) <= 0.15


def test_scene_camera_overlooks_the_placement_beyond_min_z() -> None:
    cam = k.world_from_d455()
    assert np.allclose(cam[:3, :3].T @ cam[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(cam[:3, :3]) == pytest.approx(1.0)
    centre = apply(invert(cam), k.default_placement()[:3, 3])
    assert centre[2] > 0.52  # D455 min-Z at 1280x720
    assert abs(centre[0] / centre[2]) < 0.1 and abs(centre[1] / centre[2]) < 0.1


def test_default_placement_and_look_at_reject_nonsense() -> None:
    m = k.default_placement(x_m=0.42, yaw_rad=0.5)
    assert m[2, 3] == k.TABLE_Z_M and np.allclose(m[:3, :3], rpy_matrix(0.0, 0.0, 0.5))
    with pytest.raises(ValueError, match="finite"):
        k.default_placement(x_m=float("nan"))
    with pytest.raises(ValueError, match="parallel"):
        k.look_at(np.zeros(3), np.array([0.0, 0.0, -1.0]))
    with pytest.raises(ValueError, match="6 finite"):
        k.fk([0.0] * 5)
