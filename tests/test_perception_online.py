"""Scene perception inside the twin's loop, and its offline replay.

The twin places the candidates from the pose perception estimates (not from the simulator's
truth), records both poses and the detection, and the replay recomputes the detections from
the recorded cloud, TF and STL attachments bit for bit.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from typer.testing import CliRunner

from comgrasp import wellknown as wk
from comgrasp.analysis.perception.fit import pose_error
from comgrasp.analysis.perception.params import PerceptionParams
from comgrasp.analysis.perception.replay import replay_perception
from comgrasp.analysis.perception.scene import (
    SOURCE_GROUND_TRUTH,
    SOURCE_PERCEPTION,
    ScenePerception,
    build_database,
    meshes_from_attachments,
)
from comgrasp.cli import app
from comgrasp.dataset.session import open_session
from comgrasp.errors import ImportDataError, ReplayError
from comgrasp.grasping.candidates import major_axis_candidates
from comgrasp.sim.cell import TwinConfig, TwinSession, run_twin_session
from comgrasp.sim.objects import get_object, write_stl
from comgrasp.transforms import matrix_from_tq

#: Registration error the twin's D455 view allows (seed geometry, 424 x 240, ~0.7 m away).
TRANSLATION_TOLERANCE_M = 0.004
ROTATION_TOLERANCE_DEG = 2.0

runner = CliRunner()


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> dict[str, TwinSession]:
    """A single-axis and a symmetric object, two random placements each; and a fallback."""
    root = tmp_path_factory.mktemp("perception_online")
    out = {}
    for object_id, seed in (("bar_a_right", 4), ("handle_b_center", 2)):
        config = TwinConfig(
            object_id=object_id, trials=1, validate=0, seed=seed, episodes=2, placement="random"
        )
        out[object_id] = run_twin_session(config, root / object_id)
    strict = PerceptionParams(max_rmse_m=1e-5)  # nothing can pass: perception must fail
    config = TwinConfig(object_id="tee_a", trials=1, validate=0, seed=1, perception=strict)
    out["fallback"] = run_twin_session(config, root / "fallback")
    return out


def _pose(msg: object) -> np.ndarray:
    pose = msg.pose  # type: ignore[attr-defined]
    p, q = pose.position, pose.orientation
    return matrix_from_tq((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def _episode_records(path: Path) -> dict[int, tuple[np.ndarray, np.ndarray, ScenePerception]]:
    """Per episode: estimated pose, ground-truth pose and detection of its first trial."""
    session = open_session(path)
    out = {}
    for row in session.trials.sort("trial").iter_rows(named=True):
        if row["episode"] in out:
            continue
        found: dict[str, object] = {}
        topics = [wk.TOPIC_OBJECT_POSE, wk.TOPIC_OBJECT_POSE_TRUE, wk.TOPIC_DETECTION]
        for topic, _, msg in session.messages(row["trial"], topics):
            found.setdefault(topic, msg)
        out[row["episode"]] = (
            _pose(found[wk.TOPIC_OBJECT_POSE]),
            _pose(found[wk.TOPIC_OBJECT_POSE_TRUE]),
            ScenePerception.from_json(found[wk.TOPIC_DETECTION].data),  # type: ignore[attr-defined]
        )
    return out


def test_every_trial_file_holds_the_episode_detection(sessions: dict[str, TwinSession]) -> None:
    session = open_session(sessions["bar_a_right"].path)
    assert session.config["twin"]["object_pose_source"] == SOURCE_PERCEPTION
    assert session.config["perception"]["params"] == PerceptionParams().to_dict()
    database = session.config["perception"]["database"]
    assert "bar_a_right" in database and "bar_a" not in database  # no look-alike of itself
    assert {f"mesh/{i}.stl" for i in database} <= set(session.attachments)
    for trial in session.trials["trial"].to_list():
        msgs = [m for _, _, m in session.messages(trial, [wk.TOPIC_DETECTION])]
        texts = [str(m.data) for m in msgs]  # type: ignore[attr-defined]
        assert len(texts) == 1
        record = ScenePerception.from_json(texts[0])
        assert record.episode == session.trials.filter(pl.col("trial") == trial)["episode"][0]


@pytest.mark.parametrize("object_id", ["bar_a_right", "handle_b_center"])
def test_estimated_pose_is_logged_and_close_to_the_truth(
    sessions: dict[str, TwinSession], object_id: str
) -> None:
    records = _episode_records(sessions[object_id].path)
    assert len(records) == 2
    spec = get_object(object_id)
    db = build_database({object_id: spec.mesh}, params=PerceptionParams(), seed=0)
    for estimated, truth, record in records.values():
        assert record.source == SOURCE_PERCEPTION
        det = record.detection
        assert det is not None and det.found and det.object_id == object_id
        assert det.base_from_object is not None
        np.testing.assert_allclose(estimated, det.base_from_object, atol=1e-12)
        assert not np.array_equal(estimated, truth)  # the estimate, not the truth
        dt, dr = pose_error(estimated, truth, db[0].symmetries)
        assert dt < TRANSLATION_TOLERANCE_M
        assert dr < ROTATION_TOLERANCE_DEG


def test_symmetric_object_is_reported_as_such(sessions: dict[str, TwinSession]) -> None:
    for _, _, record in _episode_records(sessions["handle_b_center"].path).values():
        det = record.detection
        assert det is not None
        assert "symmetric" in det.reason and det.alternatives  # pose known up to 180 deg


def test_candidates_are_placed_from_the_estimate(sessions: dict[str, TwinSession]) -> None:
    path = sessions["bar_a_right"].path
    session = open_session(path)
    spec = get_object("bar_a_right")
    v, f = np.asarray(spec.mesh.vertices), np.asarray(spec.mesh.faces)
    estimated, truth, _ = _episode_records(path)[0]
    logged = session.candidates(0)
    from_estimate = major_axis_candidates(v, f, estimated)
    from_truth = major_axis_candidates(v, f, truth)
    for got, est, true in zip(logged, from_estimate, from_truth, strict=True):
        np.testing.assert_allclose(got.grasp.position, est.grasp.position, atol=1e-9)
        gap = np.subtract(got.grasp.position, true.grasp.position)
        assert 0.0 < float(np.linalg.norm(gap)) < 0.01


def test_failed_perception_falls_back_to_the_truth_and_says_so(
    sessions: dict[str, TwinSession],
) -> None:
    records = _episode_records(sessions["fallback"].path)
    estimated, truth, record = records[0]
    assert record.source == SOURCE_GROUND_TRUTH and record.selected is None
    assert "did not find tee_a" in record.reason
    np.testing.assert_array_equal(estimated, truth)


def test_replay_is_bit_exact_and_reports_errors(sessions: dict[str, TwinSession]) -> None:
    paths = [sessions["bar_a_right"].path, sessions["handle_b_center"].path]
    result = replay_perception(paths)
    assert result.bit_exact is True and not result.problems
    table = result.detections
    assert table.height == 4 and table["bit_exact"].all()
    assert table["recorded_status"].to_list() == table["status"].to_list()
    assert table["translation_error_m"].max() < TRANSLATION_TOLERANCE_M  # type: ignore[operator]
    assert table["rotation_error_deg"].max() < ROTATION_TOLERANCE_DEG  # type: ignore[operator]
    assert table.filter(pl.col("object_id") == "handle_b_center")["symmetric"].all()
    by_object = {r["object_id"]: r for r in result.by_object.to_dicts()}
    assert by_object["bar_a_right"]["n"] == 2 and by_object["bar_a_right"]["found"] == 2
    stages = {r["stage"]: r for r in result.by_stage.to_dicts()}
    assert sum(r["n"] for r in stages.values()) == 4
    assert all(r["max_translation_error_m"] < TRANSLATION_TOLERANCE_M for r in stages.values())


def test_replay_of_the_fallback_is_also_bit_exact(sessions: dict[str, TwinSession]) -> None:
    result = replay_perception([sessions["fallback"].path])
    assert result.bit_exact is True
    assert result.detections["status"].to_list() == ["not_found"]


def test_overrides_change_the_outcome_and_are_not_compared(
    sessions: dict[str, TwinSession],
) -> None:
    result = replay_perception([sessions["bar_a_right"].path], sets=["max_rmse_m=1e-5"])
    assert result.bit_exact is None
    assert set(result.detections["status"].to_list()) == {"not_found"}
    assert result.detections["recorded_status"].to_list() == ["found", "found"]
    with pytest.raises(ReplayError, match="perception parameters"):
        replay_perception([sessions["bar_a_right"].path], sets=["no_such_name=1"])


def test_objects_folder_replaces_the_attachments(
    sessions: dict[str, TwinSession], tmp_path: Path
) -> None:
    folder = tmp_path / "stl"
    folder.mkdir()
    (folder / "ell_a.stl").write_bytes(write_stl(get_object("ell_a")))
    result = replay_perception([sessions["bar_a_right"].path], objects_dir=folder)
    table = result.detections
    assert result.bit_exact is None
    assert "bar_a_right" not in table["object_id"].drop_nulls().to_list()
    assert table["translation_error_m"].is_nan().all()  # no truth for another object
    with pytest.raises(ReplayError, match="not a folder"):
        replay_perception([sessions["bar_a_right"].path], objects_dir=tmp_path / "missing")


def test_database_meshes_come_from_the_attachments(sessions: dict[str, TwinSession]) -> None:
    session = open_session(sessions["bar_a_right"].path)
    meshes = meshes_from_attachments(session.attachments, ["bar_a_right"])
    assert np.allclose(meshes["bar_a_right"].bounds, get_object("bar_a_right").mesh.bounds)
    with pytest.raises(ValueError, match="no mesh attachment for nope"):
        meshes_from_attachments(session.attachments, ["nope"])


def test_cli_replay_perception(sessions: dict[str, TwinSession], tmp_path: Path) -> None:
    out = tmp_path / "det.parquet"
    result = runner.invoke(
        app, ["replay", "perception", str(sessions["bar_a_right"].path), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "bit for bit: yes" in result.output and "per stage" in result.output
    assert pl.read_parquet(out).height == 2
    bad = runner.invoke(
        app, ["replay", "perception", str(sessions["bar_a_right"].path), "--out", "x.txt"]
    )
    assert bad.exit_code != 0 and isinstance(bad.exception, ImportDataError)
    assert "x.txt: output must end in .parquet or .csv" in str(bad.exception)


def test_scene_perception_round_trips_json(sessions: dict[str, TwinSession]) -> None:
    record = sessions["bar_a_right"].perceptions[0]
    again = ScenePerception.from_json(record.to_json())
    assert again.to_json() == record.to_json()
    assert json.loads(record.to_json())["format"] == 1
    with pytest.raises(ValueError, match="need a selected detection"):
        ScenePerception(0, "x", SOURCE_PERCEPTION, "", None, (), ())


@pytest.mark.fixture_bits
def test_fixture_sessions_replay_bit_exact(fixtures_platform_differences: list[str]) -> None:
    """Bit for bit where the fixtures were made on this platform (docs/determinism.md).

    Elsewhere, registration runs on open3d's and scipy's CPU-dispatched kernels: the same
    detections (status, object) and poses within the error tolerance of the truth.
    """
    root = Path(__file__).resolve().parents[1] / "datasets" / "fixtures"
    assert root.is_dir() and any(root.iterdir()), "datasets/fixtures/ is empty: make fixtures"
    result = replay_perception([root])
    if not fixtures_platform_differences:
        assert result.bit_exact is True, result.problems
    table = result.detections
    assert table["status"].to_list() == ["found"] * table.height
    assert table["recorded_status"].to_list() == table["status"].to_list()
    assert result.detections["translation_error_m"].max() < TRANSLATION_TOLERANCE_M  # type: ignore[operator]
