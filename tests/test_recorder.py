"""SessionRecorder: format, interop with rosbags and mcap readers, determinism, misuse."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from comgrasp import wellknown as wk
from comgrasp.errors import RecorderError
from comgrasp.msgs import typestore
from comgrasp.recorder import SessionRecorder
from comgrasp.recorder import ros_messages as rm
from comgrasp.recorder.buffer_pool import BufferPool
from comgrasp.records import GraspCandidate, Pose, Transform
from comgrasp.storage import layout, mcap_scan
from factories import action_record, bar_candidates, outcome_record
from same_bytes import assert_same_bytes, digest

CONFIG: dict[str, Any] = {"seed": 7, "object_id": "bar_a", "strategy": wk.STRATEGY_MAJOR_AXIS}
OBJECT: dict[str, Any] = {"object_id": "bar_a", "mass_kg": 0.21, "com_m": [0.01, 0.0, 0.0]}
CALIB: dict[str, Any] = {"tcp_from_camera": [[1.0, 0.0, 0.0, 0.0]]}
STL = b"solid bar\nendsolid bar\n"
S = 1_000_000_000


def _candidates() -> list[GraspCandidate]:
    return bar_candidates(grasp_orientation_xyzw=(1.0, 0.0, 0.0, 0.0))


def _cloud(seed: int, shape: tuple[int, ...]) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    rng = np.random.default_rng(seed)
    points = rng.normal(size=shape).astype(np.float32)
    points.reshape(-1, 3)[::7] = np.nan
    rgb = rng.integers(0, 256, size=shape, dtype=np.uint8)
    return points, rgb


def record_session(
    path: Path,
    *,
    compression: str = "lz4",
    episodes: int = 2,
    trials_per_episode: int = 2,
    **kwargs: Any,
) -> SessionRecorder:
    """Record a small deterministic session; returns the (closed) recorder."""
    rec = SessionRecorder(
        path,
        config=kwargs.pop("config", CONFIG),
        object_info=OBJECT,
        calibration=kwargs.pop("calibration", CALIB),
        session_info={"created_ns": 5, "operator": "twin"},
        compression=compression,  # type: ignore[arg-type]
        **kwargs,
    )
    with rec:
        rec.attach_mesh("bar_a", STL)
        rec.log_tf(
            [Transform(wk.FRAME_TCP, wk.FRAME_IN_HAND_OPTICAL, (0.0, 0.0, 0.05), (0, 0, 0, 1), 0)],
            static=True,
        )
        for ep in range(episodes):
            t0 = (ep + 1) * 100 * S
            rec.begin_episode(ep, stamp_ns=t0)
            scene, _ = _cloud(ep, (50, 3))
            rec.log_cloud(
                wk.TOPIC_CLOUD_SCENE, scene, frame_id=wk.FRAME_SCENE_OPTICAL, stamp_ns=t0 + 1
            )
            rec.log_candidates(
                _candidates(), object_id="bar_a", strategy=wk.STRATEGY_MAJOR_AXIS, stamp_ns=t0 + 2
            )
            rec.log_pose(
                wk.TOPIC_OBJECT_POSE, Pose((0.4, 0.0, 0.0)), frame_id=wk.FRAME_BASE, stamp_ns=t0 + 3
            )
            for k in range(trials_per_episode):
                ts = t0 + (k + 1) * S
                trial = rec.begin_trial(episode=ep, stamp_ns=ts)
                rec.log_action(
                    action_record(
                        ep,
                        trial,
                        k,
                        state_key="bar_a|0|0",
                        explored=k == 1,
                        q_values=(0.0,) * 5,
                    ),
                    stamp_ns=ts + 1,
                )
                points, rgb = _cloud(100 + trial, (12, 16, 3))
                rec.log_cloud(
                    wk.TOPIC_CLOUD_GRASP,
                    points,
                    rgb=rgb,
                    frame_id=wk.FRAME_IN_HAND_OPTICAL,
                    stamp_ns=ts + 2,
                )
                rec.log_event(wk.EVENT_GRASP_CLOSED, stamp_ns=ts + 3)
                rec.log_tf(
                    [Transform(wk.FRAME_BASE, wk.FRAME_TCP, (0.3, 0.0, 0.2), (0, 0, 0, 1), ts + 4)]
                )
                rec.log_cloud(
                    wk.TOPIC_CLOUD_LIFT, points, frame_id=wk.FRAME_IN_HAND_OPTICAL, stamp_ns=ts + 5
                )
                rec.log_outcome(
                    outcome_record(
                        ep, trial, k, delta_theta_deg=-2.5, delta_z_m=-0.001, n_lift=1900
                    ),
                    stamp_ns=ts + 6,
                )
                rec.end_trial(stamp_ns=ts + 7)
            rec.end_episode(stamp_ns=t0 + 50 * S)
    return rec


def read_file(path: Path) -> dict[str, Any]:
    """Every decoded message, metadata record and attachment of one trial file."""
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        messages = [
            (channel.topic, schema.name if schema else "", message.log_time, decoded)
            for schema, channel, message, decoded in reader.iter_decoded_messages()
        ]
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
        summary = reader.get_summary()
        header = reader.get_header()
    return {
        "messages": messages,
        "metadata": metadata,
        "attachments": attachments,
        "summary": summary,
        "header": header,
    }


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "session_a"
    record_session(path)
    return path


def test_cloud_cdr_equals_rosbags_serialization() -> None:
    store = typestore()
    for shape in [(5, 7, 3), (11, 3), (0, 3), (1, 1, 3)]:
        for with_rgb in (False, True):
            points, rgb = _cloud(3, shape)
            cloud = rm.copy_cloud(points, rgb if with_rgb else None)
            ours = bytes(rm.cloud_cdr(cloud, frame_id="cam", stamp_ns=12 * S + 34))
            msg = rm.pointcloud2(cloud, frame_id="cam", stamp_ns=12 * S + 34)
            assert ours == bytes(store.serialize_cdr(msg, wk.TYPE_POINTCLOUD2))
            back: Any = store.deserialize_cdr(ours, wk.TYPE_POINTCLOUD2)
            assert (back.height, back.width) == (
                (shape[0], shape[1]) if len(shape) == 3 else (1, shape[0])
            )
            assert back.point_step == (16 if with_rgb else 12)
            assert back.is_dense == (not np.isnan(points).any())
            # the point bytes, built independently: xyz words, then 0x00RRGGBB little endian
            words = points.reshape(-1, 3).astype("<f4").view("<u4")
            if with_rgb:
                c = rgb.reshape(-1, 3).astype("<u4")
                packed = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
                words = np.column_stack([words, packed]).astype("<u4")
            assert back.data.tobytes() == words.tobytes()


@pytest.mark.parametrize("with_rgb", [True, False])
def test_compiled_packing_gives_the_numpy_bytes_and_is_dense(
    with_rgb: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The numba kernels and the portable numpy path write the same message, NaN flag included
    (quiet, signalling and negative NaNs are holes; infinities are not)."""
    points, rgb = _cloud(11, (6, 9, 3))
    words = points.reshape(-1).view(np.uint32)
    words[1], words[5], words[8] = 0x7F800001, 0xFFC00000, 0x7FBFFFFF  # sNaN, -qNaN, sNaN
    points.reshape(-1)[2] = np.inf
    finite = np.nan_to_num(points, nan=0.5)
    for cloud_points in (points, finite):
        cloud = rm.copy_cloud(cloud_points, rgb if with_rgb else None)
        compiled = bytes(rm.cloud_cdr(cloud, frame_id="cam", stamp_ns=7))
        with monkeypatch.context() as patch:
            patch.setattr(rm, "COMPILED_PACKING", False)
            portable = bytes(rm.cloud_cdr(cloud, frame_id="cam", stamp_ns=7))
        assert compiled == portable
        msg: Any = typestore().deserialize_cdr(compiled, wk.TYPE_POINTCLOUD2)
        assert msg.is_dense == (cloud_points is finite)


