"""Scene perception: known poses are recovered, bad scenes are reported, runs are repeatable.

Scenes are raycast with the twin's D455 model (z^2 depth noise, holes) from a camera 0.7-0.8 m
from the table, looking down at 40-60 degrees. Tolerances: translation < 5 mm and rotation
< 3 deg, modulo the object's symmetry.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh

from comgrasp.analysis.perception.fit import (
    STATUS_AMBIGUOUS,
    STATUS_FOUND,
    STATUS_NOT_FOUND,
    Detection,
    ObjectModel,
    build_object_database,
    detect_objects,
    pose_error,
)
from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.sim.camera import look_at, render_depth_cloud
from comgrasp.sim.objects import box_mesh, prism_mesh
from comgrasp.sim.realsense import scene_d455
from comgrasp.transforms import rpy_matrix

TRANSLATION_TOL_M = 0.005
ROTATION_TOL_DEG = 3.0


def test_objects() -> dict[str, trimesh.Trimesh]:
    """Bars, a T, an L and a hammer-like shape, like the twin's printed set."""
    tee_outline = [(0, -0.015), (0.15, -0.015), (0.15, -0.06), (0.18, -0.06), (0.18, 0.06)]
    tee_outline += [(0.15, 0.06), (0.15, 0.015), (0, 0.015)]
    ham_outline = [(0, -0.0125), (0.19, -0.0125), (0.19, -0.05), (0.23, -0.05), (0.23, 0.05)]
    ham_outline += [(0.19, 0.05), (0.19, 0.0125), (0, 0.0125)]
    return {
        "bar": box_mesh(0.20, 0.04, 0.03),
        "block": box_mesh(0.08, 0.06, 0.05),
        "tee": prism_mesh([(0, -0.015, 0.15, 0.015), (0.15, -0.06, 0.18, 0.06)], tee_outline, 0.03),
        "ell": prism_mesh(
            [(0, 0, 0.16, 0.03), (0, 0.03, 0.03, 0.11)],
            [(0, 0), (0.16, 0), (0.16, 0.03), (0.03, 0.03), (0.03, 0.11), (0, 0.11)],
            0.03,
        ),
        "hammer": prism_mesh(
            [(0, -0.0125, 0.19, 0.0125), (0.19, -0.05, 0.23, 0.05)], ham_outline, 0.025
        ),
    }


test_objects.__test__ = False  # type: ignore[attr-defined]  # a helper, not a test

OBJECTS = test_objects()


def table() -> trimesh.Trimesh:
    """Table top at z = 0 of link_base."""
    slab: trimesh.Trimesh = trimesh.creation.box((1.4, 1.4, 0.02))
    slab.apply_translation((0.45, 0.0, -0.01))
    return slab


def camera_pose(elev_deg: float = 55.0, dist_m: float = 0.8, azim_deg: float = 180.0) -> np.ndarray:
    """base_from_camera (optical) of a camera looking at the table centre."""
    e, a = math.radians(elev_deg), math.radians(azim_deg)
    eye = (0.45 + dist_m * math.cos(e) * math.cos(a), dist_m * math.cos(e) * math.sin(a))
    return look_at((*eye, dist_m * math.sin(e)), (0.45, 0.0, 0.0))


def placement(x_m: float, y_m: float, yaw_deg: float) -> np.ndarray:
    """base_from_object of an object resting on the table."""
    m = np.eye(4)
    m[:3, :3] = rpy_matrix(0.0, 0.0, math.radians(yaw_deg))
    m[:3, 3] = (x_m, y_m, 0.0)
    return m


