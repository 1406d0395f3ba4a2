"""RealSense models and raycast depth frames: geometry, range cuts, noise, holes, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from numpy.typing import NDArray

from comgrasp.robot.gripper import GripperGeometry
from comgrasp.sim.camera import (
    grasp_scene_meshes,
    look_at,
    pixel_rays,
    render_depth_cloud,
    render_frame,
)
from comgrasp.sim.realsense import CameraModel, in_hand_d415, realsense, scene_d455

FloatArray = NDArray[np.float64]


def plane_facing_camera(z_m: float) -> list[tuple[trimesh.Trimesh, FloatArray]]:
    """A 2 x 2 m slab whose near face lies at optical z = ``z_m`` (camera at the origin)."""
    slab = trimesh.creation.box(extents=(2.0, 2.0, 0.01))
    pose = np.eye(4)
    pose[2, 3] = z_m + 0.005
    return [(slab, pose)]


def noiseless(camera: CameraModel) -> CameraModel:
    """Same camera without noise and holes."""
    return realsense(
        camera.name.split("@")[0],  # type: ignore[arg-type]
        camera.width,
        camera.height,
        subpixel=0.0,
        hole_rate=0.0,
    )


def test_datasheet_models() -> None:
    d415 = in_hand_d415()
    assert (d415.width, d415.height) == (424, 240)
    assert d415.min_z_m == pytest.approx(0.160)
    assert d415.baseline_m == pytest.approx(0.055)
    # Focal length from the 65 deg horizontal field of view.
    assert 2.0 * math.degrees(math.atan(212.0 / d415.fx)) == pytest.approx(65.0)
    assert 2.0 * math.degrees(math.atan(120.0 / d415.fy)) == pytest.approx(40.0)
    assert realsense("D415", 1280, 720).min_z_m == pytest.approx(0.450)
    assert d415.k_matrix()[0] == [d415.fx, 0.0, d415.cx]
    d455 = scene_d455(480, 270)
    assert d455.min_z_m == pytest.approx(0.200)
    assert 2.0 * math.degrees(math.atan(240.0 / d455.fx)) == pytest.approx(87.0)
    assert realsense("D455", 640, 480).fx == pytest.approx(realsense("D455", 848, 480).fx)


def test_unknown_resolution_names_the_table() -> None:
    with pytest.raises(ValueError, match=r"424x240"):
        realsense("D415", 800, 600)
    with pytest.raises(ValueError, match="unknown RealSense model"):
        realsense("D435", 424, 240)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="hole_rate"):
        realsense("D415", 424, 240, hole_rate=1.5)


def test_plane_comes_back_at_its_distance_within_noise() -> None:
    camera = realsense("D415", 424, 240, depth_unit_m=0.0)  # continuous depth: see the noise
    cloud = render_depth_cloud(
        camera, np.eye(4), plane_facing_camera(0.25), np.random.default_rng(1)
    )
    assert cloud.shape == (240, 424, 3) and cloud.dtype == np.float32
    z = cloud[..., 2][np.isfinite(cloud[..., 2])]
    sigma = camera.depth_sigma_m(0.25)
    assert z.size > 0.95 * 240 * 424
    assert float(np.mean(z)) == pytest.approx(0.25, abs=4.0 * sigma / math.sqrt(z.size) + 1e-6)
    assert float(np.std(z)) == pytest.approx(sigma, rel=0.05)
    # Points lie on their pixel rays (noise acts along the ray).
    rays = pixel_rays(camera)
    valid = np.isfinite(cloud[..., 2])
    np.testing.assert_allclose(
        cloud[valid][:, :2], rays[valid][:, :2] * cloud[valid][:, 2:3], rtol=1e-5, atol=1e-7
    )


def test_noise_grows_with_the_square_of_the_distance() -> None:
    camera = realsense("D415", 424, 240, hole_rate=0.0, depth_unit_m=0.0)
    stds = []
    for z_m in (0.2, 0.4):
        cloud = render_depth_cloud(
            camera, np.eye(4), plane_facing_camera(z_m), np.random.default_rng(2)
        )
        stds.append(float(np.nanstd(cloud[..., 2])))
    assert stds[1] / stds[0] == pytest.approx(4.0, rel=0.1)


def test_min_z_and_max_z_cut() -> None:
    camera = noiseless(in_hand_d415())
    too_close = render_depth_cloud(
        camera, np.eye(4), plane_facing_camera(0.15), np.random.default_rng(0)
    )
    assert np.all(np.isnan(too_close))
    just_far = render_depth_cloud(
        camera, np.eye(4), plane_facing_camera(0.17), np.random.default_rng(0)
    )
    assert np.all(np.isfinite(just_far))
    far_camera = noiseless(scene_d455())
    slab = trimesh.creation.box(extents=(30.0, 30.0, 0.01))
    pose = np.eye(4)
    pose[2, 3] = 7.0  # beyond the D455's 6 m
    beyond = render_depth_cloud(far_camera, np.eye(4), [(slab, pose)], np.random.default_rng(0))
    assert np.all(np.isnan(beyond))


def test_hole_fraction_follows_the_hole_rate() -> None:
    camera = realsense("D415", 424, 240, hole_rate=0.05)
    cloud = render_depth_cloud(
        camera, np.eye(4), plane_facing_camera(0.3), np.random.default_rng(3)
    )
    holes = float(np.mean(np.isnan(cloud[..., 2])))
    assert holes == pytest.approx(0.05, abs=0.005)
    # Holes are whole points, never a NaN in one coordinate only.
    assert np.array_equal(np.isnan(cloud).any(axis=-1), np.isnan(cloud).all(axis=-1))


def test_same_seed_same_bytes_other_seed_other_noise() -> None:
    camera = in_hand_d415()
    scene = plane_facing_camera(0.3)
    a = render_depth_cloud(camera, np.eye(4), scene, np.random.default_rng(11))
    b = render_depth_cloud(camera, np.eye(4), scene, np.random.default_rng(11))
    c = render_depth_cloud(camera, np.eye(4), scene, np.random.default_rng(12))
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def test_rng_use_does_not_depend_on_the_scene() -> None:
    camera = in_hand_d415()
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    render_depth_cloud(camera, np.eye(4), plane_facing_camera(0.3), rng_a)
    render_depth_cloud(camera, np.eye(4), plane_facing_camera(5.0), rng_b)
    assert rng_a.random() == rng_b.random()


def test_optical_frame_axes_and_world_pose() -> None:
    """A cube to the world's +x, seen by a camera looking down: x right, y down, z forward."""
    camera = noiseless(in_hand_d415())
    world_from_camera = look_at((0.0, 0.0, 0.5), (0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0))
    cube = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    cube_pose = np.eye(4)
    cube_pose[:3, 3] = (0.08, 0.0, 0.02)  # top face at 0.46 m from the camera
    frame = render_frame(camera, world_from_camera, [(cube, cube_pose)], np.random.default_rng(0))
    hit = frame.mesh_index == 0
    assert hit.any()
    rows, cols = np.nonzero(hit)
    assert cols.mean() > camera.cx  # world +x is image right for this camera
    assert abs(rows.mean() - camera.cy) < 2.0
    z = frame.points[hit][:, 2]
    # The top face at 0.46 m, and the side facing the camera's centre down to 0.50 m.
    assert float(np.median(z)) == pytest.approx(0.46, abs=1e-5)
    assert float(z.min()) == pytest.approx(0.46, abs=1e-5) and float(z.max()) <= 0.50
    assert np.all(np.isnan(frame.points[~hit]))
    assert frame.rgb is None


