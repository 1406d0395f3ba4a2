"""Benchmark: detections per second, pruned order vs the seed's literal order, same scenes.

The literal order runs all three matching stages (OBB, ICP, FPFH + RANSAC + ICP) on every
database object; the pruned order drops objects whose OBB extents cannot match and runs the
feature stage only when ICP settles nothing. Scenes are raycast with the twin's D455 model
(one or two objects on the table); the database is the bench shapes plus one mesh per geometry
of the twin's catalogue. The recorded scene clouds of the fixture sessions
(datasets/fixtures/, with their recorded TF and ground-truth poses) are added when present.
Both orders must reach the same decisions.

Last line: {"bench": "perception", "ratio": ..., "target": 3, "same_decisions": ...}.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
import trimesh

from comgrasp.analysis.perception.fit import (
    Detection,
    build_object_database,
    detect_objects,
    pose_error,
)
from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.sim.camera import look_at, render_depth_cloud
from comgrasp.sim.objects import box_mesh, prism_mesh
from comgrasp.sim.realsense import scene_d455
from comgrasp.transforms import rpy_matrix


def bench_objects() -> dict[str, trimesh.Trimesh]:
    """Bench shapes, plus one mesh per geometry of the twin's catalogue when it is there."""
    tee = [(0, -0.015), (0.15, -0.015), (0.15, -0.06), (0.18, -0.06), (0.18, 0.06)]
    tee += [(0.15, 0.06), (0.15, 0.015), (0, 0.015)]
    ell = [(0, 0), (0.16, 0), (0.16, 0.03), (0.03, 0.03), (0.03, 0.11), (0, 0.11)]
    objects = {
        "bench_bar": box_mesh(0.20, 0.04, 0.03),
        "bench_block": box_mesh(0.08, 0.06, 0.05),
        "bench_tee": prism_mesh([(0, -0.015, 0.15, 0.015), (0.15, -0.06, 0.18, 0.06)], tee, 0.03),
        "bench_ell": prism_mesh([(0, 0, 0.16, 0.03), (0, 0.03, 0.03, 0.11)], ell, 0.03),
    }
    try:
        from comgrasp.sim.objects import catalogue
    except ImportError:
        return objects
    for spec in catalogue().values():
        objects.setdefault(spec.geometry_id or spec.object_id, spec.mesh)
    return objects


