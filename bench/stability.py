"""Trials per second of the stability replay against a naive open3d pipeline, same clouds.

Ours: ``measure_stability`` with the default parameters (ROI crop, then SOR with the grid
k-NN of comgrasp.analysis.stability.knn, then vectorized RANSAC with PCL's adaptive stop; the two
phases overlap on two threads).
Naive: the seed's order with open3d's building blocks on the whole cloud --
``remove_statistical_outlier(8, 3.0)`` on every finite point, the pass-through ROI,
``segment_plane(0.003, 3, 1000)``, PCA of the inliers -- and the same axis and metric code.
Both are timed in this run on the same clouds, after one warm-up pass each, in alternating
pairs (5 with --quick, 7 without; the median pair's ratio is reported).
Agreement: on trials with one face in view (|dtheta| <= 10 deg) the metrics of the two must
agree within 0.5 deg and 1 mm; that is about the naive pipeline's own spread between
open3d RANSAC seeds on these clouds (0.4 deg, 0.6 mm). On tilted trials (an object turned
in the hand, two faces in view) two RANSACs may fit different faces: those are counted and
their largest differences printed, not held to the tolerance. open3d is seeded (0).

Clouds: the sessions under datasets/fixtures/ when there are any, else synthesized
D415-like 424 x 240 organized clouds of a held bar's top face over a floor beyond the ROI,
depth noise sigma = 0.005 z^2, 3 % holes, 0.5 % flying pixels.

Usage: python bench/stability.py [--quick] [--trials N]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import open3d as o3d

from comgrasp import wellknown as wk
from comgrasp.analysis.stability import measure as st
from comgrasp.analysis.stability.clouds import finite_points, floor_mask, plane_normal, roi_mask
from comgrasp.dataset.stability_params import StabilityParams, stability_rng
from comgrasp.transforms import rpy_matrix

W, H = 424, 240
FX, FY, CX, CY = 333.0, 330.0, 211.5, 119.5
TOL_THETA_DEG = 0.5
TOL_Z_M = 1e-3
#: trials whose |dtheta| exceeds this show two faces; the agreement check leaves them out
ONE_FACE_DTHETA_DEG = 10.0
FIXTURES = Path(__file__).resolve().parents[1] / "datasets" / "fixtures"

#: grasp cloud, lift cloud, tcp_from_camera at grasp and lift, base_from_camera at grasp and
#: lift (None for synthetic clouds, which use the optical-frame floor test)
Trial = tuple[
    npt.NDArray[np.float32],
    npt.NDArray[np.float32],
    np.ndarray,
    np.ndarray,
    np.ndarray | None,
    np.ndarray | None,
]


def _mount() -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rpy_matrix(0.0, 0.0, 0.0)
    m[:3, 3] = (0.0, 0.03, -0.21)
    return m


def _cloud(rng: np.random.Generator, pitch_rad: float, slip_m: float) -> npt.NDArray[np.float32]:
    cam_tcp = np.linalg.inv(_mount())
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    r, t = cam_tcp[:3, :3], cam_tcp[:3, 3]
    origin = r @ (ry @ np.array([0.0, 0.0, -0.01 + slip_m])) + t
    ex, ey, n = (r @ (ry @ v) for v in np.eye(3))
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d = np.stack([(u - CX) / FX, (v - CY) / FY, np.ones_like(u)], axis=-1)
    depth = (origin @ n) / (d @ n)
    q = d * depth[..., None] - origin
    hit = (np.abs(q @ ex) <= 0.09) & (np.abs(q @ ey) <= 0.018) & (depth > 0)
    floor = 0.42 + 0.05 * (v / H)  # a tilted floor beyond z_max
    z = np.where(hit, depth, floor)
    z = z + 0.005 * z * z * rng.standard_normal(z.shape)
    flying = rng.random(z.shape) < 0.005
    z[flying] = rng.uniform(0.16, 0.5, int(flying.sum()))
    z[z < 0.16] = np.nan
    z[rng.random(z.shape) < 0.03] = np.nan
    return np.asarray(d * z[..., None], dtype=np.float32)


def synthesize(n: int) -> list[Trial]:
    """n trials with pitches and slips like the seed's (most stable, some pitching/slipping)."""
    rng = np.random.default_rng(2024)
    mount = _mount()
    trials: list[Trial] = []
    for _ in range(n):
        pitch = math.radians(float(rng.choice([0.0, 2.0, 8.0, 15.0])) * float(rng.choice([-1, 1])))
        slip = float(rng.choice([0.0, 0.002, 0.01]))
        trials.append((_cloud(rng, 0.0, 0.0), _cloud(rng, pitch, slip), mount, mount, None, None))
    return trials


