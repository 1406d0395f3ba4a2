"""A rehearsal of the real cell without hardware: RealSense recordings of the twin and a lab file.

The scene D455 and the in-hand D415 are rendered by the twin's raycaster at the cameras'
intrinsics (a bar on the table at the default placement; in hand at a grasp of its centre and
10 cm higher), turned into uint16 depth counts and recorded through ``pyrealsense2``'s own
``software_device`` + ``recorder``. The lab file names these recordings instead of serial
numbers and carries the twin's camera mounts as its calibrations, so the fake arm and the
played-back cameras see one consistent cell. Shared by the tests and ``bench/lab_cell.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from comgrasp.grasping.candidates import candidate_matrix
from comgrasp.grasping.validation import plan_candidates
from comgrasp.lab.depth_cloud import DepthIntrinsics
from comgrasp.lab.recording_writer import depth_counts, write_recording
from comgrasp.robot import kinematics as kin
from comgrasp.robot.gripper import GripperGeometry
from comgrasp.sim.camera import grasp_scene_meshes, render_frame
from comgrasp.sim.objects import get_object
from comgrasp.sim.realsense import CameraModel, realsense
from comgrasp.transforms import tq_from_matrix

OBJECT = "bar_a_center"
IN_HAND = realsense("D415", 424, 240, clip_distance_m=0.30)
SCENE = realsense("D455", 424, 240)
#: The in-hand pitch at lift of the rehearsal's trials lies in +-this (seeded per trial).
MAX_PITCH_DEG = 8.0


def intrinsics_of_model(camera: CameraModel) -> DepthIntrinsics:
    """The twin camera's pinhole as a stream would report it."""
    return DepthIntrinsics(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)


@dataclass(frozen=True)
class Rehearsal:
    """The files of one rehearsal and the twin's clouds they were made from."""

    lab_file: Path
    in_hand: Path
    scene: Path
    scene_points: np.ndarray
    in_hand_points: tuple[np.ndarray, ...]


def scene_frame(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The twin's D455 cloud and colour of the bar at the default placement."""
    spec = get_object(OBJECT)
    meshes, colours = grasp_scene_meshes(spec.mesh, kin.default_placement())
    frame = render_frame(
        SCENE, kin.world_from_d455(), meshes, np.random.default_rng([seed, 1]), colours=colours
    )
    assert frame.rgb is not None
    return frame.points, frame.rgb


def in_hand_frames(n_trials: int, seed: int = 0) -> list[np.ndarray]:
    """Grasp and lift clouds of the D415 for ``n_trials`` (a grasp of the bar's centre)."""
    spec = get_object(OBJECT)
    placement = kin.default_placement()
    checks = plan_candidates(
        "major-axis",
        np.asarray(spec.mesh.vertices, dtype=np.float64),
        np.asarray(spec.mesh.faces, dtype=np.int64),
        placement,
        rng=np.random.default_rng(0),
        gripper=GripperGeometry(),
    )
    grasp = candidate_matrix(checks[len(checks) // 2].candidate.grasp)
    width = float(min(spec.mesh.extents))
    frames = []
    for trial in range(n_trials):
        rng = np.random.default_rng([seed, 2, trial])
        # in hand the bar turns about the grasp line (link_tcp y) by a few degrees at lift
        pitch = math.radians(float(rng.uniform(0.0, 2.0 * MAX_PITCH_DEG)) - MAX_PITCH_DEG)
        turn = np.eye(4)
        turn[[0, 0, 2, 2], [0, 2, 0, 2]] = [
            math.cos(pitch),
            math.sin(pitch),
            -math.sin(pitch),
            math.cos(pitch),
        ]
        for lift_m in (0.0, 0.10):
            tcp = grasp.copy()
            tcp[2, 3] += lift_m
            obj = placement.copy()
            if lift_m:
                obj = tcp @ turn @ np.linalg.inv(grasp) @ placement
            meshes, _ = grasp_scene_meshes(
                spec.mesh, obj, gripper=GripperGeometry(), base_from_tcp=tcp, opening_m=width
            )
            frames.append(render_frame(IN_HAND, tcp @ kin.tcp_from_d415(), meshes, rng).points)
    return frames


def _calibration(matrix: np.ndarray, source: str) -> dict[str, object]:
    t, q = tq_from_matrix(matrix)
    return {"translation": list(t), "rotation_xyzw": list(q), "source": source}


def lab_document(in_hand: str, scene: str, *, trials: int, validate: int) -> dict[str, object]:
    """A lab file whose cameras are the recordings and calibrations the twin's mounts."""
    return {
        "arm": {"address": "192.168.1.208", "joint_speed_deg_s": 20, "tcp_speed_mm_s": 50},
        "gripper": {"open_pos": 850, "closed_pos": 0},
        "cameras": {
            "in_hand": {"recording": in_hand, "width": 424, "height": 240},
            "scene": {"recording": scene, "width": 424, "height": 240, "colour": True},
        },
        "calibration": {
            "hand_eye": _calibration(kin.tcp_from_d415(), "twin mount (rehearsal)"),
            "scene_camera": _calibration(kin.world_from_d455(), "twin mount (rehearsal)"),
        },
        "object": OBJECT,
        "session": {"seed": 0, "trials": trials, "validate": validate},
        "operator": {"replaces_object": False},
    }


def make_rehearsal(
    folder: Path, *, trials: int = 3, validate: int = 1, recorded_trials: int | None = None
) -> Rehearsal:
    """Write the recordings and the lab file into ``folder`` (in-hand frames for
    ``recorded_trials`` trials, by default all of them)."""
    folder.mkdir(parents=True, exist_ok=True)
    scene_points, scene_rgb = scene_frame()
    in_hand = in_hand_frames(trials + validate if recorded_trials is None else recorded_trials)
    scene_path, in_hand_path = folder / "scene.db3", folder / "in_hand.db3"
    write_recording(
        scene_path,
        [depth_counts(scene_points, SCENE.depth_unit_m)],
        intrinsics_of_model(SCENE),
        serial="000000000455",
        name="Intel RealSense D455",
        colour_frames=[scene_rgb],
    )
    write_recording(
        in_hand_path,
        [depth_counts(p, IN_HAND.depth_unit_m) for p in in_hand],
        intrinsics_of_model(IN_HAND),
        serial="000000000415",
    )
    lab_file = folder / "lab.yaml"
    document = lab_document(in_hand_path.name, scene_path.name, trials=trials, validate=validate)
    lab_file.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    return Rehearsal(lab_file, in_hand_path, scene_path, scene_points, tuple(in_hand))
