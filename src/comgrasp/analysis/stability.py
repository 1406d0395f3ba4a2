"""In-hand grasp stability from the grasp and lift clouds (seed file 000_9de0d789c8269500.txt,
sections 4.3 and 4.4.3): one pure function shared by the twin's online loop and the replay.

Per phase: NaN removal, statistical outlier removal, pass-through ROI, RANSAC plane, PCA
centroid and normal (n_z >= 0), the gripper x-axis projected on the plane, an axis segment
of half-length L; in link_tcp the pitch of each axis pose (angle-axis, then RPY), and
dtheta = clip(pitch_lift - pitch_grasp, +-90 deg), dz = (g0 - R_y(dtheta) l0) . z.
The online centroid low-pass (alpha 0.4) acts across repeated acquisitions of a phase; with
one acquisition per phase, as recorded, it is the identity and is therefore not applied.
See docs/stability.md for the two readings of the seed's lift/grasp split and the flags.
"""

from __future__ import annotations

import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from comgrasp.analysis.stability.clouds import (
    FloatArray,
    as_point_rows,
    canonical_permutation,
    fit_plane_ransac,
    floor_mask,
    pca,
    plane_distances,
    plane_normal,
    roi_mask,
    statistical_outlier_mask,
)
from comgrasp.dataset.stability_params import (
    ESTIMATOR_CONSISTENT,
    FLOOR_FRAME_BASE,
    SOR_SCOPE_ROI,
    SPLIT_PER_PHASE,
    STREAM_STABILITY,
    StabilityParams,
    stability_rng,
)
from comgrasp.numerics import dot, matvec

Vec3 = tuple[float, float, float]
_NAN3: Final[Vec3] = (math.nan, math.nan, math.nan)

# Flags: why a trial (or one phase of it) could not be measured ------------------------------
FLAG_EMPTY_CLOUD: Final = "empty_cloud"  # the cloud has no points at all
FLAG_ALL_NAN: Final = "all_nan"  # every point is a hole
FLAG_TOO_FEW_POINTS: Final = "too_few_points"  # < min_plane_points after SOR and ROI
FLAG_NO_PLANE: Final = "no_plane"  # RANSAC found no plane with >= min_plane_points inliers
FLAG_DEGENERATE_AXIS: Final = "degenerate_axis"  # gripper x-axis parallel to the plane normal
FLAG_MISSING_TF: Final = "missing_tf"  # replay: no tcp_from_camera at the cloud's stamp
FLAG_MISSING_CLOUD: Final = "missing_cloud"  # replay: the trial file lacks a phase's cloud
FLAG_UNREADABLE: Final = "unreadable"  # replay: the trial file could not be read
FLAG_OBJECT_ABSENT: Final = "object_absent"  # n_lift < min_lift_points
FLAG_NOT_EXECUTED: Final = "not_executed"  # an invalid candidate: nothing was grasped
# A held object's plane fit that cannot be trusted (docs/stability.md, "Wrong faces"):
FLAG_AMBIGUOUS_PLANE: Final = "ambiguous_plane"  # a second face of comparable support
FLAG_INCONSISTENT_FACE: Final = "inconsistent_face"  # no turn about the grasp line explains it
# Measured, but one phase's cloud stood in for the other ("the other is reused", seed 4.3).
FLAG_GRASP_REUSED: Final = "grasp_reused"  # grasp axis computed from the lift cloud
FLAG_LIFT_REUSED: Final = "lift_reused"  # lift axis computed from the grasp cloud

#: Flags whose metrics are NaN (the trial could not be measured).
UNMEASURED_FLAGS: Final = (
    FLAG_EMPTY_CLOUD,
    FLAG_ALL_NAN,
    FLAG_TOO_FEW_POINTS,
    FLAG_NO_PLANE,
    FLAG_DEGENERATE_AXIS,
    FLAG_MISSING_TF,
    FLAG_MISSING_CLOUD,
    FLAG_UNREADABLE,
    FLAG_OBJECT_ABSENT,
    FLAG_NOT_EXECUTED,
    FLAG_AMBIGUOUS_PLANE,
    FLAG_INCONSISTENT_FACE,
)
#: Flags of a trial that could not be trusted although the object was in the hand.
UNTRUSTED_FACE_FLAGS: Final = (FLAG_AMBIGUOUS_PLANE, FLAG_INCONSISTENT_FACE)
#: Every flag a result may carry ("" = measured with each phase's own cloud).
FLAGS: Final = ("", *UNMEASURED_FLAGS, FLAG_GRASP_REUSED, FLAG_LIFT_REUSED)