def fixture_trials(limit: int) -> tuple[list[Trial], StabilityParams | None]:
    """Grasp/lift clouds and TF of the fixture sessions, and their recorded parameters."""
    if not FIXTURES.is_dir() or not any(FIXTURES.iterdir()):
        return [], None
    from comgrasp.dataset.session import open_sessions

    out: list[Trial] = []
    params: StabilityParams | None = None
    for session in open_sessions([FIXTURES]):
        params = params or StabilityParams.from_dict(session.config.get("stability"))
        # trials measured online (a held object in view): the naive pipeline needs a plane
        measured = session.trials.filter(
            (session.trials["flag"] == "") & session.trials["is_valid"].fill_null(False)
        )
        for trial in measured["trial"].to_list():
            try:
                g = session.cloud_message(trial, "grasp")
                li = session.cloud_message(trial, "lift")
                frame = g.frame_id or wk.FRAME_IN_HAND_OPTICAL
                tg = session.tf(wk.FRAME_TCP, frame, g.stamp_ns, trial=trial)
                tl = session.tf(wk.FRAME_TCP, li.frame_id or frame, li.stamp_ns, trial=trial)
                bg = session.tf(wk.FRAME_BASE, frame, g.stamp_ns, trial=trial)
                bl = session.tf(wk.FRAME_BASE, li.frame_id or frame, li.stamp_ns, trial=trial)
            except Exception:
                continue
            out.append((g.points, li.points, tg, tl, bg, bl))
            if len(out) >= limit:
                return out, params
    return out, params


def naive_measure(trial: Trial, p: StabilityParams) -> tuple[float, float]:
    """The seed's order with open3d: SOR on the whole cloud, ROI, segment_plane, PCA."""
    grasp, lift, t_grasp, t_lift, b_grasp, b_lift = trial
    axes = []
    for points, tcp_cam, base_cam in ((grasp, t_grasp, b_grasp), (lift, t_lift, b_lift)):
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(finite_points(points)))
        pcd, _ = pcd.remove_statistical_outlier(nb_neighbors=p.sor_k, std_ratio=p.sor_std)
        pts = np.asarray(pcd.points)
        pts = pts[
            roi_mask(
                pts,
                xy_m=p.roi_xy_m,
                z_min_m=p.roi_z_min_m,
                z_max_m=p.roi_z_max_m,
                floor_z_m=0.0 if base_cam is not None else p.floor_z_m,
            )
        ]
        if base_cam is not None:  # the recorded floor test in link_base, as ours applies it
            pts = pts[floor_mask(pts, base_cam, p.floor_z_m)]
        roi = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        _, inliers = roi.segment_plane(p.ransac_threshold_m, 3, p.ransac_iterations)
        centroid, normal = plane_normal(pts[np.asarray(inliers)])
        r = tcp_cam[:3, :3]
        u = r.T @ np.array([1.0, 0.0, 0.0])
        a = u - (u @ normal) * normal
        a /= np.linalg.norm(a)
        start = r @ (centroid - p.axis_half_length_m * a) + tcp_cam[:3, 3]
        pitch = st.pitch_deg_of_rotation(st.axis_pose_rotation(r @ a))
        axes.append((start, pitch))
    (g0, pg), (l0, pl) = axes
    dtheta = min(math.pi / 2, max(-math.pi / 2, math.radians(pl - pg)))
    dz = g0[2] - (-math.sin(dtheta) * l0[0] + math.cos(dtheta) * l0[2])
    return math.degrees(dtheta), float(dz)


