"""Grasp knowledge in the object (STL) frame: export, reuse on new placements, validation.

What is learned on one placement must land on the same physical spot of the object on
another placement, once mapped through the pose perception estimates there: the only error
left is the registration error.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp import wellknown as wk
from comgrasp.analysis.grasp_export import export_grasps
from comgrasp.analysis.perception.fit import pose_error
from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.analysis.perception.scene import (
    build_database,
    meshes_from_attachments,
    perceive_scene,
)
from comgrasp.dataset.session import open_session
from comgrasp.analysis.statistics.stats import selection_key, summarize
from comgrasp.dataset.tf_buffer import TfBuffer
from comgrasp.dataset.trialset import load_trials
from comgrasp.cli import app
from comgrasp.errors import ImportDataError
from comgrasp.grasping.knowledge import (
    GraspKnowledge,
    ObjectGrasps,
    candidates_on_placement,
    load_grasps,
    map_grasp,
    save_grasps,
    validation_grasps,
)
from comgrasp.robot import kinematics as kin
from comgrasp.sim.camera import grasp_scene_meshes, render_frame
from comgrasp.sim.cell import TwinConfig, run_twin_session
from comgrasp.sim.objects import get_object
from comgrasp.sim.realsense import realsense
from comgrasp.transforms import invert, matrix_from_tq

FIXTURE = Path(__file__).resolve().parents[1] / "datasets" / "fixtures" / "major_axis_bar_a_right"
runner = CliRunner()


@pytest.fixture(scope="module")
def knowledge() -> GraspKnowledge:
    if not FIXTURE.is_dir():
        pytest.skip("datasets/fixtures/ holds no session yet (run `make fixtures`)")
    return export_grasps([FIXTURE])


def test_selected_grasp_follows_the_seed_rule(knowledge: GraspKnowledge) -> None:
    obj = knowledge.object("bar_a_right")
    loaded = load_trials([FIXTURE])
    summary = summarize(
        loaded.trials, by="action", phase=wk.PHASE_TRAIN, candidates=loaded.candidates
    )
    assert obj.selected == summary.best is not None
    ranked = obj.ranked
    assert ranked[0].key == obj.selected and ranked[0].rank == 1
    assert [g.rank for g in ranked] == list(range(1, len(ranked) + 1))
    rows = {r.key: r for r in summary.rows}
    keys = [selection_key(rows[g.key]) for g in ranked]
    assert keys == sorted(keys, reverse=True)
    assert all(rows[g.key].valid and rows[g.key].n > 0 for g in ranked)
    assert ranked[0].stats["n"] == rows[obj.selected].n
    assert sorted(g.key for g in obj.grasps) == [0, 1, 2, 3, 4]  # unranked ones kept too


def test_grasps_are_stored_in_the_estimated_object_frame(knowledge: GraspKnowledge) -> None:
    obj = knowledge.object("bar_a_right")
    session = open_session(FIXTURE)
    pose_msg = next(m for _, _, m in session.messages(0, [wk.TOPIC_OBJECT_POSE]))
    p, q = pose_msg.pose.position, pose_msg.pose.orientation  # type: ignore[attr-defined]
    base_from_object = matrix_from_tq((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
    for candidate in session.candidates(0):
        g = obj.grasp(candidate.index)
        grasp = matrix_from_tq(candidate.grasp.position, candidate.grasp.orientation_xyzw)
        np.testing.assert_allclose(
            g.object_from_tcp_grasp, invert(base_from_object) @ grasp, atol=1e-12
        )
    assert "perception" in obj.pose_source


def test_json_round_trip(knowledge: GraspKnowledge, tmp_path: Path) -> None:
    path = save_grasps(knowledge, tmp_path / "grasps.json")
    again = load_grasps(path)
    assert again.to_dict() == knowledge.to_dict()
    assert json.loads(path.read_text())["format"] == "comgrasp.grasps/1"


def test_bad_grasps_files_are_typed_errors(knowledge: GraspKnowledge, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "other"}')
    with pytest.raises(ImportDataError, match="not a comgrasp grasps file"):
        load_grasps(bad)
    with pytest.raises(ImportDataError, match="cannot read"):
        load_grasps(tmp_path / "missing.json")
    with pytest.raises(ImportDataError, match="no grasps for object 'tee_a'"):
        knowledge.object("tee_a")
    obj = knowledge.object("bar_a_right")
    untrained = ObjectGrasps("bar_a_right", obj.strategy, None, obj.grasps)
    path = save_grasps(GraspKnowledge({"bar_a_right": untrained}), tmp_path / "untrained.json")
    with pytest.raises(ImportDataError, match="no selected grasp"):
        validation_grasps(path, "bar_a_right")
    assert validation_grasps(save_grasps(knowledge, tmp_path / "ok.json"), "bar_a_right").selected
    with pytest.raises(ValueError, match="the grasps are for 'bar_a_right'"):
        TwinConfig(object_id="tee_a", grasps=obj, trials=0)
    with pytest.raises(ValueError, match="trials must be 0"):
        TwinConfig(object_id="bar_a_right", grasps=obj, trials=3)


@pytest.mark.parametrize(
    ("x_m", "y_m", "yaw_deg"), [(0.36, 0.05, 35.0), (0.44, -0.06, -40.0), (0.40, 0.02, 170.0)]
)
def test_exported_grasp_lands_on_the_same_physical_spot(
    knowledge: GraspKnowledge, x_m: float, y_m: float, yaw_deg: float
) -> None:
    """Move and rotate the object, perceive it, map a*: the grasp is where it was learned."""
    obj = knowledge.object("bar_a_right")
    best = obj.grasp(obj.selected)  # type: ignore[arg-type]
    session = open_session(FIXTURE)
    section = session.config["perception"]
    params = PerceptionParams.from_dict(section["params"])
    meshes = meshes_from_attachments(session.attachments, section["database"])
    database = build_database(meshes, params=params, seed=0)
    spec = get_object("bar_a_right")
    truth = kin.default_placement(x_m=x_m, y_m=y_m, yaw_rad=math.radians(yaw_deg))
    meshes_in_scene, colours = grasp_scene_meshes(spec.mesh, truth)
    episode = int(yaw_deg) % 360
    rng = np.random.default_rng([5, episode])
    camera = realsense("D455", 424, 240)
    frame = render_frame(camera, kin.world_from_d455(), meshes_in_scene, rng, colours=colours)
    static, _ = kin.tf_tree(kin.HOME_Q_RAD, 0)
    base_from_camera = TfBuffer([], static).lookup(wk.FRAME_BASE, wk.FRAME_SCENE_OPTICAL, 0)
    perceived = perceive_scene(
        frame.points,
        base_from_camera=base_from_camera,
        database=database,
        params=params,
        seed=0,
        episode=episode,
        object_id="bar_a_right",
    )
    estimated = perceived.base_from_object
    assert estimated is not None and perceived.source == "perception"
    dt, dr = pose_error(estimated, truth)
    assert dt < 0.004 and dr < 2.0
    _, base_from_tcp = map_grasp(best, estimated)
    landed = invert(truth) @ base_from_tcp  # where the TCP ends up on the real object
    offset = float(np.linalg.norm(landed[:3, 3] - best.object_from_tcp_grasp[:3, 3]))
    lever = float(np.linalg.norm(best.object_from_tcp_grasp[:3, 3]))
    assert offset <= dt + math.radians(dr) * lever + 1e-9  # nothing beyond registration error
    assert offset < 0.004
    turn = landed[:3, :3].T @ best.object_from_tcp_grasp[:3, :3]
    angle = math.degrees(math.acos(min(1.0, (float(np.trace(turn)) - 1.0) / 2.0)))
    assert angle <= dr + 1e-6
    # Reusing the grasp in link_base as it was learned, without the new pose, would miss.
    learned_pose = next(m for _, _, m in session.messages(0, [wk.TOPIC_OBJECT_POSE]))
    p, q = learned_pose.pose.position, learned_pose.pose.orientation  # type: ignore[attr-defined]
    _, stale = map_grasp(best, matrix_from_tq((p.x, p.y, p.z), (q.x, q.y, q.z, q.w)))
    missed = invert(truth) @ stale
    assert float(np.linalg.norm(missed[:3, 3] - best.object_from_tcp_grasp[:3, 3])) > 0.02
    candidates = candidates_on_placement(obj, estimated)
    assert [c.index for c in candidates] == sorted(g.key for g in obj.grasps)


def test_record_validates_exported_grasps_on_new_placements(
    knowledge: GraspKnowledge, tmp_path: Path
) -> None:
    path = save_grasps(knowledge, tmp_path / "grasps.json")
    out = tmp_path / "validation"
    result = runner.invoke(
        app,
        [
            "record",
            "--sim",
            "--object",
            "bar_a_right",
            "--grasps",
            str(path),
            "--placement",
            "random",
            "--validate",
            "2",
            "--seed",
            "9",
            "--out",
            str(out),
        ],
    )
    assert result.exit_code == 0, result.output
    session = open_session(out)
    trials = session.trials
    assert trials["phase"].to_list() == [wk.PHASE_VALIDATE] * 2
    obj = knowledge.object("bar_a_right")
    assert trials["action"].to_list() == [obj.selected] * 2
    assert trials["grasp_rank"].to_list() == [1, 1]
    assert session.config["grasps"]["selected"] == obj.selected
    # The logged candidates are the exported ones mapped through this episode's estimate.
    pose_msg = next(m for _, _, m in session.messages(0, [wk.TOPIC_OBJECT_POSE]))
    p, q = pose_msg.pose.position, pose_msg.pose.orientation  # type: ignore[attr-defined]
    estimated = matrix_from_tq((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
    for logged, expected in zip(
        session.candidates(0), candidates_on_placement(obj, estimated), strict=True
    ):
        np.testing.assert_allclose(logged.grasp.position, expected.grasp.position, atol=1e-9)
    assert trials.filter(pl.col("regime") == "stable").height >= 1


def test_cli_grasps_export(tmp_path: Path) -> None:
    if not FIXTURE.is_dir():
        pytest.skip("no fixture sessions")
    out = tmp_path / "g.json"
    result = runner.invoke(app, ["grasps", "export", str(FIXTURE), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "bar_a_right" in result.output
    assert load_grasps(out).object("bar_a_right").selected is not None
    bad = runner.invoke(app, ["grasps", "export", str(FIXTURE), "--out", str(tmp_path / "g.csv")])
    assert bad.exit_code != 0


def test_validation_session_in_process(knowledge: GraspKnowledge, tmp_path: Path) -> None:
    """The loop itself: only validation trials, of the best grasp still valid here."""
    obj = knowledge.object("bar_a_right")
    config = TwinConfig(
        object_id="bar_a_right", grasps=obj, trials=0, validate=1, seed=2, placement="random"
    )
    done = run_twin_session(config, tmp_path / "v")
    assert [t.phase for t in done.trials] == [wk.PHASE_VALIDATE]
    assert done.trials[0].action == obj.selected
    assert done.best == obj.selected