@dataclass(frozen=True)
class StabilityResult:
    """Stability metrics of one trial; NaN metrics and a non-empty ``flag`` when unmeasured.

    Axes are in link_tcp (m); normals in the in-hand optical frame; pitches in degrees.
    ``n_lift`` counts the lift cloud's plane inliers after NaN removal, SOR and ROI.
    """

    delta_theta_deg: float
    delta_z_m: float
    theta_deg: float
    z_m: float
    n_lift: int
    flag: str
    grasp_axis_start: Vec3 = _NAN3
    grasp_axis_end: Vec3 = _NAN3
    lift_axis_start: Vec3 = _NAN3
    lift_axis_end: Vec3 = _NAN3
    grasp_pitch_deg: float = math.nan
    lift_pitch_deg: float = math.nan
    grasp_normal: Vec3 = _NAN3
    lift_normal: Vec3 = _NAN3
    n_grasp: int = 0
    grasp_flag: str = ""
    lift_flag: str = ""

    def __post_init__(self) -> None:
        for name in ("flag", "grasp_flag", "lift_flag"):
            if getattr(self, name) not in FLAGS:
                msg = f"{name} must be one of {list(FLAGS)}, got {getattr(self, name)!r}"
                raise ValueError(msg)
        if self.n_lift < 0 or self.n_grasp < 0:
            msg = f"point counts must be >= 0, got n_lift={self.n_lift}, n_grasp={self.n_grasp}"
            raise ValueError(msg)

    @property
    def measured(self) -> bool:
        """True when the metrics are finite numbers."""
        return math.isfinite(self.delta_theta_deg) and math.isfinite(self.delta_z_m)


def unmeasured(
    flag: str,
    *,
    n_lift: int = 0,
    n_grasp: int = 0,
    grasp_flag: str = "",
    lift_flag: str = "",
) -> StabilityResult:
    """The result of a trial that could not be measured, e.g. ``unmeasured("missing_tf")``."""
    return StabilityResult(
        math.nan,
        math.nan,
        math.nan,
        math.nan,
        n_lift,
        flag,
        n_grasp=n_grasp,
        grasp_flag=grasp_flag,
        lift_flag=lift_flag,
    )


# Phase clouds --------------------------------------------------------------------------------


@dataclass(frozen=True)
class _PhaseCloud:
    """Points of one phase (optical frame) with the flag saying why it is unusable ("" = ok)."""

    points: FloatArray
    flag: str
    #: Inliers of the further planes found in what the first plane left, in order.
    others: tuple[FloatArray, ...] = ()


def _outliers_removed(points: FloatArray, params: StabilityParams) -> FloatArray:
    """SOR's inliers in canonical order (the k-NN queries run in the points' own order)."""
    order = canonical_permutation(points)
    keep = statistical_outlier_mask(points, k=params.sor_k, std_ratio=params.sor_std, order=order)
    return points[order[keep[order]]]


def filtered_roi_points(
    points: npt.ArrayLike,
    params: StabilityParams,
    base_from_camera: FloatArray | None = None,
) -> tuple[FloatArray, str]:
    """NaN removal, SOR and ROI of one acquisition: (M, 3) float64 in canonical order, flag.

    With ``floor_frame = "link_base"`` the floor test needs ``base_from_camera``.
    """
    rows = as_point_rows(points)
    if len(rows) == 0:
        return rows, FLAG_EMPTY_CLOUD
    in_base = params.floor_frame == FLOOR_FRAME_BASE
    if in_base and base_from_camera is None:
        msg = "floor_frame 'link_base' needs base_from_camera (or set floor_frame=optical)"
        raise ValueError(msg)
    if not in_base and base_from_camera is not None:
        msg = "base_from_camera given with floor_frame 'optical', which would ignore it"
        raise ValueError(msg)
    roi = {
        "xy_m": params.roi_xy_m,
        "z_min_m": params.roi_z_min_m,
        "z_max_m": params.roi_z_max_m,
        "floor_z_m": 0.0 if in_base else params.floor_z_m,
    }

    def crop(candidates: FloatArray) -> FloatArray:
        mask = roi_mask(candidates, **roi)
        if in_base and base_from_camera is not None:
            mask &= floor_mask(candidates, base_from_camera, params.floor_z_m)
        return candidates[mask]

    if params.sor_scope == SOR_SCOPE_ROI:
        # NaN and inf fail every ROI comparison, so the crop is also the NaN removal.
        cropped = crop(rows)
        if len(cropped) == 0 and not np.isfinite(rows).all(axis=1).any():
            return cropped, FLAG_ALL_NAN
        rows = _outliers_removed(cropped, params)
    else:
        rows = rows[np.isfinite(rows).all(axis=1)]
        if len(rows) == 0:
            return rows, FLAG_ALL_NAN
        rows = _outliers_removed(rows, params)
        rows = crop(rows)
    if len(rows) < params.min_plane_points:
        return rows, FLAG_TOO_FEW_POINTS
    return rows, ""


