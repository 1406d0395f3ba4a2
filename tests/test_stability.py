"""The stability pipeline: parameters, axes, metrics, flags, and the seed's sign conventions.

Also hosts :func:`in_hand_cloud`, the D415-like synthetic in-hand cloud other tests import.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import numpy.typing as npt
import pytest

from comgrasp.dataset.flags import (
    FLAG_ALL_NAN,
    FLAG_DEGENERATE_AXIS,
    FLAG_EMPTY_CLOUD,
    FLAG_GRASP_REUSED,
    FLAG_INCONSISTENT_FACE,
    FLAG_OBJECT_ABSENT,
    FLAG_TOO_FEW_POINTS,
    FLAGS,
)
from comgrasp.analysis.stability.measure import (
    StabilityResult,
    axis_pose_rotation,
    measure_stability,
    pitch_deg_of_rotation,
)
from comgrasp.dataset.stability_params import (
    STREAM_STABILITY,
    StabilityParams,
    field_names,
    stability_rng,
)
from comgrasp.transforms import rpy_matrix

#: The synthetic clouds carry no base transform: the floor test is read in the optical frame.
OPTICAL = StabilityParams(floor_frame="optical")

W, H = 424, 240
FX, FY, CX, CY = 333.0, 330.0, 211.5, 119.5


def tcp_from_camera(roll_rad: float = 0.0) -> npt.NDArray[np.float64]:
    """A static in-hand mount: camera 21 cm behind the TCP, 3 cm aside, optical z along tcp z."""
    m = np.eye(4)
    m[:3, :3] = rpy_matrix(roll_rad, 0.0, 0.0)
    m[:3, 3] = (0.0, 0.03, -0.21)
    return m


def in_hand_cloud(
    *,
    rng: np.random.Generator,
    pitch_rad: float = 0.0,
    slip_m: float = 0.0,
    noise: float = 0.005,
    holes: float = 0.03,
    camera: npt.NDArray[np.float64] | None = None,
    half_x_m: float = 0.09,
    half_y_m: float = 0.018,
    top_z_m: float = -0.01,
    background_z_m: float | None = None,
    intrinsics: tuple[int, int, float, float, float, float] = (W, H, FX, FY, CX, CY),
) -> npt.NDArray[np.float32]:
    """Organized 424 x 240 D415-like cloud of a held bar's top face (optical frame); other
    ``intrinsics`` (width, height, fx, fy, cx, cy) give a smaller or larger camera.

    The face is a rectangle at ``top_z_m`` in link_tcp, slipped by ``slip_m`` along tcp z and
    rotated by ``pitch_rad`` about the grasp axis (tcp y, through the TCP); depth noise
    sigma = noise * z^2, NaN below 0.16 m and in random holes; the rest NaN or, with
    ``background_z_m``, a floor at that depth.
    """
    tcp_cam = tcp_from_camera() if camera is None else camera
    cam_tcp = np.linalg.inv(tcp_cam)
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    r, t = cam_tcp[:3, :3], cam_tcp[:3, 3]
    origin = r @ (ry @ np.array([0.0, 0.0, top_z_m + slip_m])) + t
    ex, ey, n = (r @ (ry @ v) for v in np.eye(3))
    w, h, fx, fy, cx, cy = intrinsics
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    d = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    depth = (origin @ n) / (d @ n)
    q = d * depth[..., None] - origin
    hit = (np.abs(q @ ex) <= half_x_m) & (np.abs(q @ ey) <= half_y_m) & (depth > 0)
    back = np.nan if background_z_m is None else background_z_m
    z = np.where(hit, depth, back)
    z = z + noise * z * z * rng.standard_normal(z.shape)
    z[z < 0.16] = np.nan
    z[rng.random(z.shape) < holes] = np.nan
    return np.asarray(d * z[..., None], dtype=np.float32)


def measure(
    grasp: npt.ArrayLike,
    lift: npt.ArrayLike,
    params: StabilityParams | None = None,
    seed: int = 7,
    camera: npt.NDArray[np.float64] | None = None,
) -> StabilityResult:
    """measure_stability with the static mount and the trial generator (7, 0, 0)."""
    cam = tcp_from_camera() if camera is None else camera
    return measure_stability(
        grasp,
        lift,
        tcp_from_camera_grasp=cam,
        tcp_from_camera_lift=cam,
        params=params or OPTICAL,
        rng=stability_rng(seed, 0, 0),
    )


# Parameters ----------------------------------------------------------------------------------


def test_defaults_are_the_seeds() -> None:
    p = StabilityParams()
    assert (p.sor_k, p.sor_std, p.roi_xy_m, p.roi_z_min_m, p.roi_z_max_m) == (
        8,
        3.0,
        0.15,
        0.157,
        0.27,
    )
    assert (p.floor_z_m, p.ransac_iterations, p.ransac_threshold_m) == (0.02, 1000, 0.003)
    assert (p.axis_half_length_m, p.min_lift_points, p.split) == (0.05, 1800, "per-phase")


@pytest.mark.parametrize(
    ("change", "word"),
    [
        ({"ransac_threshold_m": -0.001}, "ransac_threshold_m"),
        ({"sor_k": 0}, "sor_k"),
        ({"sor_k": 8.5}, "sor_k"),
        ({"sor_std": math.nan}, "sor_std"),
        ({"roi_z_max_m": 0.1}, "roi_z_max_m"),
        ({"split": "both"}, "split"),
        ({"sor_scope": "nowhere"}, "sor_scope"),
        ({"ransac_probability": 0.0}, "ransac_probability"),
        ({"min_plane_points": 2}, "min_plane_points"),
        ({"axis_half_length_m": True}, "axis_half_length_m"),
    ],
)
def test_bad_parameters_are_errors_naming_the_field(change: dict[str, object], word: str) -> None:
    with pytest.raises(ValueError, match=word):
        StabilityParams(**change)  # type: ignore[arg-type]


def test_dict_round_trip_and_unknown_keys() -> None:
    p = StabilityParams(sor_k=12, split="literal")
    assert StabilityParams.from_dict(p.to_dict()) == p
    # every field, except a setting beyond the seed left at its default (the seed's bytes)
    assert set(p.to_dict()) == set(field_names()) - {"refit_slab_m"}
    refit = StabilityParams(refit_slab_m=0.001)
    assert set(refit.to_dict()) == set(field_names())
    assert StabilityParams.from_dict(refit.to_dict()) == refit
    with pytest.raises(ValueError, match="ransac_iters"):
        StabilityParams.from_dict({"ransac_iters": 10})


def test_replace_from_strings_parses_by_type_and_names_the_field() -> None:
    p = StabilityParams().replace_from_strings(
        ["sor_k=10", "ransac_threshold_m=0.004", "split=literal"]
    )
    assert (p.sor_k, p.ransac_threshold_m, p.split) == (10, 0.004, "literal")
    with pytest.raises(ValueError, match="sor_k"):
        StabilityParams().replace_from_strings(["sor_k=ten"])
    with pytest.raises(ValueError, match="ransac_threshold_m"):
        StabilityParams().replace_from_strings(["ransac_threshold_m=-1"])
    with pytest.raises(ValueError, match="NAME=VALUE"):
        StabilityParams().replace_from_strings(["sor_k"])
    with pytest.raises(ValueError, match="unknown"):
        StabilityParams().replace_from_strings(["nope=1"])


def test_stability_rng_is_the_documented_stream() -> None:
    a = stability_rng(7, 2, 5).integers(0, 1 << 30, 4)
    b = np.random.default_rng([7, STREAM_STABILITY, 2, 5]).integers(0, 1 << 30, 4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, stability_rng(7, 2, 6).integers(0, 1 << 30, 4))
    with pytest.raises(ValueError, match="seed"):
        stability_rng(-1, 0, 0)


# Pitch of an axis pose -----------------------------------------------------------------------


@pytest.mark.parametrize("elevation_deg", [-60.0, -10.0, 0.0, 5.0, 45.0, 80.0])
def test_axis_pose_pitch_is_elevation_of_the_axis(elevation_deg: float) -> None:
    e = math.radians(elevation_deg)
    a = np.array([math.cos(e), 0.0, math.sin(e)])
    rot = axis_pose_rotation(a)
    assert np.allclose(rot @ a, [1.0, 0.0, 0.0], atol=1e-12)  # omega = a x X rotates a onto X
    assert pitch_deg_of_rotation(rot) == pytest.approx(elevation_deg, abs=1e-9)


def test_axis_pose_degenerate_cases() -> None:
    assert np.array_equal(axis_pose_rotation(np.array([1.0, 0.0, 0.0])), np.eye(3))
    half_turn = axis_pose_rotation(np.array([-1.0, 0.0, 0.0]))
    assert np.allclose(half_turn @ np.array([-1.0, 0.0, 0.0]), [1.0, 0.0, 0.0])
    assert pitch_deg_of_rotation(half_turn) == 0.0


# Metrics -------------------------------------------------------------------------------------


def test_unchanged_grasp_measures_zero() -> None:
    rng = np.random.default_rng(1)
    cloud = in_hand_cloud(rng=rng, noise=0.0, holes=0.0)
    r = measure(cloud, cloud)
    assert r.flag == ""
    assert r.theta_deg == pytest.approx(0.0, abs=1e-9)
    assert r.z_m == pytest.approx(0.0, abs=1e-12)
    assert r.n_lift > 10000
    # the grasp axis lies on the bar's top face (tcp z = -0.01) along tcp x, length 2 L
    assert r.grasp_axis_start[2] == pytest.approx(-0.01, abs=1e-6)
    length = math.dist(r.grasp_axis_start, r.grasp_axis_end)
    assert length == pytest.approx(0.1, abs=1e-12)
    assert r.grasp_normal[2] >= 0.0


def test_pitch_and_slip_are_measured_with_the_seed_signs() -> None:
    rng = np.random.default_rng(2)
    grasp = in_hand_cloud(rng=rng)
    lift = in_hand_cloud(rng=rng, pitch_rad=math.radians(12.0), slip_m=0.006)
    r = measure(grasp, lift)
    assert r.flag == ""
    # omega = a x X: a rotation of +12 deg about tcp y reads as a pitch change of -12 deg
    assert r.delta_theta_deg == pytest.approx(-12.0, abs=0.1)
    assert r.theta_deg == pytest.approx(12.0, abs=0.1)
    assert r.delta_z_m == pytest.approx(-0.006, abs=3e-4)
    assert r.z_m == abs(r.delta_z_m)
    assert r.theta_deg == abs(r.delta_theta_deg)


def test_dtheta_is_clipped_to_90_degrees() -> None:
    rng = np.random.default_rng(3)
    grasp = in_hand_cloud(rng=rng, pitch_rad=math.radians(-50.0), noise=0.0, holes=0.0)
    lift = in_hand_cloud(rng=rng, pitch_rad=math.radians(50.0), noise=0.0, holes=0.0)
    params = StabilityParams(floor_frame="optical", roi_z_min_m=0.05, roi_z_max_m=0.6, roi_xy_m=0.5)
    r = measure(grasp, lift, params)
    # -50 - 50 = -100 deg before the clip
    assert r.delta_theta_deg == -90.0
    assert r.theta_deg == 90.0


def test_same_inputs_same_bits_and_rng_matters_only_through_ransac() -> None:
    rng = np.random.default_rng(4)
    grasp = in_hand_cloud(rng=rng)
    lift = in_hand_cloud(rng=rng, pitch_rad=0.05)
    a, b = measure(grasp, lift), measure(grasp, lift)
    assert dataclasses.astuple(a) == dataclasses.astuple(b)
    c = measure(grasp, lift, seed=8)
    assert c.theta_deg == pytest.approx(a.theta_deg, abs=0.05)


def test_literal_split_measures_from_the_lift_acquisition_only() -> None:
    rng = np.random.default_rng(5)
    lift = in_hand_cloud(rng=rng, background_z_m=0.25, holes=0.0)
    grasp = np.full((10, 3), np.nan, dtype=np.float32)  # ignored by the literal reading
    r = measure(grasp, lift, dataclasses.replace(OPTICAL, split="literal"))
    assert r.flag in FLAGS
    assert r.n_lift > 0
    per_phase = measure(grasp, lift)
    assert per_phase.flag == FLAG_ALL_NAN or per_phase.grasp_flag == FLAG_ALL_NAN


def test_undersupported_grasp_reuses_the_lift_cloud_and_says_so() -> None:
    rng = np.random.default_rng(6)
    lift = in_hand_cloud(rng=rng)
    rows = lift.reshape(-1, 3)
    grasp = rows[np.isfinite(rows).all(axis=1)][:50]
    r = measure(grasp, lift)
    assert r.flag == FLAG_GRASP_REUSED
    assert r.grasp_flag == FLAG_TOO_FEW_POINTS
    assert r.theta_deg == 0.0 and r.measured


def test_object_absent_when_the_lift_cloud_is_small() -> None:
    rng = np.random.default_rng(7)
    grasp = in_hand_cloud(rng=rng)
    small = in_hand_cloud(rng=rng, half_x_m=0.01, half_y_m=0.005)
    r = measure(grasp, small)
    assert r.flag == FLAG_OBJECT_ABSENT
    assert 0 < r.n_lift < 1800
    # the lift cloud of an absent object may be a finger or noise: no number that looks measured
    assert not r.measured and math.isnan(r.delta_theta_deg) and math.isnan(r.z_m)
    gone = measure(grasp, np.full((H, W, 3), np.nan, dtype=np.float32))
    assert gone.flag == FLAG_OBJECT_ABSENT and not gone.measured and gone.n_lift == 0


@pytest.mark.parametrize(
    ("grasp", "lift", "flag"),
    [
        (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), FLAG_EMPTY_CLOUD),
        (np.full((5, 5, 3), np.nan, np.float32), np.full((4, 3), np.nan, np.float32), FLAG_ALL_NAN),
        (np.ones((30, 3), np.float32) * 0.2, np.ones((30, 3), np.float32) * 0.2, "too_few_points"),
    ],
)
def test_degenerate_clouds_give_flags(
    grasp: npt.NDArray[np.float32], lift: npt.NDArray[np.float32], flag: str
) -> None:
    r = measure(grasp, lift)
    assert r.flag == flag
    assert math.isnan(r.theta_deg) and math.isnan(r.delta_z_m)
    assert not r.measured


def test_gripper_axis_along_the_normal_is_degenerate() -> None:
    rng = np.random.default_rng(8)
    cloud = in_hand_cloud(rng=rng, noise=0.0)
    r = measure_stability(
        cloud,
        cloud,
        tcp_from_camera_grasp=tcp_from_camera(),
        tcp_from_camera_lift=tcp_from_camera(),
        params=OPTICAL,
        rng=stability_rng(1, 0, 0),
        tcp_x_axis_in_tcp=(0.0, 0.0, 1.0),
    )
    assert r.flag == FLAG_DEGENERATE_AXIS


def test_bad_arguments_raise_value_error() -> None:
    cloud = np.zeros((10, 3), np.float32)
    with pytest.raises(ValueError, match="tcp_from_camera_grasp"):
        measure_stability(
            cloud,
            cloud,
            tcp_from_camera_grasp=np.eye(3),
            tcp_from_camera_lift=np.eye(4),
            params=OPTICAL,
            rng=stability_rng(1, 0, 0),
        )
    with pytest.raises(ValueError, match="shape"):
        measure(np.zeros((10, 2), np.float32), cloud)


def test_result_rejects_unknown_flags() -> None:
    with pytest.raises(ValueError, match="flag"):
        StabilityResult(0.0, 0.0, 0.0, 0.0, 1, "bogus")


def test_floor_in_link_base_removes_the_table_around_the_grasped_object() -> None:
    """At grasp the table is inside the seed's optical ROI; the floor test in link_base drops it."""
    base_from_tcp = np.eye(4)
    base_from_tcp[:3, :3] = rpy_matrix(math.pi, 0.0, 0.0)  # gripper pointing down
    base_from_tcp[:3, 3] = (0.4, 0.0, 0.025)  # the table (z = 0) lies 0.235 m from the camera
    base_from_cam = base_from_tcp @ tcp_from_camera()
    lift_base = base_from_cam.copy()
    lift_base[2, 3] += 0.10
    rng = np.random.default_rng(21)
    grasp_on_table = in_hand_cloud(rng=rng, background_z_m=0.235, holes=0.0)
    lift = in_hand_cloud(rng=rng, slip_m=0.006, holes=0.0)
    grasp_alone = in_hand_cloud(rng=np.random.default_rng(21), holes=0.0)
    base_params = StabilityParams(floor_frame="link_base")

    def run(grasp: npt.ArrayLike, params: StabilityParams) -> StabilityResult:
        return measure_stability(
            grasp,
            lift,
            tcp_from_camera_grasp=tcp_from_camera(),
            tcp_from_camera_lift=tcp_from_camera(),
            params=params,
            rng=stability_rng(3, 0, 0),
            base_from_camera_grasp=base_from_cam,
            base_from_camera_lift=lift_base,
        )

    reference = run(grasp_alone, base_params)
    with_table = run(grasp_on_table, base_params)
    optical = measure_stability(
        grasp_on_table,
        lift,
        tcp_from_camera_grasp=tcp_from_camera(),
        tcp_from_camera_lift=tcp_from_camera(),
        params=OPTICAL,
        rng=stability_rng(3, 0, 0),
    )
    assert reference.measured and with_table.measured
    assert abs(with_table.delta_z_m - reference.delta_z_m) < 0.5e-3
    assert abs(reference.z_m - 0.006) < 1e-3
    # read in the optical frame the floor test keeps the table, which then wins the RANSAC at
    # grasp: no turn about the grasp line carries the table onto the lift face, so it is flagged
    assert optical.flag == FLAG_INCONSISTENT_FACE and not optical.measured
    with pytest.raises(ValueError, match="ignore"):
        measure_stability(
            grasp_alone,
            lift,
            tcp_from_camera_grasp=tcp_from_camera(),
            tcp_from_camera_lift=tcp_from_camera(),
            params=OPTICAL,
            rng=stability_rng(3, 0, 0),
            base_from_camera_grasp=base_from_cam,
            base_from_camera_lift=lift_base,
        )
    with pytest.raises(ValueError, match="base_from_camera"):
        measure_stability(
            grasp_alone,
            lift,
            tcp_from_camera_grasp=tcp_from_camera(),
            tcp_from_camera_lift=tcp_from_camera(),
            params=base_params,
            rng=stability_rng(3, 0, 0),
        )


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs fork")
def test_measurement_works_in_a_forked_child_after_use_in_the_parent() -> None:
    """The parent's phase thread does not exist in a forked child: the child makes its own."""
    import multiprocessing

    rng = np.random.default_rng(5)
    grasp = in_hand_cloud(rng=rng)
    lift = in_hand_cloud(rng=rng, pitch_rad=math.radians(4.0))
    parent = _metrics(grasp, lift)  # the phase thread now exists in this process
    with multiprocessing.get_context("fork").Pool(1) as pool:
        child = pool.apply_async(_metrics, (grasp, lift)).get(timeout=60)
    assert child == parent


def _metrics(grasp: npt.ArrayLike, lift: npt.ArrayLike) -> tuple[float, float]:
    result = measure(grasp, lift)
    return result.delta_theta_deg, result.delta_z_m
