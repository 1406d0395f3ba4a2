"""Wrong faces: a held object showing two faces is measured right or flagged, never misread.

Synthetic D415-like clouds of planar rectangles (link_tcp geometry, raycast in the in-hand
camera, nearest surface wins), turned in the hand by phi about link_tcp y.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
import pytest

from comgrasp.dataset.reward import compute_reward
from comgrasp.dataset.flags import (
    FLAG_AMBIGUOUS_PLANE,
    FLAG_INCONSISTENT_FACE,
)
from comgrasp.analysis.stability.measure import (
    StabilityResult,
    measure_stability,
)
from comgrasp.dataset.stability_params import (
    ESTIMATOR_CONSISTENT,
    ESTIMATOR_SEED,
    StabilityParams,
    stability_rng,
)
from test_stability import CX, CY, FX, FY, OPTICAL, H, W, tcp_from_camera

#: A face: centre, two in-plane unit axes and their half sizes, all in link_tcp (m).
Face = tuple[tuple[float, float, float], tuple[float, ...], tuple[float, ...], float, float]

TOP: Face = ((-0.02, 0.0, -0.008), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.07, 0.014)


def _ry(phi_rad: float) -> npt.NDArray[np.float64]:
    c, s = math.cos(phi_rad), math.sin(phi_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def render(
    faces: list[Face],
    *,
    phi_deg: float = 0.0,
    rng: np.random.Generator,
    noise: float = 0.005,
    cam: npt.NDArray[np.float64] | None = None,
) -> npt.NDArray[np.float32]:
    """Organized 424 x 240 cloud (optical frame) of rectangles turned by phi about tcp y."""
    cam_tcp = np.linalg.inv(tcp_from_camera() if cam is None else cam)
    r, t = cam_tcp[:3, :3], cam_tcp[:3, 3]
    turn = _ry(math.radians(phi_deg))
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d = np.stack([(u - CX) / FX, (v - CY) / FY, np.ones_like(u)], axis=-1)
    depth = np.full((H, W), np.inf)
    for centre, a1, a2, h1, h2 in faces:
        o = r @ (turn @ np.asarray(centre)) + t
        e1, e2 = r @ (turn @ np.asarray(a1)), r @ (turn @ np.asarray(a2))
        n = np.cross(e1, e2)
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (o @ n) / (d @ n)
        q = d * z[..., None] - o
        hit = (np.abs(q @ e1) <= h1) & (np.abs(q @ e2) <= h2) & (z > 0)
        depth = np.where(hit & (z < depth), z, depth)
    z = np.where(np.isfinite(depth), depth, np.nan)
    z = z + noise * z * z * rng.standard_normal(z.shape)
    z[z < 0.16] = np.nan
    return np.asarray(d * z[..., None], dtype=np.float32)


def run(
    grasp: npt.ArrayLike,
    lift: npt.ArrayLike,
    estimator: str,
    *,
    cam: npt.NDArray[np.float64] | None = None,
    params: StabilityParams = OPTICAL,
) -> StabilityResult:
    cam = tcp_from_camera() if cam is None else cam
    return measure_stability(
        grasp,
        lift,
        tcp_from_camera_grasp=cam,
        tcp_from_camera_lift=cam,
        params=dataclasses.replace(params, estimator=estimator),
        rng=stability_rng(5, 0, 0),
    )


#: The end of another arm, 45 mm from the grasp line and larger than the held arm's top in view:
#: an L whose other arm's side the seed's RANSAC prefers (the twin's ell_a).
SIDE: Face = ((0.05, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), 0.04, 0.06)
#: What is left in view of the held arm's top next to it.
TOP_NEAR: Face = ((0.025, 0.0, -0.008), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.025, 0.014)


def test_seed_flags_a_dominant_wrong_face_and_consistent_measures_the_held_one() -> None:
    rng = np.random.default_rng(1)
    grasp = render([TOP], rng=rng)
    lift = render([TOP_NEAR, SIDE], phi_deg=-30.0, rng=rng)
    seed = run(grasp, lift, ESTIMATOR_SEED)
    assert seed.flag == FLAG_INCONSISTENT_FACE
    assert not seed.measured and math.isnan(seed.delta_theta_deg) and seed.n_lift > 0
    consistent = run(grasp, lift, ESTIMATOR_CONSISTENT)
    assert consistent.flag == ""
    assert abs(consistent.delta_theta_deg - 30.0) < 1.0  # dtheta = -phi
    assert abs(consistent.delta_z_m) < 1e-3
    # what the seed's plane alone would have read: the side face, tens of degrees off
    unchecked = dataclasses.replace(
        OPTICAL, face_tolerance_m=1.0, face_normal_tolerance=2.0, ambiguity_angle_deg=90.0
    )
    cam = tcp_from_camera()
    raw = measure_stability(
        grasp,
        lift,
        tcp_from_camera_grasp=cam,
        tcp_from_camera_lift=cam,
        params=unchecked,
        rng=stability_rng(5, 0, 0),
    )
    assert raw.measured and abs(raw.delta_theta_deg - 30.0) > 45.0


def test_two_faces_the_geometry_cannot_tell_apart_are_ambiguous() -> None:
    """A roof: two faces at the held face's distance from the grasp line, 40 deg apart."""
    rng = np.random.default_rng(2)
    s, c = math.sin(math.radians(20.0)), math.cos(math.radians(20.0))
    left: Face = ((-0.03 * c, 0.0, -0.008 - 0.03 * s), (c, 0.0, s), (0.0, 1.0, 0.0), 0.03, 0.03)
    right: Face = ((0.03 * c, 0.0, -0.008 - 0.03 * s), (c, 0.0, -s), (0.0, 1.0, 0.0), 0.03, 0.03)
    grasp = render([TOP], rng=rng)
    lift = render([left, right], rng=rng)
    for estimator in (ESTIMATOR_SEED, ESTIMATOR_CONSISTENT):
        r = run(grasp, lift, estimator)
        assert r.flag == FLAG_AMBIGUOUS_PLANE, estimator
        assert not r.measured