def _split_plane(
    roi_points: FloatArray,
    params: StabilityParams,
    rng: np.random.Generator,
    probability: float | None = None,
) -> tuple[FloatArray, FloatArray, str]:
    """Inliers and non-inliers of the dominant plane, and a flag when there is none."""
    fit = fit_plane_ransac(
        roi_points,
        iterations=params.ransac_iterations,
        threshold_m=params.ransac_threshold_m,
        rng=rng,
        probability=params.ransac_probability if probability is None else probability,
    )
    if fit is None:
        empty = roi_points[:0]
        return empty, roi_points, FLAG_NO_PLANE
    mask = fit.inliers
    if params.refit_slab_m > 0.0:
        mask = refit_slab(roi_points, fit.coefficients, params.refit_slab_m)
    inliers = roi_points[mask]
    outliers = roi_points[~mask]
    if len(inliers) < params.min_plane_points:
        return inliers, outliers, FLAG_NO_PLANE
    return inliers, outliers, ""


def refit_slab(
    points: FloatArray, coefficients: tuple[float, float, float, float], slab_m: float
) -> npt.NDArray[np.bool_]:
    """Inliers of the plane refitted (least squares) to the points within ``slab_m`` of a
    first plane, selected again within ``slab_m`` of the refit: a face seen at a steep turn
    carries a fringe of edge points inside the 3 mm slab that tilts the first plane."""
    # elementwise sums and the 3 x 3 eigensolver of comgrasp.numerics (no BLAS or LAPACK):
    # the same bits on every CPU kind, like the rest of the measurement
    normal = np.asarray(coefficients[:3], dtype=np.float64)
    near = plane_distances(points, normal, float(coefficients[3])) <= slab_m
    if np.count_nonzero(near) < 3:
        return near
    centre, _, vectors = pca(points[near])
    refit = np.ascontiguousarray(vectors[:, 0])
    return np.asarray(plane_distances(points, refit, -dot(centre, refit)) <= slab_m, dtype=np.bool_)


def _phase_plane(
    points: npt.ArrayLike,
    params: StabilityParams,
    base_from_camera: FloatArray | None,
    rng: np.random.Generator,
) -> _PhaseCloud:
    """One phase of the per-phase reading: its ROI, its dominant plane's inliers, and the
    further planes of what is left (one for the seed's estimator, to see an ambiguous fit;
    two for ``consistent``), found with a child generator so the first plane's draws are the
    seed's own."""
    roi, flag = filtered_roi_points(points, params, base_from_camera)
    if flag:
        return _PhaseCloud(roi[:0], flag)
    consistent = params.estimator == ESTIMATOR_CONSISTENT
    probability = 1.0 if consistent else None
    cloud, rest, flag = _split_plane(roi, params, rng, probability)
    if flag:
        return _PhaseCloud(cloud, flag)
    others: list[FloatArray] = []
    child = rng.spawn(1)[0]
    for _ in range(2 if consistent else 1):
        if len(rest) < params.min_plane_points:
            break
        inliers, rest, other_flag = _split_plane(rest, params, child, probability)
        if other_flag:
            break
        others.append(inliers)
    return _PhaseCloud(cloud, flag, tuple(others))


#: The grasp phase's worker thread, made on first use (see :func:`_phases_overlap`).
_PHASE_POOL: list[ThreadPoolExecutor] = []
_PHASE_POOL_LOCK = threading.Lock()


def _forget_phase_pool() -> None:
    """After fork: the parent's thread and lock state do not exist in the child."""
    global _PHASE_POOL_LOCK
    _PHASE_POOL_LOCK = threading.Lock()
    _PHASE_POOL.clear()


os.register_at_fork(after_in_child=_forget_phase_pool)


def _phase_pool() -> ThreadPoolExecutor:
    """One worker thread for the grasp phase of main-thread callers."""
    with _PHASE_POOL_LOCK:
        if not _PHASE_POOL:
            _PHASE_POOL.append(ThreadPoolExecutor(1, thread_name_prefix="comgrasp-phase"))
        return _PHASE_POOL[0]