def test_layout_and_metadata_yaml(session: Path) -> None:
    names = sorted(p.name for p in session.iterdir())
    assert names == [layout.OWNER_FILE, "metadata.yaml"] + [
        f"trial_{i:06d}.mcap" for i in range(4)
    ] + [layout.TRIAL_INDEX_FILE]
    index = [
        json.loads(line) for line in (session / layout.TRIAL_INDEX_FILE).read_text().splitlines()
    ]
    assert [e["file"] for e in index] == [f"trial_{i:06d}.mcap" for i in range(4)]
    assert all(e["size"] == (session / e["file"]).stat().st_size for e in index)
    info = yaml.safe_load((session / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] >= 5
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == [f"trial_{i:06d}.mcap" for i in range(4)]
    assert info["custom_data"]["comgrasp.format_version"] == wk.FORMAT_VERSION
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert counts[wk.TOPIC_TF_STATIC] == 4  # repeated in every file
    assert counts[wk.TOPIC_CLOUD_SCENE] == 2  # once per episode, not latched
    assert counts[wk.TOPIC_CANDIDATES] == 4  # latched: every trial file of its episode
    assert counts[wk.TOPIC_CLOUD_GRASP] == 4
    assert info["message_count"] == sum(f["message_count"] for f in info["files"])


def test_every_message_reads_with_rosbags_anyreader(session: Path) -> None:
    info = yaml.safe_load((session / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    store = get_typestore(Stores.ROS2_HUMBLE)  # knows nothing of comgrasp_msgs
    assert "comgrasp_msgs/msg/GraspOutcome" not in store.types
    seen: dict[str, int] = {}
    with AnyReader([session], default_typestore=store) as reader:
        for connection, _, raw in reader.messages():
            msg: Any = reader.deserialize(raw, connection.msgtype)
            seen[connection.topic] = seen.get(connection.topic, 0) + 1
            if connection.topic == wk.TOPIC_OUTCOME:
                assert msg.reward == 120.0 and msg.delta_theta_deg == -2.5
    expected = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert seen == expected


def test_every_message_decodes_with_mcap_ros2(session: Path) -> None:
    for i, path in enumerate(sorted(session.glob("*.mcap"))):
        content = read_file(path)
        assert content["header"].profile == wk.PROFILE
        assert content["header"].library.startswith("comgrasp ")
        assert content["summary"].statistics.message_count == len(content["messages"])
        assert content["summary"].chunk_indexes
        meta = content["metadata"]
        assert set(meta) == {
            wk.METADATA_SESSION,
            wk.METADATA_CONFIG,
            wk.METADATA_CALIBRATION,
            wk.METADATA_OBJECT,
            wk.METADATA_TRIAL,
        }
        assert json.loads(meta[wk.METADATA_CONFIG]["json"]) == CONFIG
        assert json.loads(meta[wk.METADATA_OBJECT]["json"]) == OBJECT
        session_rec = json.loads(meta[wk.METADATA_SESSION]["json"])
        assert session_rec["format_version"] == wk.FORMAT_VERSION
        assert session_rec["session"] == "session_a" and session_rec["created_ns"] == 5
        row = json.loads(meta[wk.METADATA_TRIAL]["json"])
        assert (row["trial"], row["episode"], row["status"]) == (i, i // 2, "complete")
        assert row["action"] == i % 2 and row["grasp_offset"] == pytest.approx(0.01 * (i % 2 - 2))
        assert row["reward"] == 120.0 and row["object_id"] == "bar_a"
        assert meta[wk.METADATA_TRIAL]["trial"] == str(i)
        assert content["attachments"] == {"mesh/bar_a.stl": ("model/stl", STL)}
        topics = [m[0] for m in content["messages"]]
        assert topics.count(wk.TOPIC_TF_STATIC) == 1
        assert topics.count(wk.TOPIC_CANDIDATES) == 1
        assert topics.count(wk.TOPIC_CLOUD_SCENE) == (1 if i % 2 == 0 else 0)
        events = [m[3].event for m in content["messages"] if m[0] == wk.TOPIC_TRIAL_EVENT]
        assert wk.EVENT_TRIAL_BEGIN in events and events[-1] == wk.EVENT_TRIAL_END


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_cloud_roundtrip_per_compression(tmp_path: Path, compression: str) -> None:
    record_session(tmp_path / "s", compression=compression, episodes=1, trials_per_episode=1)
    content = read_file(tmp_path / "s" / "trial_000000.mcap")
    clouds = {m[0]: m[3] for m in content["messages"] if m[1] == wk.TYPE_POINTCLOUD2}
    points, rgb = _cloud(100, (12, 16, 3))
    grasp = clouds[wk.TOPIC_CLOUD_GRASP]
    assert (grasp.height, grasp.width, grasp.point_step, grasp.is_dense) == (12, 16, 16, False)
    assert [f.name for f in grasp.fields] == ["x", "y", "z", "rgb"]
    data = bytes(grasp.data)
    xyz = np.frombuffer(data, dtype="<f4").reshape(12, 16, 4)[..., :3]
    np.testing.assert_array_equal(xyz, points)
    packed = np.frombuffer(data, dtype="<u4").reshape(12, 16, 4)[..., 3]
    assert np.array_equal((packed >> 16) & 255, rgb[..., 0])
    lift = clouds[wk.TOPIC_CLOUD_LIFT]
    assert (lift.point_step, [f.name for f in lift.fields]) == (12, ["x", "y", "z"])
    scene = clouds[wk.TOPIC_CLOUD_SCENE]
    assert (scene.height, scene.width) == (1, 50)
    chunks = content["summary"].chunk_indexes
    assert {c.compression for c in chunks} == {"" if compression == "none" else compression}


def test_same_calls_give_identical_bytes(tmp_path: Path) -> None:
    for name in ("a", "b"):
        record_session(tmp_path / name / "session", episodes=1)
    files_a = sorted((tmp_path / "a" / "session").iterdir())
    files_b = sorted((tmp_path / "b" / "session").iterdir())
    assert [p.name for p in files_a] == [p.name for p in files_b]
    for pa, pb in zip(files_a, files_b, strict=True):
        assert_same_bytes(pa, pb)


def test_caller_may_reuse_arrays_after_log_cloud(tmp_path: Path) -> None:
    points = np.ones((4, 5, 3), dtype=np.float32)
    with SessionRecorder(tmp_path / "s", config=CONFIG, queue_size=1) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        for i in range(20):
            points[...] = i
            rec.log_cloud(wk.TOPIC_CLOUD_GRASP, points, frame_id="cam", stamp_ns=2 + i)
        points[...] = -1.0
        rec.end_trial(stamp_ns=100)
    content = read_file(tmp_path / "s" / "trial_000000.mcap")
    values = [
        float(np.frombuffer(bytes(m[3].data), dtype="<f4")[0])
        for m in content["messages"]
        if m[0] == wk.TOPIC_CLOUD_GRASP
    ]
    assert values == [float(i) for i in range(20)]  # none dropped, none overwritten


def test_refuses_to_overwrite_existing_session(session: Path) -> None:
    before = {p.name: digest(p) for p in session.iterdir()}
    with pytest.raises(RecorderError, match="refusing to overwrite") as err:
        SessionRecorder(session, config=CONFIG)
    assert str(session) in str(err.value)
    assert {p.name: digest(p) for p in session.iterdir()} == before


def test_overwrite_replaces_only_after_first_trial(tmp_path: Path) -> None:
    path = tmp_path / "s"
    record_session(path, episodes=1)
    old = digest(path / "trial_000001.mcap")
    with SessionRecorder(path, config=CONFIG, overwrite=True) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        assert digest(path / "trial_000001.mcap") == old  # old still in place
        rec.end_trial(stamp_ns=2)
        # moved in with its lock, still held: no other writer until close
        assert sorted(p.name for p in path.iterdir()) == sorted(
            [
                layout.OWNER_FILE,
                "metadata.yaml",
                "trial_000000.mcap",
                layout.TRIAL_INDEX_FILE,
                layout.LOCK_FILE,
            ]
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]
    assert not (path / layout.LOCK_FILE).exists()  # removed by a clean close
    # Overwrite that records nothing keeps the old session.
    before = {p.name: digest(p) for p in path.iterdir()}
    SessionRecorder(path, config=CONFIG, overwrite=True).close()
    assert {p.name: digest(p) for p in path.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s"]


def test_resume_appends_when_fingerprint_matches(tmp_path: Path) -> None:
    path = tmp_path / "s"
    first = record_session(path, episodes=1)
    resumed = record_session(path, episodes=1, resume=True, config={**CONFIG, "seed": 8})
    assert first.fingerprint == resumed.fingerprint
    assert resumed.trials_written == 2
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == [f"trial_{i:06d}.mcap" for i in range(4)]
    row = json.loads(read_file(path / "trial_000003.mcap")["metadata"][wk.METADATA_TRIAL]["json"])
    assert row["trial"] == 3
    with AnyReader([path]) as reader:
        assert reader.message_count == info["message_count"]


def test_resume_refuses_other_calibration_or_config(tmp_path: Path) -> None:
    path = tmp_path / "s"
    record_session(path, episodes=1, trials_per_episode=1)
    with pytest.raises(RecorderError, match="calibration"):
        SessionRecorder(path, config=CONFIG, object_info=OBJECT, calibration={"x": 1}, resume=True)
    with pytest.raises(RecorderError, match="config"):
        SessionRecorder(
            path,
            config={**CONFIG, "strategy": "grid"},
            object_info=OBJECT,
            calibration=CALIB,
            resume=True,
        )


def test_exception_inside_with_aborts_trial(tmp_path: Path) -> None:
    path = tmp_path / "s"
    with pytest.raises(ZeroDivisionError), SessionRecorder(path, config=CONFIG) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=10)
        rec.log_event(wk.EVENT_GRASP_CLOSED, stamp_ns=20)
        _ = 1 / 0
    content = read_file(path / "trial_000000.mcap")
    row = json.loads(content["metadata"][wk.METADATA_TRIAL]["json"])
    assert row["status"] == "aborted" and "ZeroDivisionError" in row["detail"]
    assert row["reward"] is None and row["end_ns"] == 20
    events = [m[3].event for m in content["messages"] if m[0] == wk.TOPIC_TRIAL_EVENT]
    assert events[-1] == wk.EVENT_TRIAL_ABORTED


def test_misuse_gets_clear_errors(tmp_path: Path) -> None:
    with SessionRecorder(tmp_path / "s", config=CONFIG) as rec:
        with pytest.raises(RecorderError, match="needs an open trial"):
            rec.log_action(action_record(0, 0, 0, epsilon=0.1), stamp_ns=1)
        with pytest.raises(RecorderError, match="open episode"):
            rec.begin_trial(episode=3, stamp_ns=1)
        rec.begin_episode(0, stamp_ns=0)
        with pytest.raises(RecorderError, match="next trial index is 0"):
            rec.begin_trial(episode=0, trial=5, stamp_ns=1)
        with pytest.raises(RecorderError, match=r"\(H, W, 3\) or \(N, 3\)"):
            rec.log_cloud(wk.TOPIC_CLOUD_GRASP, np.zeros((4, 2)), frame_id="c", stamp_ns=1)
        with pytest.raises(RecorderError, match="stamp_ns"):
            rec.log_event("x", stamp_ns=-1)
    with pytest.raises(RecorderError, match="closed"):
        rec.log_event("x", stamp_ns=1)


def test_writer_error_surfaces_in_caller(tmp_path: Path) -> None:
    rec = SessionRecorder(tmp_path / "s", config=CONFIG)
    rec.begin_episode(0, stamp_ns=0)
    rec.begin_trial(episode=0, stamp_ns=1)
    rec.log_pose(wk.TOPIC_TF, Pose((0.0, 0.0, 0.0)), frame_id="a", stamp_ns=2)
    rec.log_tf([Transform("a", "b", (0.0, 0.0, 0.0), (0, 0, 0, 1), 3)])  # /tf already a pose
    with pytest.raises(RecorderError, match="already carries"):
        rec.end_trial(stamp_ns=4)
    with pytest.raises(RecorderError):
        rec.close()
    assert not (tmp_path / "s" / "trial_000000.mcap").exists()


def test_log_message_and_calls_from_two_threads(tmp_path: Path) -> None:
    import threading

    store = typestore()
    text = store.types["std_msgs/msg/String"]
    with SessionRecorder(tmp_path / "s", config=CONFIG) as rec:
        rec.begin_episode(0, stamp_ns=0)
        rec.begin_trial(episode=0, stamp_ns=1)
        msg: Any = text(data="hello")
        rec.log_message("/bridge/note", "std_msgs/msg/String", msg, stamp_ns=2)
        msg.data = "changed after the call"  # serialized at the call: not what is stored
        with pytest.raises(RecorderError, match="cannot serialize"):
            rec.log_message("/bridge/bad", "std_msgs/msg/String", object(), stamp_ns=3)

        def log_events(offset: int) -> None:
            for i in range(50):
                rec.log_event("tick", stamp_ns=10 + offset + 2 * i)

        threads = [threading.Thread(target=log_events, args=(k,)) for k in (0, 1)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        rec.end_trial(stamp_ns=1000)
    content = read_file(tmp_path / "s" / "trial_000000.mcap")
    notes = [m[3].data for m in content["messages"] if m[0] == "/bridge/note"]
    assert notes == ["hello"]
    ticks = sorted(
        m[2] for m in content["messages"] if m[0] == wk.TOPIC_TRIAL_EVENT and m[3].event == "tick"
    )
    assert ticks == list(range(10, 110))


def test_unserializable_config_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    with pytest.raises(RecorderError, match="not JSON-serializable"):
        SessionRecorder(tmp_path / "s", config={"seed": object()})
    assert not (tmp_path / "s").exists()


def _raw_messages(path: Path, *, seeking: bool) -> list[tuple[str, int, bytes]]:
    """(topic, log time, CDR) in file order, with every CRC checked."""
    with open(path, "rb") as stream:
        if seeking:
            reader: Any = make_reader(stream, validate_crcs=True)
        else:
            reader = NonSeekingReader(stream, validate_crcs=True)  # linear, like a pipe
        return [
            (channel.topic, message.log_time, bytes(message.data))
            for _, channel, message in reader.iter_messages(log_time_order=False)
        ]


@pytest.mark.parametrize("compression", ["none", "lz4"])
def test_large_messages_are_standard_indexed_chunks(tmp_path: Path, compression: str) -> None:
    """Clouds of at least chunk_size go out as their own chunk without copies (lz4: one
    frame compressed from the payload's buffer): same file content.

    Every reader sees what the library's own chunking gives: mcap's indexed and linear readers
    (CRCs checked), our scanner (indexes, time ranges, CRCs) and rosbags; a flipped payload
    byte is caught by the chunk CRC.
    """
    record_session(tmp_path / "copied", compression=compression, episodes=1, chunk_size=1 << 30)
    record_session(tmp_path / "direct", compression=compression, episodes=1, chunk_size=256)
    for name in ("trial_000000.mcap", "trial_000001.mcap"):
        copied, direct = tmp_path / "copied" / name, tmp_path / "direct" / name
        want = _raw_messages(copied, seeking=True)
        assert sorted(_raw_messages(direct, seeking=True)) == sorted(want)
        assert _raw_messages(direct, seeking=False) == _raw_messages(copied, seeking=False)
        scan = mcap_scan.scan_bytes(direct.read_bytes())
        assert scan.ok, scan.problems()
        with open(direct, "rb") as stream:
            summary = make_reader(stream).get_summary()
        assert summary is not None and summary.statistics is not None
        cloud_ids = {
            i
            for i, c in summary.channels.items()
            if c.topic in (wk.TOPIC_CLOUD_GRASP, wk.TOPIC_CLOUD_LIFT)
        }
        clouds = [c for c in summary.chunk_indexes if set(c.message_index_offsets) <= cloud_ids]
        assert len(clouds) == 2  # the grasp and the lift cloud, a chunk each
        assert {c.compression for c in clouds} == {"" if compression == "none" else compression}
        assert summary.statistics.message_count == len(want)
        assert summary.statistics.chunk_count == len(summary.chunk_indexes)
        data = bytearray(direct.read_bytes())
        data[clouds[0].chunk_start_offset + clouds[0].chunk_length - 100] ^= 0xFF
        with pytest.raises(Exception, match=r"(?i)crc|lz4|frame|decompress"):
            _raw_messages_of(bytes(data))
    with AnyReader([tmp_path / "direct"]) as reader:
        direct_msgs = sorted((c.topic, t, bytes(raw)) for c, t, raw in reader.messages())
    with AnyReader([tmp_path / "copied"]) as reader:
        assert direct_msgs == sorted((c.topic, t, bytes(raw)) for c, t, raw in reader.messages())


def _raw_messages_of(data: bytes) -> list[bytes]:
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    return [bytes(m.data) for _, _, m in reader.iter_messages(log_time_order=False)]


def test_pooled_cloud_buffers_are_reused_and_never_overwrite_kept_messages(
    tmp_path: Path,
) -> None:
    """Uncompressed clouds recycle their buffers; a latched scene cloud keeps its own bytes."""
    clouds = [_cloud(200 + i, (24, 32, 3)) for i in range(12)]
    with SessionRecorder(tmp_path / "s", config=CONFIG, compression="none", chunk_size=512) as rec:
        rec.begin_episode(0, stamp_ns=1)
        scene, _ = _cloud(7, (24, 32, 3))
        rec.log_cloud(wk.TOPIC_CLOUD_SCENE, scene, frame_id=wk.FRAME_SCENE_OPTICAL, stamp_ns=2)
        for trial in range(3):
            rec.begin_trial(episode=0, stamp_ns=10 + 10 * trial)
            for k in range(4):
                points, rgb = clouds[4 * trial + k]
                rec.log_cloud(
                    wk.TOPIC_CLOUD_GRASP,
                    points,
                    rgb=rgb,
                    frame_id=wk.FRAME_IN_HAND_OPTICAL,
                    stamp_ns=11 + 10 * trial + k,
                )
            rec.end_trial(stamp_ns=19 + 10 * trial)
        pool = rec._pool
    assert pool.reused > 0  # steady state: the same memory again
    got: list[NDArray[np.float32]] = []
    scenes: list[bytes] = []
    for trial in range(3):
        for topic, _, data in _raw_messages(
            tmp_path / "s" / f"trial_{trial:06d}.mcap", seeking=True
        ):
            if topic == wk.TOPIC_CLOUD_SCENE:
                scenes.append(data)
            elif topic == wk.TOPIC_CLOUD_GRASP:
                msg = typestore().deserialize_cdr(data, wk.TYPE_POINTCLOUD2)
                got.append(np.frombuffer(bytes(msg.data), "<f4").reshape(24, 32, 4)[..., :3])
    for (points, _), recorded in zip(clouds, got, strict=True):
        np.testing.assert_array_equal(recorded, points)
    assert len(scenes) == 1  # the scene cloud belongs to the episode's first trial
    scene_msg = typestore().deserialize_cdr(scenes[0], wk.TYPE_POINTCLOUD2)
    np.testing.assert_array_equal(
        np.frombuffer(bytes(scene_msg.data), "<f4").reshape(24, 32, 3), scene
    )


def test_buffer_pool_reuses_by_size_and_keeps_at_most_its_limit() -> None:
    pool = BufferPool(max_free_bytes=100)
    a = pool.take(60)
    assert a.nbytes == 60 and pool.allocated == 1
    pool.give(a)
    assert pool.take(60) is a and pool.reused == 1
    assert pool.take(30) is not a  # another size: a new buffer
    pool.give(a)
    pool.give(np.empty(60, np.uint8))  # over the limit: left to the allocator
    assert pool.free_bytes == 60
    pool.give_view(memoryview(b"not pooled"))  # ignored
    assert pool.free_bytes == 60
    with pytest.raises(ValueError, match="max_free_bytes"):
        BufferPool(max_free_bytes=-1)
