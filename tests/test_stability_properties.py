"""Properties of the stability measurement (hypothesis), with the tolerances of docs/stability.md.

Synthetic D415-like clouds of a held bar's top face (424 x 240, noise sigma = c z^2, holes).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from comgrasp.dataset.flags import FLAGS
from comgrasp.analysis.stability.measure import StabilityResult
from comgrasp.dataset.stability_params import StabilityParams
from test_stability import in_hand_cloud, measure

SETTINGS = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
seeds = st.integers(min_value=0, max_value=2**31 - 1)


def _astuple_nan_safe(r: StabilityResult) -> tuple[object, ...]:
    return tuple(repr(v) for v in dataclasses.astuple(r))


@settings(max_examples=12, deadline=None, derandomize=True)
@given(seed=seeds, pitch_deg=st.floats(-20.0, 20.0), literal=st.booleans())
def test_invariant_to_point_order(seed: int, pitch_deg: float, literal: bool) -> None:
    rng = np.random.default_rng(seed)
    grasp = in_hand_cloud(rng=rng)
    background = 0.26 if literal else None  # gives the literal split its non-inliers
    lift = in_hand_cloud(rng=rng, pitch_rad=math.radians(pitch_deg), background_z_m=background)
    if literal:  # thin the background out to keep the test fast
        far = (lift[..., 2] > 0.255) & (rng.random(lift.shape[:2]) < 0.9)
        lift[far] = np.nan
    params = StabilityParams(floor_frame="optical", split="literal" if literal else "per-phase")
    a = measure(grasp, lift, params)
    g_rows, l_rows = grasp.reshape(-1, 3), lift.reshape(-1, 3)
    b = measure(g_rows[rng.permutation(len(g_rows))], l_rows[rng.permutation(len(l_rows))], params)
    assert _astuple_nan_safe(a) == _astuple_nan_safe(b)  # bit for bit


@SETTINGS
@given(seed=seeds, pitch_deg=st.floats(-25.0, 25.0), grasp_pitch_deg=st.floats(-10.0, 10.0))
def test_in_hand_rotation_about_the_grasp_axis_is_measured_back(
    seed: int, pitch_deg: float, grasp_pitch_deg: float
) -> None:
    """A rotation by phi about tcp y reads as dtheta = -phi (omega = a x X), within 0.3 deg."""
    rng = np.random.default_rng(seed)
    grasp = in_hand_cloud(rng=rng, pitch_rad=math.radians(grasp_pitch_deg))
    lift = in_hand_cloud(rng=rng, pitch_rad=math.radians(grasp_pitch_deg + pitch_deg))
    r = measure(grasp, lift)
    assert r.flag == ""
    assert abs(r.delta_theta_deg + pitch_deg) < 0.3
    assert abs(r.theta_deg - abs(pitch_deg)) < 0.3


@SETTINGS
@given(seed=seeds, slip_m=st.floats(-0.01, 0.013))
def test_pure_vertical_slip_gives_dz_and_no_pitch(seed: int, slip_m: float) -> None:
    """Slip s along tcp z gives dz = -s within 0.5 mm and |dtheta| < 0.3 deg (up to the face
    tolerance of 15 mm, past which the face is flagged inconsistent)."""
    rng = np.random.default_rng(seed)
    grasp = in_hand_cloud(rng=rng)
    lift = in_hand_cloud(rng=rng, slip_m=slip_m)
    r = measure(grasp, lift)
    assert r.flag == ""
    assert abs(r.delta_z_m + slip_m) < 5e-4
    assert r.theta_deg < 0.3


@SETTINGS
@given(seed=seeds, noise=st.floats(0.0, 0.1), pitch_deg=st.floats(-15.0, 15.0))
def test_depth_noise_degrades_the_estimate_gracefully(
    seed: int, noise: float, pitch_deg: float
) -> None:
    """sigma = c z^2 with c <= 0.1 (4 mm at 0.2 m): |error| <= 0.1 + 30 c deg, 0.2 + 30 c mm."""
    rng = np.random.default_rng(seed)
    grasp = in_hand_cloud(rng=rng, noise=noise)
    lift = in_hand_cloud(rng=rng, noise=noise, pitch_rad=math.radians(pitch_deg), slip_m=0.005)
    r = measure(grasp, lift)
    assert r.flag == ""
    assert abs(r.delta_theta_deg + pitch_deg) <= 0.1 + 30.0 * noise
    assert abs(r.delta_z_m + 0.005) <= 2e-4 + 0.03 * noise


finite_or_not = st.one_of(
    st.floats(-1.0, 1.0, width=32, allow_subnormal=False),
    st.sampled_from([math.nan, math.inf, -math.inf, float(np.float32(0.2)), 0.0]),
)


@st.composite
def degenerate_clouds(draw: st.DrawFn) -> np.ndarray:
    kind = draw(st.sampled_from(["random", "line", "point", "tiny"]))
    n = draw(st.integers(0, 400))
    if kind == "random":
        return draw(arrays(np.float32, (n, 3), elements=finite_or_not))
    if kind == "line":
        t = np.linspace(-0.05, 0.05, max(n, 1))
        return np.column_stack([t, 0.0 * t, 0.2 + 0.0 * t]).astype(np.float32)
    if kind == "point":
        return np.full((n, 3), 0.2, dtype=np.float32)
    return draw(
        arrays(
            np.float32,
            (min(n, 5), 3),
            elements=st.floats(0.0, 0.25, width=32, allow_subnormal=False),
        )
    )


@SETTINGS
@given(grasp=degenerate_clouds(), lift=degenerate_clouds(), literal=st.booleans())
def test_degenerate_inputs_give_flags_not_exceptions(
    grasp: np.ndarray, lift: np.ndarray, literal: bool
) -> None:
    params = StabilityParams(
        floor_frame="optical", split="literal" if literal else "per-phase", min_plane_points=3
    )
    r = measure(grasp, lift, params)
    assert r.flag in FLAGS
    if not r.measured:
        assert r.flag != ""
        assert math.isnan(r.theta_deg) and math.isnan(r.z_m)
    else:
        assert 0.0 <= r.theta_deg <= 90.0 and r.z_m >= 0.0