def _phases_overlap() -> bool:
    """Overlap the two phases only for the main thread: callers that are threads already
    (a Dask worker's, a GUI's) keep their own parallelism and share no single phase thread."""
    return threading.current_thread() is threading.main_thread()


def _phase_clouds(
    grasp_points: npt.ArrayLike,
    lift_points: npt.ArrayLike,
    params: StabilityParams,
    rng: np.random.Generator,
    base_from_camera: tuple[FloatArray | None, FloatArray | None] = (None, None),
) -> tuple[_PhaseCloud, _PhaseCloud, bool]:
    """Grasp and lift phase clouds; the bool says whether both are in the lift camera pose."""
    grasp_rng, lift_rng = rng.spawn(2)
    if params.split == SPLIT_PER_PHASE:
        grasp_args = (grasp_points, params, base_from_camera[0], grasp_rng)
        if not _phases_overlap():
            grasp = _phase_plane(*grasp_args)
            return grasp, _phase_plane(lift_points, params, base_from_camera[1], lift_rng), False
        # the two phases share nothing: overlap them (numpy and the k-NN release the GIL)
        grasp_job = _phase_pool().submit(_phase_plane, *grasp_args)
        try:
            lift = _phase_plane(lift_points, params, base_from_camera[1], lift_rng)
        except BaseException:
            grasp_job.result()  # a failing grasp phase is reported first, as in sequence
            raise
        return grasp_job.result(), lift, False
    lift_roi, lift_flag = filtered_roi_points(lift_points, params, base_from_camera[1])
    # Literal reading: one ROI (the lift acquisition) split into plane inliers ("lift") and
    # non-inliers ("grasp"); both axes are then expressed with the lift's camera pose.
    if lift_flag:
        empty = lift_roi[:0]
        return _PhaseCloud(empty, lift_flag), _PhaseCloud(empty, lift_flag), True
    inliers, outliers, flag = _split_plane(lift_roi, params, lift_rng)
    grasp_flag = flag or ("" if len(outliers) >= params.min_plane_points else FLAG_TOO_FEW_POINTS)
    return _PhaseCloud(outliers, grasp_flag), _PhaseCloud(inliers, flag), True


# Axes and metrics ----------------------------------------------------------------------------


def _vec3(v: FloatArray) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def axis_pose_rotation(a_tcp: FloatArray) -> FloatArray:
    """Orientation of an axis pose (seed 4.3): angle-axis omega = a x (1,0,0), theta = acos(a.x).

    Degeneracies: theta ~ 0 gives the identity; theta ~ pi (a ~ -x) a half turn about z.
    """
    x = np.array([1.0, 0.0, 0.0])
    cos_t = min(1.0, max(-1.0, float(a_tcp[0])))
    theta = math.acos(cos_t)
    omega = np.cross(a_tcp, x)
    norm = float(math.sqrt(float(np.sum(omega * omega))))
    if norm < 1e-12:
        if cos_t > 0.0:
            return np.eye(3)
        return np.diag([-1.0, -1.0, 1.0])
    k = omega / norm
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    kk = np.outer(k, k)
    s, c = math.sin(theta), math.cos(theta)
    return np.asarray(c * np.eye(3) + s * kx + (1.0 - c) * kk, dtype=np.float64)


def pitch_deg_of_rotation(rotation: FloatArray) -> float:
    """Pitch of a rotation's RPY (tf2's getRPY convention), in degrees."""
    r20 = float(rotation[2, 0])
    if abs(r20) >= 1.0:
        return 90.0 if r20 < 0.0 else -90.0
    return math.degrees(-math.asin(r20))


@dataclass(frozen=True)
class _Axis:
    start_tcp: FloatArray
    end_tcp: FloatArray
    pitch_deg: float
    normal: FloatArray


def _axis(
    cloud: FloatArray, tcp_from_camera: FloatArray, x_tcp: FloatArray, half_length_m: float
) -> _Axis | None:
    """The phase's reference axis in link_tcp, or None when the projection degenerates."""
    centroid, normal = plane_normal(cloud)
    rotation = tcp_from_camera[:3, :3]
    translation = tcp_from_camera[:3, 3]
    u = matvec(rotation.T.copy(), x_tcp)  # gripper x-axis in the optical frame
    a_tilde = u - float(np.sum(u * normal)) * normal
    norm = math.sqrt(float(np.sum(a_tilde * a_tilde)))
    if norm < 1e-9:
        return None
    a = a_tilde / norm
    start = centroid - half_length_m * a
    end = centroid + half_length_m * a
    start_tcp = matvec(rotation, start) + translation
    end_tcp = matvec(rotation, end) + translation
    a_tcp = matvec(rotation, a)
    pitch = pitch_deg_of_rotation(axis_pose_rotation(a_tcp))
    return _Axis(start_tcp, end_tcp, pitch, normal)