@pytest.mark.parametrize("estimator", [ESTIMATOR_SEED, ESTIMATOR_CONSISTENT])
@pytest.mark.parametrize("phi_deg", [-35.0, -12.0, 0.0, 20.0])
def test_one_face_in_view_is_measured_by_both_estimators(estimator: str, phi_deg: float) -> None:
    rng = np.random.default_rng(3)
    grasp = render([TOP], rng=rng)
    lift = render([TOP], phi_deg=phi_deg, rng=rng)
    r = run(grasp, lift, estimator)
    assert r.flag == ""
    assert abs(r.delta_theta_deg + phi_deg) < 0.5


#: The twin's in-hand mount: camera 70 mm ahead of the TCP along link_tcp x, 190 mm above it.
TWIN_CAM = np.eye(4)
TWIN_CAM[:3, 3] = (0.07, 0.0, -0.19)
#: A grasp 30 mm from the object's end, the palm hiding the top face below x = 21 mm: a strip
#: of the top face (18 mm from the grasp line) and the end face (30 mm from it) are in view;
#: at grasp the floor test keeps only the end face's upper 10 mm.
END_TOP: Face = ((0.025, 0.0, -0.018), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.005, 0.02)
END_CUT: Face = ((0.03, 0.0, -0.012), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), 0.006, 0.02)
END_FULL: Face = ((0.03, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), 0.018, 0.02)
#: Only a strip of the object is in view: the absence test's threshold scaled to it.
END_PARAMS = dataclasses.replace(OPTICAL, min_lift_points=300)


def test_an_end_face_that_continues_the_grasp_views_end_is_not_read_as_the_top() -> None:
    """Near an object's end the lift's dominant plane is the end face, raised above the floor
    cut, at a distance from the grasp line close to the top face's: the seed read it as the top
    turned by 75 deg (the twin's hammer_a and tee_a_stem at cell (5, 1)). It continues the end
    face the grasp view showed, so it is ambiguous; ``consistent`` measures the top strip."""
    rng = np.random.default_rng(6)
    grasp = render([END_TOP, END_CUT], rng=rng, cam=TWIN_CAM)
    lift = render([END_TOP, END_FULL], phi_deg=5.0, rng=rng, cam=TWIN_CAM)
    seed = run(grasp, lift, ESTIMATOR_SEED, cam=TWIN_CAM, params=END_PARAMS)
    assert seed.flag == FLAG_AMBIGUOUS_PLANE
    assert not seed.measured and seed.n_lift >= END_PARAMS.min_lift_points
    consistent = run(grasp, lift, ESTIMATOR_CONSISTENT, cam=TWIN_CAM, params=END_PARAMS)
    assert consistent.flag == ""
    assert abs(consistent.delta_theta_deg + 5.0) < 3.0  # a 5 mm strip of the top in view
    # the same clouds without the cross-face check: the end face read as the top, far off
    loose = dataclasses.replace(END_PARAMS, ambiguity_angle_deg=90.0)
    raw = run(grasp, lift, ESTIMATOR_SEED, cam=TWIN_CAM, params=loose)
    assert raw.measured and abs(raw.delta_theta_deg + 5.0) > 45.0


@pytest.mark.parametrize("phi_deg", [40.0, 45.0, 50.0])
def test_an_end_face_the_grasp_view_hid_is_not_read_as_the_top(phi_deg: float) -> None:
    """The grasp view shows only the top strip up to the object's end (the end face edge-on,
    below the floor cut); turned by about 45 deg, top and end face look alike and the lift's
    dominant plane, the end face, keeps the end's distance from the grasp line as well as the
    top's (the twin's tee_a_stem at cell (5, 1)). The seed read it about 90 deg off."""
    rng = np.random.default_rng(8)
    grasp = render([END_TOP], rng=rng, cam=TWIN_CAM)
    lift = render([END_TOP, END_FULL], phi_deg=phi_deg, rng=rng, cam=TWIN_CAM)
    seed = run(grasp, lift, ESTIMATOR_SEED, cam=TWIN_CAM, params=END_PARAMS)
    assert seed.flag == FLAG_AMBIGUOUS_PLANE and not seed.measured
    consistent = run(grasp, lift, ESTIMATOR_CONSISTENT, cam=TWIN_CAM, params=END_PARAMS)
    assert not consistent.measured or abs(consistent.delta_theta_deg + phi_deg) < 1.5