def _pose(x: float, y: float, yaw_deg: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rpy_matrix(0.0, 0.0, math.radians(yaw_deg))
    m[:3, 3] = (x, y, 0.0)
    return m


Scene = tuple[np.ndarray, np.ndarray, list[tuple[str, np.ndarray]]]


def make_scenes(objects: dict[str, trimesh.Trimesh], count: int, seed: int) -> list[Scene]:
    """``count`` clouds with one or two objects at random yaws; deterministic in ``seed``."""
    rng = np.random.default_rng(seed)
    table = trimesh.creation.box((1.4, 1.4, 0.02))
    table.apply_translation((0.45, 0.0, -0.01))
    ids = sorted(objects)
    scenes: list[Scene] = []
    for index in range(count):
        elev = math.radians(rng.uniform(45.0, 65.0))
        dist = rng.uniform(0.7, 0.85)
        eye = (0.45 - dist * math.cos(elev), 0.0, dist * math.sin(elev))
        base_from_camera = look_at(eye, (0.45, 0.0, 0.0))
        chosen = rng.choice(len(ids), size=1 + index % 2, replace=False)
        placed = [(table, np.eye(4))]
        truth: list[tuple[str, np.ndarray]] = []
        spots = [(0.45, 0.0)] if len(chosen) == 1 else [(0.36, -0.15), (0.54, 0.15)]
        for (x, y), k in zip(spots, chosen, strict=True):  # 0.35 m apart: never touching
            truth.append((ids[int(k)], _pose(x, y, rng.uniform(0.0, 360.0))))
            placed.append((objects[truth[-1][0]], truth[-1][1]))
        cloud = render_depth_cloud(scene_d455(), base_from_camera, placed, rng)
        scenes.append((cloud, base_from_camera, truth))
    return scenes


FIXTURES = Path(__file__).resolve().parents[1] / "datasets" / "fixtures"


def fixture_scenes(root: Path = FIXTURES) -> list[Scene]:
    """The recorded scene cloud of each fixture episode, its TF and its ground truth."""
    from comgrasp import wellknown as wk
    from comgrasp.dataset.session import open_sessions
    from comgrasp.transforms import matrix_from_tq

    if not root.is_dir():
        return []
    scenes: list[Scene] = []
    for session in open_sessions([root]):
        geometry = str(session.metadata.get(wk.METADATA_OBJECT, {}).get("geometry_id", ""))
        trials = session.trials.sort("trial")
        firsts = trials.group_by("episode", maintain_order=True).first()["trial"].to_list()
        for trial in firsts:
            cloud = session.cloud_message(trial, "scene")
            camera = session.tf("link_base", wk.FRAME_SCENE_OPTICAL, cloud.stamp_ns, trial=trial)
            msg = next(m for _, _, m in session.messages(trial, [wk.TOPIC_OBJECT_POSE_TRUE]))
            p, q = msg.pose.position, msg.pose.orientation  # type: ignore[attr-defined]
            truth = matrix_from_tq((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
            scenes.append((cloud.points, camera, [(geometry, truth)]))
    return scenes


def main() -> None:
    """Time both orders on the same scenes and print the ratio."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="few scenes, < 30 s")
    args = parser.parse_args()
    params = PerceptionParams()
    objects = bench_objects()
    database = build_object_database(objects, params=params, rng=np.random.default_rng(0))
    scenes = make_scenes(objects, 4 if args.quick else 12, seed=42) + fixture_scenes()
    n_fixture = len(scenes) - (4 if args.quick else 12)
    results: dict[str, list[list[Detection]]] = {"literal": [], "pruned": []}
    seconds = {"literal": 0.0, "pruned": 0.0}
    # Interleaved per scene, so a change in machine load hits both orders alike.
    for index, (cloud, base_from_camera, _) in enumerate(scenes):
        for order in ("literal", "pruned"):
            start = time.perf_counter()
            dets = detect_objects(
                cloud,
                base_from_camera=base_from_camera,
                database=database,
                params=params,
                rng=np.random.default_rng([7, index]),
                order=order,
            )
            seconds[order] += time.perf_counter() - start
            results[order].append(dets)
    n_det = sum(len(d) for d in results["pruned"])
    rates = {order: n_det / seconds[order] for order in seconds}
    same = all(
        [d.decision for d in a] == [d.decision for d in b]
        for a, b in zip(results["literal"], results["pruned"], strict=True)
    )
    found = sum(d.found for dets in results["pruned"] for d in dets)
    symmetries = {m.object_id: m.symmetries for m in database}
    errors = []  # (translation m, rotation deg) of found detections against ground truth
    correct = 0
    for dets, (_, _, truth) in zip(results["pruned"], scenes, strict=True):
        for det in dets:
            estimate = det.base_from_object
            if estimate is None or not det.found:
                continue
            true_id, true_pose = min(
                truth, key=lambda t: float(np.linalg.norm(t[1][:2, 3] - estimate[:2, 3]))
            )
            correct += det.object_id == true_id
            errors.append(pose_error(estimate, true_pose, symmetries[true_id]))
    max_t_mm = 1000.0 * max((e[0] for e in errors), default=0.0)
    max_r_deg = max((e[1] for e in errors), default=0.0)
    print(f"database: {len(database)} objects; scenes: {len(scenes)} ({n_fixture} recorded)")
    print(f"detections: {n_det}")
    print(f"found: {found} ({correct} right object); same decisions: {same}")
    print(f"pose error of found detections: max {max_t_mm:.2f} mm, {max_r_deg:.2f} deg")
    for order in ("literal", "pruned"):
        print(f"{order:8s} {seconds[order]:7.2f} s  {rates[order]:6.2f} detections/s")
    ratio = rates["pruned"] / rates["literal"]
    print(
        json.dumps(
            {
                "bench": "perception",
                "ratio": round(ratio, 3),
                "target": 3,
                "same_decisions": same,
                "detections": n_det,
                "found": found,
                "correct": correct,
                "max_translation_error_mm": round(max_t_mm, 3),
                "max_rotation_error_deg": round(max_r_deg, 3),
                "database_objects": len(database),
                "recorded_scenes": n_fixture,
                "pruned_per_s": round(rates["pruned"], 3),
                "literal_per_s": round(rates["literal"], 3),
            }
        )
    )


if __name__ == "__main__":
    main()