@dataclass(frozen=True)
class _Face:
    """A candidate face: its inliers, its normal in link_tcp and its signed distance to the
    grasp line (the link_tcp y axis through the TCP), metres."""

    points: FloatArray
    normal_tcp: FloatArray
    offset_m: float
    #: The PCA normal in the optical frame (n_z >= 0).
    normal_camera: FloatArray


def _face(points: FloatArray, tcp_from_camera: FloatArray) -> _Face:
    centroid, normal = plane_normal(points)
    rotation, translation = tcp_from_camera[:3, :3], tcp_from_camera[:3, 3]
    n_tcp = matvec(rotation, normal)
    c_tcp = matvec(rotation, centroid) + translation
    return _Face(points, n_tcp, float(np.sum(n_tcp * c_tcp)), normal)


def _turn_explains(grasp: _Face, lift: _Face, params: StabilityParams) -> bool:
    """Whether a rigid turn about the grasp line (plus a slip within tolerance) can carry the
    grasp face onto the lift face: it keeps the normal's y component and, up to the slip, the
    face's distance to the line."""
    dy = abs(float(grasp.normal_tcp[1]) - float(lift.normal_tcp[1]))
    return dy <= params.face_normal_tolerance and (
        abs(lift.offset_m - grasp.offset_m) <= params.face_tolerance_m
    )


def _apart(a: _Face, b: _Face, params: StabilityParams) -> bool:
    """Two faces of comparable support whose normals differ: a real choice between them."""
    small, large = sorted((len(a.points), len(b.points)))
    cos = min(1.0, abs(float(np.sum(a.normal_tcp * b.normal_tcp))))
    angle = math.degrees(math.acos(cos))
    return small >= params.ambiguity_ratio * large and angle >= params.ambiguity_angle_deg


def _distance_change_m(a: _Face, b: _Face) -> float:
    """Change of the unsigned distance to the grasp line from face ``a`` to face ``b``.

    Unsigned because a face seen edge-on (an end face at right angles to the line of sight)
    shows the camera no side, so the sign of its PCA normal, and of its offset, is noise.
    """
    return abs(abs(b.offset_m) - abs(a.offset_m))


def _continues_rival(g_face: _Face, g_rival: _Face, chosen: _Face, params: StabilityParams) -> bool:
    """Whether the lift face continues another face of the grasp view at least as well as
    the measured grasp face: a second grasp face, ``ambiguity_angle_deg`` or more away, whose
    distance to the grasp line the lift face keeps within ``face_tolerance_m`` and no worse
    than the measured one's. A rigid turn keeps every face's distance, so the lift face is
    then as likely the image of that face turned by a different angle (near an object's end,
    top and end face lie at similar distances). The rival's support does not matter: the
    floor test and the view cut how much of a face the grasp view shows, not whether it is
    there."""
    cos = min(1.0, abs(float(np.sum(g_rival.normal_tcp * g_face.normal_tcp))))
    if math.degrees(math.acos(cos)) < params.ambiguity_angle_deg:
        return False
    dy = abs(abs(float(g_rival.normal_tcp[1])) - abs(float(chosen.normal_tcp[1])))
    rival_change = _distance_change_m(g_rival, chosen)
    return (
        dy <= params.face_normal_tolerance
        and rival_change <= params.face_tolerance_m
        and rival_change <= _distance_change_m(g_face, chosen)
    )


def _end_distance_m(face: _Face, tcp_from_camera: FloatArray, x_tcp: FloatArray) -> float:
    """Distance from the grasp line to the face's far edge along the seed's axis direction
    (the gripper x-axis projected on the face): where the object ends, if the view does not
    end first, an end face at right angles to this one would lie."""
    n = face.normal_tcp
    a = x_tcp - float(np.sum(x_tcp * n)) * n
    norm = math.sqrt(float(np.sum(a * a)))
    if norm < 1e-9:
        return math.inf
    a = a / norm
    rotation, translation = tcp_from_camera[:3, :3], tcp_from_camera[:3, 3]
    a_camera = matvec(rotation.T.copy(), a)
    along = np.sum(face.points * a_camera, axis=1) + float(np.sum(translation * a))
    return max(abs(float(along.max())), abs(float(along.min())))