def _time(fn: Any) -> float:
    """Seconds one call of ``fn`` takes."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print figures and, last, one JSON line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few trials (< 30 s)")
    parser.add_argument("--trials", type=int, default=None)
    args = parser.parse_args(argv)
    n = args.trials or (6 if args.quick else 30)
    repeats = 5 if args.quick else 7
    trials, recorded = fixture_trials(n)
    source = "fixtures"
    if not trials:
        trials, source = synthesize(n), "synthetic"
    params = recorded or StabilityParams()
    seed_order = replace(params, sor_scope="cloud")

    def ours(p: StabilityParams) -> list[st.StabilityResult]:
        return [
            st.measure_stability(
                g,
                li,
                tcp_from_camera_grasp=tg,
                tcp_from_camera_lift=tl,
                params=p,
                rng=stability_rng(1, 0, i),
                base_from_camera_grasp=bg,
                base_from_camera_lift=bl,
            )
            for i, (g, li, tg, tl, bg, bl) in enumerate(trials)
        ]

    results: dict[str, Any] = {}

    def run_ours() -> None:
        results["ours"] = ours(params)

    def run_naive() -> None:
        o3d.utility.random.seed(0)  # segment_plane draws from open3d's global generator
        results["naive"] = [naive_measure(trial, params) for trial in trials]

    run_ours(), run_naive()  # warm-up: imports, thread pools, caches
    # this machine's speed drifts by 30 % within seconds: time the two in alternating pairs
    # and keep each pair's ratio; the median pair is reported, with the range
    pairs = [(_time(run_ours), _time(run_naive)) for _ in range(repeats)]
    pairs.sort(key=lambda pair: pair[1] / pair[0])
    t_ours, t_naive = pairs[len(pairs) // 2]
    ratios = [naive / mine for mine, naive in pairs]
    t_seed = _time(lambda: results.__setitem__("seed", ours(seed_order)))
    ours_m = [(r.delta_theta_deg, r.delta_z_m) for r in results["ours"]]
    seed_m = [(r.delta_theta_deg, r.delta_z_m) for r in results["seed"]]
    naive_m = results["naive"]
    one_face = [abs(a[0]) <= ONE_FACE_DTHETA_DEG for a in ours_m]
    diffs = [(abs(a[0] - b[0]), abs(a[1] - b[1])) for a, b in zip(ours_m, naive_m, strict=True)]
    d_theta = max((d[0] for d, ok in zip(diffs, one_face, strict=True) if ok), default=0.0)
    d_z = max((d[1] for d, ok in zip(diffs, one_face, strict=True) if ok), default=0.0)
    tilted = [d for d, ok in zip(diffs, one_face, strict=True) if not ok]
    d_theta_seed = max(abs(a[0] - b[0]) for a, b in zip(ours_m, seed_m, strict=True))
    flags = sorted({r.flag for r in results["ours"]})
    n_points = int(np.isfinite(trials[0][0]).all(axis=-1).sum())
    rate_ours, rate_naive, rate_seed = n / t_ours, n / t_naive, n / t_seed
    ratio = rate_ours / rate_naive
    print(f"clouds: {source}, {n} trials, {n_points} finite points in the first grasp cloud")
    print(f"ours (roi, then sor):  {rate_ours:8.2f} trials/s")
    print(f"ours (seed order):     {rate_seed:8.2f} trials/s")
    print(f"naive open3d:          {rate_naive:8.2f} trials/s")
    print(
        f"ratio ours / naive:    {ratio:8.2f}   (target >= 5; median of {len(pairs)} pairs, "
        f"{ratios[0]:.2f} to {ratios[-1]:.2f})"
    )
    print(f"one face in view: {sum(one_face)} trials")
    print(f"  max |dtheta ours - naive| = {d_theta:.4f} deg (tol {TOL_THETA_DEG})")
    print(f"  max |dz ours - naive|     = {d_z * 1000:.4f} mm (tol {TOL_Z_M * 1000})")
    if tilted:
        print(
            f"tilted (|dtheta| > {ONE_FACE_DTHETA_DEG:g} deg): {len(tilted)} trials, max "
            f"|dtheta diff| {max(d[0] for d in tilted):.3f} deg, "
            f"|dz diff| {max(d[1] for d in tilted) * 1000:.3f} mm"
        )
    print(f"max |dtheta roi - seed order| = {d_theta_seed:.4f} deg; flags {flags}")
    within = d_theta <= TOL_THETA_DEG and d_z <= TOL_Z_M
    record = {
        "bench": "stability",
        "ratio": round(ratio, 3),
        "ratio_range": [round(ratios[0], 3), round(ratios[-1], 3)],
        "target": 5.0,
        "trials_per_s": round(rate_ours, 2),
        "naive_trials_per_s": round(rate_naive, 2),
        "seed_order_trials_per_s": round(rate_seed, 2),
        "max_abs_dtheta_deg": round(d_theta, 5),
        "max_abs_dz_m": round(d_z, 7),
        "within_tolerance": within,
        "one_face_trials": sum(one_face),
        "tilted_trials": len(tilted),
        "trials": n,
        "clouds": source,
    }
    print(json.dumps(record))
    return 0


if __name__ == "__main__":
    sys.exit(main())