def render(
    placed: list[tuple[trimesh.Trimesh, np.ndarray]],
    seed: int,
    *,
    elev_deg: float = 55.0,
    dist_m: float = 0.8,
    azim_deg: float = 180.0,
    with_table: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Organized D455 cloud (optical frame) and base_from_camera."""
    base_from_camera = camera_pose(elev_deg, dist_m, azim_deg)
    meshes = ([(table(), np.eye(4))] if with_table else []) + placed
    cloud = render_depth_cloud(scene_d455(), base_from_camera, meshes, np.random.default_rng(seed))
    return cloud, base_from_camera


PARAMS = PerceptionParams()


@pytest.fixture(scope="module")
def database() -> tuple[ObjectModel, ...]:
    return build_object_database(OBJECTS, params=PARAMS, rng=np.random.default_rng(0))


def model_of(database: tuple[ObjectModel, ...], object_id: str) -> ObjectModel:
    return next(m for m in database if m.object_id == object_id)


def detect(
    cloud: np.ndarray, base_from_camera: np.ndarray, database: tuple[ObjectModel, ...], **kw: object
) -> list[Detection]:
    return detect_objects(
        cloud,
        base_from_camera=base_from_camera,
        database=database,
        params=kw.pop("params", PARAMS),  # type: ignore[arg-type]
        rng=np.random.default_rng(5),
        **kw,  # type: ignore[arg-type]
    )


def assert_pose(det: Detection, true: np.ndarray, model: ObjectModel) -> None:
    assert det.base_from_object is not None
    dt, dr = pose_error(det.base_from_object, true, model.symmetries)
    assert dt < TRANSLATION_TOL_M, f"{model.object_id}: translation error {dt * 1000:.2f} mm"
    assert dr < ROTATION_TOL_DEG, f"{model.object_id}: rotation error {dr:.2f} deg"


@pytest.mark.parametrize("object_id", sorted(OBJECTS))
def test_recovers_known_pose_of_every_object(
    database: tuple[ObjectModel, ...], object_id: str
) -> None:
    rng = np.random.default_rng(sorted(OBJECTS).index(object_id))
    true = placement(0.42 + rng.uniform(-0.05, 0.05), rng.uniform(-0.08, 0.08), rng.uniform(0, 360))
    cloud, base_from_camera = render([(OBJECTS[object_id], true)], seed=11)
    (det,) = detect(cloud, base_from_camera, database)
    assert det.status == STATUS_FOUND, det.reason
    assert det.object_id == object_id
    assert det.fitness >= PARAMS.min_fitness and det.rmse_m <= PARAMS.max_rmse_m
    assert_pose(det, true, model_of(database, object_id))
    assert det.base_from_object is not None  # resting on the table: upright, on the plane
    assert math.degrees(math.acos(min(1.0, det.base_from_object[2, 2]))) < 0.5
    assert abs(det.base_from_object[2, 3]) < 0.002


@pytest.mark.parametrize("object_id", ["tee", "hammer", "bar"])
def test_partial_view_from_one_side(database: tuple[ObjectModel, ...], object_id: str) -> None:
    true = placement(0.5, 0.05, 35.0)
    cloud, base_from_camera = render(
        [(OBJECTS[object_id], true)], seed=3, elev_deg=40.0, dist_m=0.7, azim_deg=120.0
    )
    (det,) = detect(cloud, base_from_camera, database)
    assert det.status == STATUS_FOUND, det.reason
    assert det.object_id == object_id
    assert_pose(det, true, model_of(database, object_id))


@pytest.mark.parametrize("wall_x_m", [0.36, 0.38])
def test_occluded_object_is_found_or_reported_never_mistaken(
    database: tuple[ObjectModel, ...], wall_x_m: float
) -> None:
    """A tall slab between the camera and an L hides its short arm (0.36), or most of it (0.38).

    Half hidden, the L is still found at its pose. Mostly hidden, it could be several objects,
    so it is ambiguous or not found, never found as something else.
    """
    true = placement(0.47, 0.0, 90.0)
    placed = [(OBJECTS["ell"], true), (box_mesh(0.04, 0.30, 0.12), placement(wall_x_m, 0.0, 0.0))]
    cloud, base_from_camera = render(placed, seed=3, elev_deg=45.0, dist_m=0.75)
    dets = detect(cloud, base_from_camera, database)
    assert len(dets) == 2  # the slab (not in the database) and what is seen of the L
    assert all(d.object_id == "ell" for d in dets if d.found)
    (seen,) = [d for d in dets if abs((d.cluster_centroid_m or (0.0,))[0] - 0.47) < 0.05]
    if wall_x_m < 0.37:
        assert seen.status == STATUS_FOUND, seen.reason
        assert_pose(seen, true, model_of(database, "ell"))
    else:
        assert seen.status in (STATUS_AMBIGUOUS, STATUS_NOT_FOUND)
        assert seen.decision[1] is None and seen.reason


def test_distractors_known_and_unknown(database: tuple[ObjectModel, ...]) -> None:
    bar_pose, ham_pose = placement(0.40, -0.12, 10.0), placement(0.50, 0.10, 200.0)
    can = trimesh.creation.cylinder(radius=0.035, height=0.09)
    can.apply_translation((0.0, 0.0, 0.045))
    placed = [
        (OBJECTS["bar"], bar_pose),
        (OBJECTS["hammer"], ham_pose),
        (can, placement(0.30, 0.12, 0.0)),
    ]
    cloud, base_from_camera = render(placed, seed=4)
    dets = detect(cloud, base_from_camera, database)
    found = {d.object_id: d for d in dets if d.status == STATUS_FOUND}
    assert set(found) == {"bar", "hammer"}
    assert_pose(found["bar"], bar_pose, model_of(database, "bar"))
    assert_pose(found["hammer"], ham_pose, model_of(database, "hammer"))
    unknown = [d for d in dets if d.status == STATUS_NOT_FOUND]
    assert len(unknown) == 1
    assert unknown[0].cluster_centroid_m is not None
    assert abs(unknown[0].cluster_centroid_m[0] - 0.30) < 0.03
    assert unknown[0].reason


def test_symmetric_bar_reports_its_alternative_pose(database: tuple[ObjectModel, ...]) -> None:
    bar = model_of(database, "bar")
    assert len(bar.symmetries) == 1  # 180 deg about z; a T, L or hammer has none
    assert not model_of(database, "hammer").symmetries
    true = placement(0.45, 0.0, 60.0)
    cloud, base_from_camera = render([(OBJECTS["bar"], true)], seed=8)
    (det,) = detect(cloud, base_from_camera, database)
    assert det.status == STATUS_FOUND and "symmetric" in det.reason
    assert len(det.alternatives) == 1
    poses = [det.base_from_object, *det.alternatives]
    yaws = sorted(
        math.degrees(math.atan2(p[1, 0], p[0, 0])) % 360.0 for p in poses if p is not None
    )
    assert abs((yaws[1] - yaws[0]) - 180.0) < 1.0
    # One of the two is the true pose, without the symmetry.
    errors = [pose_error(p, true)[1] for p in poses if p is not None]
    assert min(errors) < ROTATION_TOL_DEG


def test_detection_json_round_trip_is_exact(database: tuple[ObjectModel, ...]) -> None:
    cloud, base_from_camera = render([(OBJECTS["hammer"], placement(0.45, 0.0, 140.0))], seed=12)
    (det,) = detect(cloud, base_from_camera, database)
    back = Detection.from_dict(json.loads(json.dumps(det.to_dict())))
    assert back.to_dict() == det.to_dict()
    assert back.base_from_object is not None and det.base_from_object is not None
    assert back.base_from_object.tobytes() == det.base_from_object.tobytes()
    assert back.decision == det.decision == (STATUS_FOUND, "hammer")


def test_identical_geometries_are_ambiguous() -> None:
    meshes = {"bar_a": OBJECTS["bar"], "bar_b": OBJECTS["bar"].copy(), "tee": OBJECTS["tee"]}
    db = build_object_database(meshes, params=PARAMS, rng=np.random.default_rng(0))
    cloud, base_from_camera = render([(OBJECTS["bar"], placement(0.45, 0.0, 30.0))], seed=2)
    (det,) = detect(cloud, base_from_camera, db)
    assert det.status == STATUS_AMBIGUOUS
    assert "identical geometry" in det.reason
    assert {c.object_id for c in det.candidates if c.accepted} == {"bar_a", "bar_b"}


def test_empty_table_is_not_found(database: tuple[ObjectModel, ...]) -> None:
    cloud, base_from_camera = render([], seed=1)
    (det,) = detect(cloud, base_from_camera, database)
    assert det.status == STATUS_NOT_FOUND and det.object_id is None
    assert det.stage == "cluster" and "table" in det.reason


@pytest.mark.parametrize(
    ("cloud", "stage"),
    [
        (np.zeros((0, 3)), "input"),
        (np.full((40, 60, 3), np.nan, dtype=np.float32), "input"),
        (np.full((100, 3), 50.0), "input"),  # nothing inside the area of interest
    ],
)
def test_bad_clouds_give_not_found(
    database: tuple[ObjectModel, ...], cloud: np.ndarray, stage: str
) -> None:
    (det,) = detect(cloud, np.eye(4), database)
    assert det.status == STATUS_NOT_FOUND and det.stage == stage and det.reason


def test_no_table_plane_is_not_found(database: tuple[ObjectModel, ...]) -> None:
    scattered = np.random.default_rng(3).uniform((0.2, -0.2, 0.0), (0.6, 0.2, 0.3), (5000, 3))
    (det,) = detect(scattered, np.eye(4), database)
    assert det.status == STATUS_NOT_FOUND and det.stage == "plane"
    assert "no table plane" in det.reason


def test_wrong_shapes_raise(database: tuple[ObjectModel, ...]) -> None:
    with pytest.raises(ValueError, match="scene points"):
        detect(np.zeros((10, 2)), np.eye(4), database)
    with pytest.raises(ValueError, match="base_from_camera"):
        detect(np.zeros((10, 3)), np.eye(3), database)
    with pytest.raises(ValueError, match="order"):
        detect(np.zeros((10, 3)), np.eye(4), database, order="fast")


def test_nonsense_parameters_raise() -> None:
    with pytest.raises(ValueError, match="voxel_size_m"):
        PerceptionParams(voxel_size_m=-0.001)
    with pytest.raises(ValueError, match="min_fitness"):
        PerceptionParams(min_fitness=1.5)
    with pytest.raises(ValueError, match="roi_min_m"):
        PerceptionParams(roi_min_m=(1.0, 0.0, 0.0), roi_max_m=(0.5, 1.0, 1.0))
    with pytest.raises(ValueError, match="plane_iterations"):
        PerceptionParams(plane_iterations=0)
    with pytest.raises(ValueError, match="unknown perception parameter"):
        PARAMS.replace_from_strings(["no_such=1"])
    with pytest.raises(ValueError, match="NAME=VALUE"):
        PARAMS.replace_from_strings(["voxel_size_m"])


def test_parameters_round_trip_and_set_from_strings() -> None:
    changed = PARAMS.replace_from_strings(
        ["voxel_size_m=0.005", "icp_iterations=20", "roi_max_m=1,1,1"]
    )
    assert changed.voxel_size_m == 0.005 and changed.icp_iterations == 20
    assert changed.roi_max_m == (1.0, 1.0, 1.0)
    assert PARAMS.replace_from_strings(["rest_on_table=false"]).rest_on_table is False
    with pytest.raises(ValueError, match="true or false"):
        PARAMS.replace_from_strings(["rest_on_table=maybe"])
    text = json.dumps(changed.to_dict(), sort_keys=True)
    assert PerceptionParams.from_dict(json.loads(text)) == changed
    with pytest.raises(ValueError, match="unknown"):
        PerceptionParams.from_dict({"voxel": 1.0})


def _digest(dets: list[Detection]) -> str:
    text = json.dumps([d.to_dict() for d in dets], sort_keys=True)
    extra = b"".join(d.base_from_object.tobytes() for d in dets if d.base_from_object is not None)
    return hashlib.sha256(text.encode() + extra).hexdigest()


DETERMINISM_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
import numpy as np
import test_perception as t
db = t.build_object_database(t.OBJECTS, params=t.PARAMS, rng=np.random.default_rng(0))
cloud, bfc = t.render([(t.OBJECTS["ell"], t.placement(0.45, 0.02, 75.0))], seed=6)
print(t._digest(t.detect(cloud, bfc, db, order={order!r})))
"""


@pytest.mark.slow
@pytest.mark.parametrize("order", ["pruned", "literal"])
def test_same_inputs_same_detections_bit_for_bit(
    database: tuple[ObjectModel, ...], order: str
) -> None:
    cloud, base_from_camera = render([(OBJECTS["ell"], placement(0.45, 0.02, 75.0))], seed=6)
    first = _digest(detect(cloud, base_from_camera, database, order=order))
    again = build_object_database(OBJECTS, params=PARAMS, rng=np.random.default_rng(0))
    assert _digest(detect(cloud, base_from_camera, again, order=order)) == first
    if order == "pruned":  # and in a fresh process with one thread (the replay elsewhere)
        script = DETERMINISM_SCRIPT.format(tests=str(Path(__file__).parent), order=order)
        env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
        out = subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, check=True, env=env
        )
        assert out.stdout.strip().splitlines()[-1] == first