def _continues_end(g_face: _Face, end_m: float, chosen: _Face, params: StabilityParams) -> bool:
    """Whether the lift face keeps the distance of the grasp face's far edge (an end face at
    right angles, seen or not) within ``face_tolerance_m`` and no worse than the grasp face's
    own: then a turn the other way, carrying the end face there, explains it as well. The end
    face is a rival at right angles, so ``ambiguity_angle_deg = 90`` (the checks off) skips it
    (a plane RANSAC finds is never exactly at right angles either)."""
    if params.ambiguity_angle_deg >= 90.0:
        return False
    change = abs(abs(chosen.offset_m) - end_m)
    return change <= params.face_tolerance_m and change <= _distance_change_m(g_face, chosen)


def _straddles(
    face: _Face, tcp_from_camera: FloatArray, x_tcp: FloatArray, params: StabilityParams
) -> bool:
    """Whether a face's inliers are two parallel strips (e.g. a top face and a notch floor
    below it) that one plane, tilted between them, straddles (docs/stability.md, "Two parallel
    strips"). The inliers are split at the widest gap of their positions along the seed's axis
    (the gripper x-axis projected on the plane: the direction whose slope is the pitch), each
    side keeping at least ``ambiguity_ratio`` of the other's support; each side gets its own
    plane. Flagged when the two sides are more parallel to each other than to the joint plane
    (one face bent at an edge is the opposite: the joint plane lies between two sides at an
    angle) and lie farther apart than ``ransac_threshold_m`` along their normal, so no single
    face of the slab can hold both. Two parts of one face (a view cut by a notch or a finger)
    are coplanar: their distance is the depth noise."""
    points = face.points
    n = len(points)
    if params.ambiguity_angle_deg >= 90.0 or n < 6:
        return False
    normal = face.normal_camera
    u = matvec(tcp_from_camera[:3, :3].T.copy(), x_tcp)  # gripper x-axis, optical frame
    a = u - float(np.sum(u * normal)) * normal
    a_norm = math.sqrt(float(np.sum(a * a)))
    if a_norm < 1e-9:
        return False
    a = a / a_norm
    along = points[:, 0] * a[0] + points[:, 1] * a[1] + points[:, 2] * a[2]
    ratio = params.ambiguity_ratio
    fewest = max(3, math.ceil(n * ratio / (1.0 + ratio)))
    if n - fewest < fewest:
        return False
    # sorted values only (the same whatever the sort's kind): the gap after the i-th
    # smallest position, i in [fewest, n - fewest], leaves each side >= fewest points
    ranked = np.sort(along)
    gaps = ranked[fewest : n - fewest + 1] - ranked[fewest - 1 : n - fewest]
    split = fewest + int(np.argmax(gaps))
    side = along < 0.5 * (float(ranked[split - 1]) + float(ranked[split]))
    if not 3 <= np.count_nonzero(side) <= n - 3:
        return False
    centre_a, _, vectors_a = pca(points[side])
    centre_b, _, vectors_b = pca(points[~side])
    normal_a = vectors_a[:, 0]
    normal_b = vectors_b[:, 0]
    if dot(normal_a, normal_b) < 0.0:
        normal_b = -normal_b
    between = min(1.0, abs(dot(normal_a, normal_b)))
    mean = normal_a + normal_b
    mean = mean / math.sqrt(float(np.sum(mean * mean)))
    tilt = min(1.0, abs(float(np.sum(mean * normal))))
    distance = abs(float(np.sum(mean * (centre_b - centre_a))))
    return distance > params.ransac_threshold_m and math.acos(between) < math.acos(tilt)