def test_colours_and_gripper_fingers_in_view() -> None:
    camera = noiseless(in_hand_d415())
    gripper = GripperGeometry()
    # Camera 0.20 m above the TCP looking along TCP z; the fingers are in view.
    tcp_from_camera = np.eye(4)
    tcp_from_camera[:3, 3] = (0.0, 0.0, -0.20)
    meshes = gripper.meshes(0.03)[1:]  # the two fingers
    meshes.extend(plane_facing_camera(0.30))
    frame = render_frame(
        camera,
        tcp_from_camera,
        meshes,
        np.random.default_rng(0),
        colours=[(10, 10, 10)] * 2 + [(200, 150, 100)],
    )
    assert frame.rgb is not None and frame.rgb.dtype == np.uint8
    fingers = np.isin(frame.mesh_index, (0, 1))
    assert fingers.any()
    finger_z = frame.points[fingers][:, 2]
    finger_z = finger_z[np.isfinite(finger_z)]
    assert finger_z.max() < 0.20 + gripper.tip_z_m + 1e-6
    table = frame.mesh_index == 2
    assert np.all(frame.rgb[table][:, 0] > frame.rgb[table][:, 2])  # the table's colour
    assert np.all(frame.rgb[frame.mesh_index == -1] == 0)


def test_bad_inputs_are_value_errors() -> None:
    camera = in_hand_d415()
    with pytest.raises(ValueError, match="world_from_camera_optical"):
        render_depth_cloud(camera, np.eye(3), plane_facing_camera(0.3), np.random.default_rng(0))
    with pytest.raises(ValueError, match="colours"):
        render_frame(
            camera, np.eye(4), plane_facing_camera(0.3), np.random.default_rng(0), colours=[]
        )
    with pytest.raises(ValueError, match="distinct"):
        look_at((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_grasp_scene_lists_object_table_and_gripper() -> None:
    box = trimesh.creation.box(extents=(0.1, 0.03, 0.03))
    base_from_object = np.eye(4)
    meshes, colours = grasp_scene_meshes(box, base_from_object)
    assert len(meshes) == len(colours) == 2
    tcp = np.eye(4)
    tcp[2, 3] = 0.2
    meshes, colours = grasp_scene_meshes(
        box, base_from_object, gripper=GripperGeometry(), base_from_tcp=tcp, opening_m=0.03
    )
    assert len(meshes) == len(colours) == 5
    assert meshes[0][0] is box
    table_top = meshes[1][0].bounds[1, 2] + meshes[1][1][2, 3]
    assert table_top == pytest.approx(0.0)
    # The fingers are placed in the base frame through the TCP pose.
    finger_centre = meshes[3][1][:3, 3]
    assert finger_centre[1] == pytest.approx(0.015 + GripperGeometry().finger_thickness_m / 2)


def test_depth_is_reported_in_whole_depth_units_and_clipped() -> None:
    camera = realsense("D415", 424, 240, hole_rate=0.0, clip_distance_m=0.30)
    assert camera.depth_unit_m == 0.001
    near = render_depth_cloud(
        camera, np.eye(4), plane_facing_camera(0.2504), np.random.default_rng(3)
    )
    z = near[..., 2][np.isfinite(near[..., 2])]
    counts = z.astype(np.float64) / camera.depth_unit_m
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-3)
    assert set(np.unique(np.round(counts)).tolist()) <= {249.0, 250.0, 251.0, 252.0}
    far = render_depth_cloud(camera, np.eye(4), plane_facing_camera(0.35), np.random.default_rng(3))
    assert not np.isfinite(far).any()  # beyond clip_distance_m
    with pytest.raises(ValueError, match="clip_distance_m"):
        realsense("D415", 424, 240, clip_distance_m=-1.0)