def test_pruned_and_literal_orders_decide_alike(database: tuple[ObjectModel, ...]) -> None:
    placed = [
        (OBJECTS["tee"], placement(0.40, -0.10, 100.0)),
        (OBJECTS["block"], placement(0.50, 0.12, 10.0)),
    ]
    cloud, base_from_camera = render(placed, seed=9)
    pruned = detect(cloud, base_from_camera, database, order="pruned")
    literal = detect(cloud, base_from_camera, database, order="literal")
    assert [d.decision for d in pruned] == [d.decision for d in literal]
    assert sorted(d.object_id or "" for d in pruned) == ["block", "tee"]
    # The literal order tried every object in every stage; the pruned one skipped some.
    assert all(c.stage != "obb" for d in literal for c in d.candidates)
    assert any(c.stage == "obb" for d in pruned for c in d.candidates)


def test_catalogue_objects_when_available() -> None:
    objects = pytest.importorskip("comgrasp.sim.objects")
    catalogue = getattr(objects, "catalogue", None)
    if catalogue is None:
        pytest.skip("the twin's object catalogue is not there yet")
    specs = list(catalogue().values())
    geometries: dict[str, Any] = {}
    for spec in specs:
        geometries.setdefault(spec.geometry_id or spec.object_id, spec)
    meshes = {key: spec.mesh for key, spec in geometries.items()}
    db = build_object_database(meshes, params=PARAMS, rng=np.random.default_rng(0))
    for index, (key, spec) in enumerate(sorted(geometries.items())):
        true = placement(0.45, 0.0, 25.0 + 40.0 * index)
        cloud, base_from_camera = render([(spec.mesh, true)], seed=index)
        dets = [d for d in detect(cloud, base_from_camera, db) if d.status == STATUS_FOUND]
        assert [d.object_id for d in dets] == [key]
        assert_pose(dets[0], true, model_of(db, key))