def _choose_faces(
    grasp: _PhaseCloud,
    lift: _PhaseCloud,
    t_grasp: FloatArray,
    t_lift: FloatArray,
    params: StabilityParams,
    x_tcp: FloatArray,
) -> tuple[FloatArray, FloatArray, str]:
    """The grasp and lift faces to measure, or the flag saying the fit cannot be trusted.

    The seed's estimator measures the dominant plane of each phase and only checks it;
    ``consistent`` measures the lift plane that a turn about the grasp line explains best.
    Ambiguous: a rival face of comparable support, apart in angle, that the geometry
    explains as well (so nothing tells the two apart), or a lift face that keeps the
    distance of another grasp face, or of the grasp face's far edge, at least as well as
    the grasp face's own (docs/stability.md, "Near an object's end"), or a grasp or lift
    plane that straddles two parallel strips (docs/stability.md, "Two parallel strips").
    """
    g_face = _face(grasp.points, t_grasp)
    candidates = [_face(p, t_lift) for p in (lift.points, *lift.others)]
    explained = [c for c in candidates if _turn_explains(g_face, c, params)]
    if params.estimator == ESTIMATOR_CONSISTENT:
        if not explained:
            return grasp.points, lift.points, FLAG_INCONSISTENT_FACE
        chosen = min(explained, key=lambda c: abs(c.offset_m - g_face.offset_m))
    else:
        chosen = candidates[0]
        if not any(c is chosen for c in explained):
            return grasp.points, lift.points, FLAG_INCONSISTENT_FACE
    for rival in explained:
        if rival is not chosen and _apart(rival, chosen, params):
            return grasp.points, chosen.points, FLAG_AMBIGUOUS_PLANE
    for other in grasp.others:
        g_rival = _face(other, t_grasp)
        if _apart(g_rival, g_face, params) and _turn_explains(g_rival, chosen, params):
            return grasp.points, chosen.points, FLAG_AMBIGUOUS_PLANE
        if _continues_rival(g_face, g_rival, chosen, params):
            return grasp.points, chosen.points, FLAG_AMBIGUOUS_PLANE
    if _continues_end(g_face, _end_distance_m(g_face, t_grasp, x_tcp), chosen, params):
        return grasp.points, chosen.points, FLAG_AMBIGUOUS_PLANE
    if _straddles(g_face, t_grasp, x_tcp, params) or _straddles(chosen, t_lift, x_tcp, params):
        return grasp.points, chosen.points, FLAG_AMBIGUOUS_PLANE
    return grasp.points, chosen.points, ""


def _check_transform(name: str, matrix: npt.ArrayLike) -> FloatArray:
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        msg = f"{name} must be a finite 4 x 4 matrix, got shape {m.shape}"
        raise ValueError(msg)
    return m


