"""Session reader: what the recorder wrote comes back (trials table, clouds, TF, candidates)."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Literal

import numpy as np
import polars as pl
import pytest

from comgrasp import wellknown as wk
from comgrasp.dataset.session import TRIAL_SCHEMA, open_session, open_sessions, write_trials
from comgrasp.errors import SessionError
from comgrasp.recorder import SessionRecorder
from comgrasp.records import GraspCandidate, OutcomeRecord, Transform
from comgrasp.storage import layout
from comgrasp.transforms import matrix_from_tq
from factories import action_record, bar_candidates, outcome_record
from same_bytes import assert_same_bytes

S = 1_000_000_000
TCP_FROM_CAMERA = Transform(
    wk.FRAME_TCP,
    wk.FRAME_IN_HAND_OPTICAL,
    (0.0, 0.05, 0.02),
    (0.0, 0.0, 0.3826834323650898, 0.9238795325112867),
    0,
)
MESH = b"solid bar\nendsolid bar\n"


def candidates(n: int = 5) -> list[GraspCandidate]:
    """A major-axis candidate set; the last one is invalid (out of reach)."""
    return bar_candidates(n, yaw_rad=0.0, invalid=(n - 1,))


def grasp_cloud(trial: int, shape: tuple[int, int] = (12, 16)) -> np.ndarray:
    """A deterministic organized cloud with one NaN hole."""
    rng = np.random.default_rng(trial)
    pts = rng.normal(0.0, 0.01, size=(*shape, 3)).astype(np.float32)
    pts[..., 2] += 0.2
    pts[0, 0] = np.nan
    return pts


def outcome(trial: int, action: int) -> OutcomeRecord:
    return outcome_record(
        trial // 2,
        trial,
        action,
        delta_theta_deg=-1.5 * trial,
        delta_z_m=0.001 * trial,
        n_lift=2000 + trial,
        regime="stable" if trial % 2 == 0 else "unstable",
        reward=120.0 - trial,
        q_before=float(trial),
        q_after=float(trial) + 0.5,
    )


def record_session(
    path: Path,
    *,
    n_trials: int = 4,
    compression: Literal["none", "lz4", "zstd"] = "lz4",
    chunk_size: int = 4 * 1024 * 1024,
    cloud_shape: tuple[int, int] = (12, 16),
    abort_last: bool = False,
) -> Path:
    """Record a small session: two trials per episode, TF, clouds, candidates, action, outcome."""
    config = {"seed": 7, "object_id": "bar_a", "strategy": wk.STRATEGY_MAJOR_AXIS}
    with SessionRecorder(
        path,
        config=config,
        object_info={"object_id": "bar_a", "mass_kg": 0.2},
        calibration={"tcp_from_camera": [0.0, 0.05, 0.02]},
        session_info={"created_ns": 1},
        compression=compression,
        chunk_size=chunk_size,
    ) as rec:
        rec.attach("mesh/bar_a.stl", MESH, media_type="model/stl")
        rec.log_tf([TCP_FROM_CAMERA], static=True)
        for trial in range(n_trials):
            t = (trial + 1) * 10 * S
            if trial % 2 == 0:
                rec.begin_episode(trial // 2, stamp_ns=t - S)
                rec.log_candidates(
                    candidates(), object_id="bar_a", strategy=wk.STRATEGY_MAJOR_AXIS, stamp_ns=t - S
                )
                scene = np.full((50, 3), 0.5 + trial, dtype=np.float32)
                rec.log_cloud(
                    wk.TOPIC_CLOUD_SCENE, scene, frame_id=wk.FRAME_SCENE_OPTICAL, stamp_ns=t - S
                )
            index = rec.begin_trial(episode=trial // 2, stamp_ns=t)
            action = trial % 4
            rec.log_action(
                action_record(
                    trial // 2,
                    index,
                    action,
                    phase=wk.PHASE_TRAIN,
                    state_key="bar_a|yaw=0|off=0",
                    explored=trial % 3 == 0,
                    q_values=(0.0,) * 5,
                ),
                stamp_ns=t + 1,
            )
            for k, z in ((10, 0.1), (20, 0.2)):
                rec.log_tf(
                    [Transform(wk.FRAME_BASE, wk.FRAME_TCP, (0.3, 0.0, z), (0, 0, 0, 1), t + k)]
                )
            pts = grasp_cloud(trial, cloud_shape)
            rgb = np.full((*cloud_shape, 3), (10, 20, 30), dtype=np.uint8)
            rec.log_cloud(
                wk.TOPIC_CLOUD_GRASP,
                pts,
                frame_id=wk.FRAME_IN_HAND_OPTICAL,
                stamp_ns=t + 10,
                rgb=rgb,
            )
            if abort_last and trial == n_trials - 1:
                rec.end_trial(stamp_ns=t + 30, aborted=True, detail="operator stop")
                break
            rec.log_cloud(
                wk.TOPIC_CLOUD_LIFT,
                pts.reshape(-1, 3)[1:],
                frame_id=wk.FRAME_IN_HAND_OPTICAL,
                stamp_ns=t + 20,
            )
            rec.log_outcome(outcome(trial, action), stamp_ns=t + 25)
            rec.end_trial(stamp_ns=t + 30)
    return path


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return record_session(tmp_path_factory.mktemp("rec") / "sess_a", abort_last=True)


def test_trials_table_has_every_column_and_the_logged_values(session_dir: Path) -> None:
    s = open_session(session_dir)
    assert s.name == "sess_a"
    assert s.trials.columns == list(TRIAL_SCHEMA)
    assert s.trials["trial"].to_list() == [0, 1, 2, 3]
    assert s.trials["episode"].to_list() == [0, 0, 1, 1]
    row = s.trials.row(2, named=True)
    expected = outcome(2, 2)
    assert row["reward"] == expected.reward
    assert row["delta_theta_deg"] == expected.delta_theta_deg
    assert row["n_lift"] == expected.n_lift
    assert row["stable"] is True
    assert row["grasp_offset"] == pytest.approx(0.0)
    assert row["is_valid"] is True
    assert row["object_id"] == "bar_a"
    assert row["strategy"] == wk.STRATEGY_MAJOR_AXIS
    assert row["start_ns"] == 30 * S
    assert row["end_ns"] == 30 * S + 30
    assert row["status"] == "complete"
    assert s.problems == []


def test_aborted_trial_has_null_outcome(session_dir: Path) -> None:
    s = open_session(session_dir)
    last = s.trials.row(3, named=True)
    assert last["status"] == "aborted"
    assert last["detail"] == "operator stop"
    assert last["reward"] is None
    assert last["action"] == 3
    assert last["grasp_offset"] == pytest.approx(0.01)


def test_session_metadata_config_and_attachments(session_dir: Path) -> None:
    s = open_session(session_dir)
    assert s.config["seed"] == 7
    assert s.metadata[wk.METADATA_OBJECT]["mass_kg"] == 0.2
    assert s.metadata[wk.METADATA_SESSION]["format_version"] == wk.FORMAT_VERSION
    assert s.attachments == {"mesh/bar_a.stl": MESH}


def test_clouds_come_back_bit_exact(session_dir: Path) -> None:
    s = open_session(session_dir)
    pts = grasp_cloud(1)
    got = s.cloud(1, "grasp")
    assert got.dtype == np.float32
    assert got.shape == pts.shape
    np.testing.assert_array_equal(got, pts)  # NaN holes compare equal
    lift = s.cloud(1, "lift")
    np.testing.assert_array_equal(lift, pts.reshape(-1, 3)[1:])
    msg = s.cloud_message(1, "grasp")
    assert msg.rgb is not None
    assert msg.rgb[3, 4].tolist() == [10, 20, 30]
    assert msg.frame_id == wk.FRAME_IN_HAND_OPTICAL
    assert msg.stamp_ns == 20 * S + 10


def test_scene_cloud_is_found_in_the_first_file_of_the_episode(session_dir: Path) -> None:
    s = open_session(session_dir)
    assert float(s.cloud(3, "scene")[0, 0]) == pytest.approx(2.5)
    assert float(s.cloud(0, "scene")[0, 0]) == pytest.approx(0.5)


def test_missing_cloud_and_trial_are_typed_errors(session_dir: Path) -> None:
    s = open_session(session_dir)
    with pytest.raises(SessionError, match="no lift cloud") as err:
        s.cloud(3, "lift")
    assert err.value.trial == 3
    with pytest.raises(SessionError, match="no trial 9"):
        s.cloud(9, "grasp")


def test_tf_static_single_hop_is_exactly_matrix_from_tq(session_dir: Path) -> None:
    s = open_session(session_dir)
    got = s.tf(wk.FRAME_TCP, wk.FRAME_IN_HAND_OPTICAL, 20 * S + 10)
    want = matrix_from_tq(TCP_FROM_CAMERA.translation, TCP_FROM_CAMERA.rotation_xyzw)
    assert np.array_equal(got, want)


def test_tf_chain_interpolates_dynamic_tf(session_dir: Path) -> None:
    s = open_session(session_dir)
    base_from_cam = s.tf(wk.FRAME_BASE, wk.FRAME_IN_HAND_OPTICAL, 20 * S + 15)
    tcp_from_cam = matrix_from_tq(TCP_FROM_CAMERA.translation, TCP_FROM_CAMERA.rotation_xyzw)
    np.testing.assert_allclose(
        base_from_cam[:3, 3], np.array([0.3, 0.0, 0.15]) + tcp_from_cam[:3, 3]
    )
    with pytest.raises(SessionError, match="extrapolation"):
        s.tf(wk.FRAME_BASE, wk.FRAME_TCP, 20 * S + 29, trial=1)


def test_candidates_and_messages(session_dir: Path) -> None:
    s = open_session(session_dir)
    assert s.candidates(1) == candidates()  # latched copy in the second file of the episode
    topics = [t for t, _, _ in s.messages(0, [wk.TOPIC_TRIAL_EVENT, wk.TOPIC_OUTCOME])]
    assert wk.TOPIC_OUTCOME in topics
    stamps = [stamp for _, stamp, _ in s.messages(0)]
    assert stamps == sorted(stamps)


def test_listing_does_not_read_chunks(session_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from comgrasp.storage import trial_file as trial_file_mod

    def no_chunks(*args: object, **kwargs: object) -> None:
        raise AssertionError("listing read a chunk")

    monkeypatch.setattr(trial_file_mod.TrialFile, "_read_chunk", no_chunks)
    monkeypatch.setattr(trial_file_mod, "scan_file", no_chunks)
    s = open_session(session_dir)
    assert s.trials.height == 4
    assert s.info()["topics"][wk.TOPIC_CLOUD_GRASP]["count"] == 4


def test_open_sessions_accepts_folders_and_single_files(session_dir: Path, tmp_path: Path) -> None:
    shutil.copytree(session_dir, tmp_path / "sess_a")
    shutil.copytree(session_dir, tmp_path / "sess_b")
    sessions = open_sessions([tmp_path])
    assert [s.name for s in sessions] == ["sess_a", "sess_a"]  # the name recorded in the files
    single = open_sessions([session_dir / "trial_000001.mcap"])
    assert single[0].trials["trial"].to_list() == [1]
    with pytest.raises(SessionError, match="no such session"):
        open_sessions([tmp_path / "nope"])


def test_write_trials_is_deterministic(session_dir: Path, tmp_path: Path) -> None:
    s = open_session(session_dir)
    a = write_trials([s], tmp_path / "a.parquet")
    b = write_trials([open_session(session_dir)], tmp_path / "b.parquet")
    assert_same_bytes(a, b)
    assert pl.read_parquet(a).equals(s.trials)
    c = write_trials([s], tmp_path / "t.csv")
    assert c.read_text().splitlines()[0].startswith("session,episode,trial,object_id")
    with pytest.raises(SessionError, match=r"parquet or \.csv"):
        write_trials([s], tmp_path / "t.json")


def test_unlisted_and_missing_files_are_reported(session_dir: Path, tmp_path: Path) -> None:
    copy = shutil.copytree(session_dir, tmp_path / "s")
    (copy / "trial_000001.mcap").unlink()
    shutil.copy(copy / "trial_000003.mcap", copy / "trial_000007.mcap")
    s = open_session(copy)
    text = "\n".join(s.problems)
    assert "trial_000001.mcap: listed in metadata.yaml but missing" in text
    assert "trial_000007.mcap: not listed" in text
    assert "record says 3" in text


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_every_compression_reads_back(tmp_path: Path, compression: Literal["none", "zstd"]) -> None:
    path = record_session(tmp_path / "s", n_trials=2, compression=compression)
    s = open_session(path)
    np.testing.assert_array_equal(s.cloud(1, "grasp"), grasp_cloud(1))


def test_listing_uses_the_trial_index_and_checks_it_against_the_files(tmp_path: Path) -> None:
    path = record_session(tmp_path / "indexed", n_trials=4)
    session = open_session(path)
    reference = session.trials
    # listed from trials.jsonl: only the first file is opened (session metadata), no other
    opened = [tf.path.name for tf in session._files if "_record_json" not in tf.__dict__]
    assert opened == ["trial_000000.mcap"]
    # a file that changed since it was indexed is read from its own bytes instead
    victim = path / "trial_000002.mcap"
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])
    again = open_session(path)
    assert again.trials.filter(pl.col("trial") == 2)["status"].item() == "salvaged"
    assert (
        again.trials.filter(pl.col("trial") != 2)
        .drop("status")
        .equals(reference.filter(pl.col("trial") != 2).drop("status"))
    )
    # a torn last index line is ignored, not fatal
    index = path / layout.TRIAL_INDEX_FILE
    index.write_text(index.read_text()[:-40])
    assert open_session(path).trials.height == reference.height