def test_surface_refinement_is_off_by_default_and_leaves_the_recorded_params() -> None:
    assert PARAMS.surface_iterations == 0
    assert "surface_iterations" not in PARAMS.to_dict()  # sessions keep their config bytes
    on = PARAMS.with_values(surface_iterations=10)
    assert PerceptionParams.from_dict(on.to_dict()) == on
    assert PerceptionParams.from_dict(PARAMS.to_dict()) == PARAMS
    with pytest.raises(ValueError, match="surface_iterations"):
        PARAMS.with_values(surface_iterations=-1)


def test_surface_refinement_pins_a_long_cylinder_at_the_lattice_aligned_spot() -> None:
    """On the 4 mm voxel model the cost dips every voxel along a long shape (here 2.6 mm off
    without the refinement, docs/twin.md); against the mesh surface the selected fit lands
    within 2 mm / 1 deg, with the same decision, and the same bits on a rerun."""
    from comgrasp.sim.catalog_truth import cylinder_mesh

    cylinder = cylinder_mesh()
    db = build_object_database(
        {"cylinder": cylinder, **OBJECTS}, params=PARAMS, rng=np.random.default_rng(0)
    )
    true = placement(0.40, 0.0, 0.0)  # the twin's default spot, voxel grids aligned
    cloud, base_from_camera = render([(cylinder, true)], seed=102)
    on = PARAMS.with_values(surface_iterations=10)
    (off,) = detect(cloud, base_from_camera, db)
    runs = [detect(cloud, base_from_camera, db, params=on) for _ in range(2)]
    assert [d.to_dict() for d in runs[0]] == [d.to_dict() for d in runs[1]]
    (det,) = runs[0]
    assert det.decision == off.decision == ("found", "cylinder")
    assert det.base_from_object is not None
    dt, dr = pose_error(det.base_from_object, true, model_of(db, "cylinder").symmetries)
    assert dt < 0.002 and dr < 1.0, (dt, dr)