def measure_stability(
    grasp_points: npt.ArrayLike,
    lift_points: npt.ArrayLike,
    *,
    tcp_from_camera_grasp: npt.ArrayLike,
    tcp_from_camera_lift: npt.ArrayLike,
    params: StabilityParams,
    rng: np.random.Generator,
    tcp_x_axis_in_tcp: tuple[float, float, float] = (1.0, 0.0, 0.0),
    base_from_camera_grasp: npt.ArrayLike | None = None,
    base_from_camera_lift: npt.ArrayLike | None = None,
) -> StabilityResult:
    """Measure (dtheta, dz, Theta, Z, n_lift) of one trial from its two in-hand clouds.

    ``grasp_points``/``lift_points``: (H, W, 3) or (N, 3) in the in-hand optical frame, NaN
    holes. ``rng``: :func:`stability_rng` of the trial, so the replay draws the same RANSAC
    samples. ``base_from_camera_*``: the camera in ``link_base`` at each acquisition, for the
    floor test (``floor_frame = "link_base"``, the default); given with ``floor_frame =
    "optical"`` they would be ignored, so that raises. Degenerate clouds, an absent object
    and an untrusted face give a flagged result with NaN metrics, never an exception; bad
    arguments (wrong shapes, non-finite transforms, a missing or an ignored
    ``base_from_camera``) raise ValueError.
    """
    t_grasp = _check_transform("tcp_from_camera_grasp", tcp_from_camera_grasp)
    t_lift = _check_transform("tcp_from_camera_lift", tcp_from_camera_lift)
    x_tcp = np.asarray(tcp_x_axis_in_tcp, dtype=np.float64)
    x_norm = math.sqrt(float(np.sum(x_tcp * x_tcp))) if x_tcp.shape == (3,) else 0.0
    if not (math.isfinite(x_norm) and x_norm > 0.0):
        msg = f"tcp_x_axis_in_tcp must be a non-zero finite 3-vector, got {tcp_x_axis_in_tcp!r}"
        raise ValueError(msg)
    x_tcp = x_tcp / x_norm
    as_point_rows(grasp_points)  # shape/dtype check before any work
    as_point_rows(lift_points)
    needs_base = params.floor_frame == FLOOR_FRAME_BASE
    for name, given in (
        ("base_from_camera_grasp", base_from_camera_grasp),
        ("base_from_camera_lift", base_from_camera_lift),
    ):
        if needs_base and given is None:
            msg = f"floor_frame 'link_base' (the default) needs {name}"
            raise ValueError(msg)
        if not needs_base and given is not None:
            msg = f"{name} given with floor_frame 'optical', which would ignore it"
            raise ValueError(msg)

    floor = (
        None
        if base_from_camera_grasp is None
        else _check_transform("base_from_camera_grasp", base_from_camera_grasp),
        None
        if base_from_camera_lift is None
        else _check_transform("base_from_camera_lift", base_from_camera_lift),
    )
    grasp, lift, literal = _phase_clouds(grasp_points, lift_points, params, rng, floor)
    if literal:
        t_grasp = t_lift
    n_lift = len(lift.points) if not lift.flag else 0
    n_grasp = len(grasp.points) if not grasp.flag else 0
    absent = n_lift < params.min_lift_points

    flag = ""
    grasp_cloud, lift_cloud = grasp.points, lift.points
    if grasp.flag and lift.flag:
        flag = grasp.flag
    elif lift.flag:
        if absent:
            flag = FLAG_OBJECT_ABSENT
        else:
            lift_cloud, flag = grasp.points, FLAG_LIFT_REUSED
    elif grasp.flag:
        grasp_cloud, flag = lift.points, FLAG_GRASP_REUSED
    if absent and flag not in UNMEASURED_FLAGS:
        flag = FLAG_OBJECT_ABSENT
    if not flag and not literal:
        grasp_cloud, lift_cloud, flag = _choose_faces(grasp, lift, t_grasp, t_lift, params, x_tcp)
    if flag in UNMEASURED_FLAGS:
        # The lift cloud of an absent object may be a finger or noise: its numbers would look
        # measured, so none are given (docs/stability.md, "Flags").
        return unmeasured(
            flag, n_lift=n_lift, n_grasp=n_grasp, grasp_flag=grasp.flag, lift_flag=lift.flag
        )

    g_axis = _axis(grasp_cloud, t_grasp, x_tcp, params.axis_half_length_m)
    l_axis = _axis(lift_cloud, t_lift, x_tcp, params.axis_half_length_m)
    if g_axis is None or l_axis is None:
        return unmeasured(
            FLAG_DEGENERATE_AXIS,
            n_lift=n_lift,
            n_grasp=n_grasp,
            grasp_flag=grasp.flag,
            lift_flag=lift.flag,
        )
    half_pi = math.pi / 2.0
    dtheta_rad = min(half_pi, max(-half_pi, math.radians(l_axis.pitch_deg - g_axis.pitch_deg)))
    g0 = g_axis.start_tcp
    l0 = l_axis.start_tcp
    # z of R_y(dtheta) @ l0: -sin(dtheta) * l0_x + cos(dtheta) * l0_z
    rotated_l0_z = -math.sin(dtheta_rad) * float(l0[0]) + math.cos(dtheta_rad) * float(l0[2])
    dz_m = float(g0[2]) - rotated_l0_z
    to_deg = 180.0 / math.pi
    return StabilityResult(
        delta_theta_deg=dtheta_rad * to_deg,
        delta_z_m=dz_m,
        theta_deg=abs(dtheta_rad) * to_deg,
        z_m=abs(dz_m),
        n_lift=n_lift,
        flag=flag,
        grasp_axis_start=_vec3(g_axis.start_tcp),
        grasp_axis_end=_vec3(g_axis.end_tcp),
        lift_axis_start=_vec3(l_axis.start_tcp),
        lift_axis_end=_vec3(l_axis.end_tcp),
        grasp_pitch_deg=g_axis.pitch_deg,
        lift_pitch_deg=l_axis.pitch_deg,
        grasp_normal=_vec3(g_axis.normal),
        lift_normal=_vec3(l_axis.normal),
        n_grasp=n_grasp,
        grasp_flag=grasp.flag,
        lift_flag=lift.flag,
    )


__all__ = [
    "FLAGS",
    "FLAG_ALL_NAN",
    "FLAG_AMBIGUOUS_PLANE",
    "FLAG_DEGENERATE_AXIS",
    "FLAG_EMPTY_CLOUD",
    "FLAG_GRASP_REUSED",
    "FLAG_INCONSISTENT_FACE",
    "FLAG_LIFT_REUSED",
    "FLAG_MISSING_CLOUD",
    "FLAG_MISSING_TF",
    "FLAG_NOT_EXECUTED",
    "FLAG_NO_PLANE",
    "FLAG_OBJECT_ABSENT",
    "FLAG_TOO_FEW_POINTS",
    "FLAG_UNREADABLE",
    "STREAM_STABILITY",
    "UNMEASURED_FLAGS",
    "UNTRUSTED_FACE_FLAGS",
    "StabilityParams",
    "StabilityResult",
    "axis_pose_rotation",
    "filtered_roi_points",
    "measure_stability",
    "pitch_deg_of_rotation",
    "stability_rng",
    "unmeasured",
]