def test_a_top_face_that_dominates_near_the_end_is_still_measured() -> None:
    """The control: the same end in view, but the top face dominates at lift and keeps its
    distance better than the end face would; nothing is flagged."""
    rng = np.random.default_rng(7)
    top: Face = ((0.02, 0.0, -0.018), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.01, 0.02)
    grasp = render([top, END_CUT], rng=rng, cam=TWIN_CAM)
    lift = render([top, END_FULL], phi_deg=5.0, rng=rng, cam=TWIN_CAM)
    for estimator in (ESTIMATOR_SEED, ESTIMATOR_CONSISTENT):
        r = run(grasp, lift, estimator, cam=TWIN_CAM, params=END_PARAMS)
        assert r.flag == "", estimator
        assert abs(r.delta_theta_deg + 5.0) < 1.0, estimator


def test_a_face_slipped_past_the_pads_is_inconsistent() -> None:
    """The same face 30 mm lower: more than the gripper's pads allow (face_tolerance_m)."""
    rng = np.random.default_rng(4)
    grasp = render([TOP], rng=rng)
    low = ((-0.02, 0.0, 0.022), *TOP[1:])
    lift = render([low], rng=rng)  # type: ignore[list-item]
    assert run(grasp, lift, ESTIMATOR_SEED).flag == FLAG_INCONSISTENT_FACE


def test_a_flagged_held_trial_is_rewarded_as_eq_4_2_rewards_nan_metrics() -> None:
    """The documented rule: NaN metrics are a drop (R_drop), whatever the flag."""
    rng = np.random.default_rng(1)
    r = run(
        render([TOP], rng=rng), render([TOP_NEAR, SIDE], phi_deg=-30.0, rng=rng), ESTIMATOR_SEED
    )
    reward, regime = compute_reward(r.theta_deg, r.z_m, n_lift=r.n_lift)
    assert (reward, regime) == (-1000.0, "drop")


def test_estimator_and_tolerances_are_validated() -> None:
    with pytest.raises(ValueError, match="estimator"):
        StabilityParams(estimator="best")
    for change in (
        {"face_tolerance_m": 0.0},
        {"ambiguity_ratio": 1.5},
        {"ambiguity_angle_deg": 0.0},
        {"face_normal_tolerance": -1.0},
    ):
        with pytest.raises(ValueError, match=next(iter(change))):
            StabilityParams(**change)  # type: ignore[arg-type]
    assert StabilityParams().estimator == ESTIMATOR_SEED
    assert StabilityParams().floor_frame == "link_base"


#: A top face and a floor 10 mm lower and parallel, 40 mm apart along the gripper x axis (a
#: notched part): one plane tilted 7 deg holds both within the 3 mm slab, more points than
#: either face, so the seed's RANSAC keeps it (the catalogue's notched part, docs/twin.md).
STRIP_TOP: Face = ((-0.05, 0.0, -0.008), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.02, 0.014)
STRIP_FLOOR: Face = ((0.03, 0.0, 0.002), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.02, 0.014)
#: The control: the same two strips coplanar, one face cut in two (a notch, a finger).
STRIP_SAME: Face = ((0.03, 0.0, -0.008), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), 0.02, 0.014)


@pytest.mark.parametrize("estimator", [ESTIMATOR_SEED, ESTIMATOR_CONSISTENT])
def test_a_plane_straddling_two_parallel_strips_is_ambiguous(estimator: str) -> None:
    rng = np.random.default_rng(9)
    grasp = render([STRIP_TOP, STRIP_FLOOR], rng=rng)
    lift = render([TOP], phi_deg=-20.0, rng=rng)
    r = run(grasp, lift, estimator)
    assert r.flag == FLAG_AMBIGUOUS_PLANE and not r.measured
    # without the checks the straddle's tilt is read as a turn: several degrees off
    raw = run(grasp, lift, estimator, params=dataclasses.replace(OPTICAL, ambiguity_angle_deg=90.0))
    assert raw.measured and abs(raw.delta_theta_deg - 20.0) > 5.0
    # the same step at lift (the top turned, the floor still in view) is flagged as well
    lift_step = render([STRIP_TOP, STRIP_FLOOR], phi_deg=-20.0, rng=rng)
    assert run(render([TOP], rng=rng), lift_step, estimator).flag == FLAG_AMBIGUOUS_PLANE


@pytest.mark.parametrize("estimator", [ESTIMATOR_SEED, ESTIMATOR_CONSISTENT])
def test_one_face_cut_in_two_strips_is_measured(estimator: str) -> None:
    rng = np.random.default_rng(9)
    grasp = render([STRIP_TOP, STRIP_SAME], rng=rng)
    lift = render([STRIP_TOP, STRIP_SAME], phi_deg=-20.0, rng=rng)
    r = run(grasp, lift, estimator)
    assert r.flag == ""
    assert abs(r.delta_theta_deg - 20.0) < 0.5
