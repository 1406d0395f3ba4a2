"""``comgrasp import bag``: ROS 1 / ROS 2 bags mapped onto sessions, other topics copied."""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from typer.testing import CliRunner

from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_session
from comgrasp.cli import app
from comgrasp.errors import ImportDataError
from comgrasp.importers.bag import import_bag, read_boundaries
from comgrasp.importers.topic_map import TopicMap, load_topic_map
from comgrasp.msgs import typestore
from comgrasp.msgs.convert import outcome_of
from comgrasp.msgs.pointcloud2 import cloud_of
from factories import action_record, outcome_record
from same_bytes import assert_same_trees

FOREIGN = "lab_msgs/msg/GripperState"
FOREIGN_MSG = "float64 width_m\nstring mode\nuint8[] raw\n"
S = 1_000_000_000
# one trial: begin at 1 s, grasp cloud at 1.2 s, lift cloud at 1.8 s, end at 2 s; second 3..4 s
EVENTS = [
    (1 * S, "trial_begin"),
    (2 * S, "trial_end"),
    (3 * S, "trial_begin"),
    (4 * S, "trial_end"),
]
CLOUD_TIMES = [int(1.2 * S), int(1.5 * S), int(1.8 * S), int(3.2 * S), int(3.8 * S)]


def _store(ros1: bool) -> Any:
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(FOREIGN_MSG, FOREIGN))
    if "tf2_msgs/msg/TFMessage" not in store.fielddefs:  # not in rosbags' Noetic store
        tf_msg = "geometry_msgs/TransformStamped[] transforms\n"
        store.register(get_types_from_msg(tf_msg, "tf2_msgs/msg/TFMessage"))
    return store


def _header(store: Any, stamp_ns: int, frame: str) -> Any:
    t = store.types["builtin_interfaces/msg/Time"](sec=stamp_ns // S, nanosec=stamp_ns % S)
    kw: dict[str, Any] = {"stamp": t, "frame_id": frame}
    if any(name == "seq" for name, _ in store.fielddefs["std_msgs/msg/Header"][1]):
        kw["seq"] = 0
    return store.types["std_msgs/msg/Header"](**kw)


def _points(k: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(k)
    xyz = rng.uniform(-0.1, 0.3, (40, 3))
    rgb = rng.integers(0, 256, (40, 3)).astype(np.uint8)
    return xyz, rgb


def _cloud(store: Any, stamp_ns: int, k: int) -> Any:
    """A PointCloud2 unlike ours: FLOAT64 x, y, z, packed float32 rgb, 4 padding bytes."""
    xyz, rgb = _points(k)
    rec = np.zeros(len(xyz), dtype=[("xyz", "<f8", 3), ("rgb", "<u4"), ("pad", "<u4")])
    rec["xyz"] = xyz
    rec["rgb"] = (
        (rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2]
    )
    field = store.types["sensor_msgs/msg/PointField"]
    fields = [field(name=n, offset=8 * i, datatype=8, count=1) for i, n in enumerate("xyz")]
    fields.append(field(name="rgb", offset=24, datatype=7, count=1))
    return store.types["sensor_msgs/msg/PointCloud2"](
        header=_header(store, stamp_ns, "/lab_camera"),
        height=1,
        width=len(xyz),
        fields=fields,
        is_bigendian=False,
        point_step=32,
        row_step=32 * len(xyz),
        data=np.frombuffer(rec.tobytes(), np.uint8).copy(),
        is_dense=True,
    )


def _tf(store: Any, stamp_ns: int, parent: str, child: str) -> Any:
    t = store.types
    vec = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.1)
    quat = t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    ts = t["geometry_msgs/msg/TransformStamped"](
        header=_header(store, stamp_ns, parent),
        child_frame_id=child,
        transform=t["geometry_msgs/msg/Transform"](translation=vec, rotation=quat),
    )
    return t["tf2_msgs/msg/TFMessage"](transforms=[ts])


def write_bag(path: Path, *, ros1: bool) -> Path:
    """A small lab bag: events, in-hand clouds, TF, a foreign gripper type, a plain string."""
    store = _store(ros1)
    items: list[tuple[str, str, int, Any]] = []
    string = store.types["std_msgs/msg/String"]
    for stamp, name in EVENTS:
        items.append(("/lab/events", "std_msgs/msg/String", stamp, string(data=name)))
    for k, stamp in enumerate(CLOUD_TIMES):
        items.append(
            ("/lab/in_hand", "sensor_msgs/msg/PointCloud2", stamp, _cloud(store, stamp, k))
        )
    items.append(
        ("/tf_static", "tf2_msgs/msg/TFMessage", 10, _tf(store, 10, "link_base", "link_tcp"))
    )
    for stamp in (int(1.1 * S), int(3.1 * S)):
        items.append(("/tf", "tf2_msgs/msg/TFMessage", stamp, _tf(store, stamp, "link_tcp", "cam")))
    gripper = store.types[FOREIGN]
    for k, stamp in enumerate((int(1.3 * S), int(3.3 * S), int(5 * S))):
        raw = np.arange(k + 3, dtype=np.uint8)
        items.append(
            ("/lab/gripper", FOREIGN, stamp, gripper(width_m=0.01 * k, mode="hold", raw=raw))
        )
    items.sort(key=lambda x: x[2])
    if ros1:
        with Writer1(path) as w:
            conns: dict[str, Any] = {}
            for topic, typ, stamp, msg in items:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, typ, typestore=store)
                w.write(conns[topic], stamp, store.serialize_ros1(msg, typ))
    else:
        with Writer2(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
            conns = {}
            for topic, typ, stamp, msg in items:
                if topic not in conns:
                    conns[topic] = w.add_connection(topic, typ, typestore=store)
                w.write(conns[topic], stamp, store.serialize_cdr(msg, typ))
    return path


MAP = TopicMap(in_hand_cloud="/lab/in_hand", trial_events="/lab/events")


@pytest.fixture(scope="module", params=["ros1", "ros2-mcap"])
def lab_bag(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("bag")
    ros1 = request.param == "ros1"
    return write_bag(root / ("lab.bag" if ros1 else "lab"), ros1=ros1)


def test_events_make_trials_and_in_hand_clouds_become_grasp_and_lift(
    lab_bag: Path, tmp_path: Path
) -> None:
    result = import_bag(lab_bag, tmp_path / "s", topic_map=MAP)
    assert result.trials == 2
    assert result.dropped_messages == 1  # the gripper message at 5 s, after the last trial
    session = open_session(tmp_path / "s")
    assert session.trials["trial"].to_list() == [0, 1]
    assert session.trials["start_ns"].to_list() == [1 * S, 3 * S]
    assert session.trials["end_ns"].to_list() == [2 * S, 4 * S]
    for trial, (g, lift) in enumerate(((0, 2), (3, 4))):
        grasp = session.cloud_message(trial, "grasp")
        xyz, rgb = _points(g)
        np.testing.assert_allclose(grasp.points, xyz.astype(np.float32))
        assert grasp.rgb is not None and np.array_equal(grasp.rgb, rgb)
        assert grasp.frame_id == "lab_camera" and grasp.stamp_ns == CLOUD_TIMES[g]
        np.testing.assert_allclose(
            session.cloud(trial, "lift"), _points(lift)[0].astype(np.float32)
        )
    # the middle in-hand cloud of trial 0 is copied through under its own topic
    topics = session.info()["topics"]
    assert topics["/lab/in_hand"]["count"] == 1
    # TF: static repeated, dynamic found by lookups
    np.testing.assert_allclose(
        session.tf("link_base", "cam", int(1.1 * S), trial=0)[:3, 3], [0, 0, 0.2]
    )


def test_foreign_type_is_copied_with_its_schema(lab_bag: Path, tmp_path: Path) -> None:
    import_bag(lab_bag, tmp_path / "s", topic_map=MAP)
    with AnyReader([tmp_path / "s"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/lab/gripper"]
        assert conns and conns[0].msgtype == FOREIGN
        msgs: list[Any] = [
            reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(conns)
        ]
    assert [m.width_m for m in msgs] == [0.0, 0.01]
    assert [m.raw.tolist() for m in msgs] == [[0, 1, 2], [0, 1, 2, 3]]
    if lab_bag.suffix != ".bag":  # ROS 2 input: payload bytes come through unchanged
        src = _store(False)
        with open(tmp_path / "s" / "trial_000000.mcap", "rb") as f:
            out = [
                (s.name if s else "", s.data.decode() if s else "", m.data)
                for s, c, m in make_reader(f).iter_messages(topics=["/lab/gripper"])
            ]
        gripper = src.types[FOREIGN](width_m=0.0, mode="hold", raw=np.arange(3, dtype=np.uint8))
        assert out[0][0] == FOREIGN and "float64 width_m" in out[0][1]
        assert out[0][2] == bytes(src.serialize_cdr(gripper, FOREIGN))


def test_boundaries_csv_gives_trials_with_actions(lab_bag: Path, tmp_path: Path) -> None:
    csv_path = tmp_path / "trials.csv"
    csv_path.write_text(
        "start_ns,end_ns,episode,trial,action,state_key\n"
        f"{3 * S},{4 * S},1,7,2,bar|yaw=0|off=0\n{1 * S},{2 * S},0,3,1,bar|yaw=0|off=0\n"
    )
    tmap = TopicMap(grasp_cloud="/lab/in_hand", boundaries=csv_path)
    result = import_bag(lab_bag, tmp_path / "s", topic_map=tmap)
    trials = open_session(tmp_path / "s").trials
    assert result.trials == 2
    assert trials["episode"].to_list() == [0, 1]
    assert trials["action"].to_list() == [1, 2]
    assert trials["state_key"].to_list() == ["bar|yaw=0|off=0"] * 2


def test_no_map_and_no_boundaries_is_one_trial_over_the_whole_bag(
    lab_bag: Path, tmp_path: Path
) -> None:
    result = import_bag(lab_bag, tmp_path / "s")
    assert result.trials == 1 and result.dropped_messages == 0
    info = open_session(tmp_path / "s").info()
    assert info["topics"]["/lab/in_hand"]["count"] == len(CLOUD_TIMES)
    assert info["topics"]["/lab/gripper"]["count"] == 3


def test_bad_maps_and_boundaries_write_nothing(lab_bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "s"
    with pytest.raises(ImportDataError, match="not in the bag"):
        import_bag(lab_bag, out, topic_map=TopicMap(scene_cloud="/nope"))
    with pytest.raises(ImportDataError, match="not PointCloud2"):
        import_bag(lab_bag, out, topic_map=TopicMap(scene_cloud="/lab/events"))
    bad = tmp_path / "b.csv"
    bad.write_text(f"start_ns,end_ns,episode,trial\n0,{2 * S},0,0\n{1 * S},{3 * S},0,1\n")
    with pytest.raises(ImportDataError, match="before the previous ends") as err:
        import_bag(lab_bag, out, topic_map=TopicMap(boundaries=bad))
    assert err.value.line == 3
    assert not out.exists() and not out.with_name("s.importing").exists()


def test_read_boundaries_names_line_and_column(tmp_path: Path) -> None:
    p = tmp_path / "b.csv"
    p.write_text("start_ns,end_ns,episode\n0,1,0\n")
    with pytest.raises(ImportDataError) as err:
        read_boundaries(p)
    assert err.value.column == "trial"
    p.write_text("start_ns,end_ns,episode,trial\n0,x,0,0\n")
    with pytest.raises(ImportDataError) as err:
        read_boundaries(p)
    assert (err.value.line, err.value.column) == (2, "end_ns")


def test_topic_map_yaml_and_cli(lab_bag: Path, tmp_path: Path) -> None:
    (tmp_path / "topics.yaml").write_text(
        "in_hand_cloud: /lab/in_hand\ntrial_events: /lab/events\nexclude: [/lab/gripper]\n"
    )
    assert load_topic_map(tmp_path / "topics.yaml").exclude == ("/lab/gripper",)
    (tmp_path / "bad.yaml").write_text("in_hand: /x\n")
    with pytest.raises(ImportDataError, match="unknown key"):
        load_topic_map(tmp_path / "bad.yaml")
    out = tmp_path / "s"
    args = [
        "import",
        "bag",
        str(lab_bag),
        "--map",
        str(tmp_path / "topics.yaml"),
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "2 trials, " in result.output
    assert "/lab/gripper" not in open_session(out).info()["topics"]


def test_bag_clouds_read_big_endian_and_organized() -> None:
    store = typestore()
    xyz = np.arange(24, dtype=">f4").reshape(2, 4, 3)
    field = store.types["sensor_msgs/msg/PointField"]
    msg: Any = store.types["sensor_msgs/msg/PointCloud2"](
        header=_header(store, 0, ""),
        height=2,
        width=4,
        fields=[field(name=n, offset=4 * i, datatype=7, count=1) for i, n in enumerate("xyz")],
        is_bigendian=True,
        point_step=12,
        row_step=48,
        data=np.frombuffer(xyz.tobytes(), np.uint8).copy(),
        is_dense=True,
    )
    cloud = cloud_of(msg)
    points, rgb = cloud.points, cloud.rgb
    assert points.shape == (2, 4, 3) and rgb is None
    np.testing.assert_array_equal(points, xyz.astype(np.float32))
    # rows padded to 56 bytes: the padding is skipped
    rows = np.zeros((2, 56), np.uint8)
    rows[:, :48] = np.frombuffer(xyz.tobytes(), np.uint8).reshape(2, 48)
    msg.row_step, msg.data = 56, rows.reshape(-1)
    np.testing.assert_array_equal(cloud_of(msg).points, xyz.astype(np.float32))
    msg.data = rows.reshape(-1)[:60]
    with pytest.raises(ValueError, match="bytes"):
        cloud_of(msg)


# --- interop with bags written by others ------------------------------------------------------


def _message_count(path: Path) -> int:
    with AnyReader([path]) as reader:
        return sum(c.msgcount for c in reader.connections)


@pytest.mark.parametrize("name", ["ros_numpy_test.bag", "test_bag_mcap", "test_bag_sqlite3"])
def test_shared_bags_import_with_every_message(
    shared_bags: Path, tmp_path: Path, name: str
) -> None:
    src = tmp_path / name
    if (shared_bags / name).is_dir():
        shutil.copytree(shared_bags / name, src)  # sqlite may write -wal/-shm beside the .db3
    else:
        shutil.copy(shared_bags / name, src)
    result = import_bag(src, tmp_path / "s")
    assert result.trials == 1
    assert result.messages == _message_count(src)
    session = open_session(tmp_path / "s")
    counts = {t: e["count"] for t, e in session.info()["topics"].items()}
    counts.pop(wk.TOPIC_TRIAL_EVENT)  # ours: episode_begin, trial_begin, trial_end
    assert sum(counts.values()) == result.messages
    assert session.problems == []


def test_ros1_cloud_with_uint8_colour_fields(shared_bags: Path, tmp_path: Path) -> None:
    tmap = TopicMap(grasp_cloud="/pointcloud")
    import_bag(shared_bags / "ros_numpy_test.bag", tmp_path / "s", topic_map=tmap)
    cloud = open_session(tmp_path / "s").cloud_message(0, "grasp")
    with AnyReader([shared_bags / "ros_numpy_test.bag"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/pointcloud"]
        (conn, _, raw), *_ = list(reader.messages(conns))
        msg: Any = reader.deserialize(raw, conn.msgtype)
    data = np.asarray(msg.data, np.uint8).reshape(-1, 15)
    np.testing.assert_array_equal(cloud.points, data[:, :12].copy().view("<f4"))
    assert cloud.rgb is not None and np.array_equal(cloud.rgb, data[:, 12:15])
    assert cloud.frame_id == wk.FRAME_IN_HAND_OPTICAL  # the bag's frame id is empty


def test_action_and_outcome_topics_feed_the_trials_table(tmp_path: Path) -> None:
    from comgrasp.recorder import ros_messages as rm

    store = typestore()
    bag = tmp_path / "learn"
    with Writer2(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {
            "/ev": w.add_connection("/ev", wk.TYPE_TRIAL_EVENT, typestore=store),
            "/act": w.add_connection("/act", wk.TYPE_ACTION, typestore=store),
            "/out": w.add_connection("/out", wk.TYPE_OUTCOME, typestore=store),
        }
        for k in range(3):
            t0 = (2 * k + 1) * S
            begin = rm.event_msg(
                "trial_begin", episode=0, trial=k, phase="train", detail="", stamp_ns=t0
            )
            act = action_record(0, k, k % 2, state_key="bar|yaw=0|off=0")
            out = outcome_record(
                0,
                k,
                k % 2,
                delta_theta_deg=1.0,
                delta_z_m=0.001,
                n_lift=5000,
                grasp_axis_start=(0.0, 0.0, float(k)),
                lift_axis_end=(0.5, 0.25, 0.125),
            )
            end = rm.event_msg(
                "trial_end", episode=0, trial=k, phase="train", detail="", stamp_ns=t0 + S // 2
            )
            for topic, stamp, msg, typ in (
                ("/ev", t0, begin, wk.TYPE_TRIAL_EVENT),
                ("/act", t0 + 1, rm.action_msg(act, stamp_ns=t0 + 1), wk.TYPE_ACTION),
                ("/out", t0 + 2, rm.outcome_msg(out, stamp_ns=t0 + 2), wk.TYPE_OUTCOME),
                ("/ev", t0 + S // 2, end, wk.TYPE_TRIAL_EVENT),
            ):
                w.write(conns[topic], stamp, store.serialize_cdr(msg, typ))
    tmap = TopicMap(trial_events="/ev", action="/act", outcome="/out", object_id="bar")
    import_bag(bag, tmp_path / "s", topic_map=tmap)
    trials = open_session(tmp_path / "s").trials
    assert trials["action"].to_list() == [0, 1, 0]
    assert trials["reward"].to_list() == [120.0] * 3
    assert trials["state_key"].to_list() == ["bar|yaw=0|off=0"] * 3
    session = open_session(tmp_path / "s")
    for k in range(3):  # the fitted axes a GraspOutcome carries are kept, the rest stays NaN
        (_, _, msg), *_ = list(session.messages(k, [wk.TOPIC_OUTCOME]))
        outcome = outcome_of(msg)
        assert outcome.grasp_axis_start == (0.0, 0.0, float(k))
        assert outcome.lift_axis_end == (0.5, 0.25, 0.125)
        assert all(math.isnan(v) for v in outcome.grasp_axis_end)
    audit = CliRunner().invoke(app, ["audit", str(tmp_path / "s")])
    assert audit.exit_code == 0, audit.output


def test_bag_import_is_deterministic(lab_bag: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a" / "s", tmp_path / "b" / "s"
    for out in (a, b):
        import_bag(lab_bag, out, topic_map=MAP)
    names = sorted(p.name for p in a.iterdir())
    assert names == [
        ".comgrasp-owner.json",
        "metadata.yaml",
        "trial_000000.mcap",
        "trial_000001.mcap",
        "trials.jsonl",
    ]
    assert_same_trees(a, b)


# Bags that store no definitions: each distribution rosbags knows is tried until one fits ----

RANGE = "sensor_msgs/msg/Range"


def _bag_without_definitions(path: Path, items: list[tuple[str, str, bytes]]) -> Path:
    """A sqlite3 rosbag2 bag of ``(topic, type, payload)`` whose definitions are removed, as
    bags of ROS 2 releases before rosbag2's schema 4 have none."""
    import contextlib
    import sqlite3

    humble = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(path, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns: dict[str, Any] = {}
        for k, (topic, typ, raw) in enumerate(items):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=humble)
            w.write(conns[topic], S + k * S // 10, raw)
    with contextlib.closing(sqlite3.connect(next(path.glob("*.db3")))) as db:
        db.execute("DELETE FROM message_definitions")
        db.commit()
    return path


def _range_bytes(store: Any, k: int) -> bytes:
    fields = {n for n, _ in store.fielddefs[RANGE][1]}
    extra = {"variance": 0.25} if "variance" in fields else {}
    msg = store.types[RANGE](
        header=_header(store, S + k, "sonar"),
        radiation_type=0,
        field_of_view=0.5,
        min_range=0.02,
        max_range=4.0,
        range=1.0 + k,
        **extra,
    )
    return bytes(store.serialize_cdr(msg, RANGE))


def test_types_without_definition_are_read_with_the_distribution_that_fits(
    tmp_path: Path,
) -> None:
    jazzy, humble = get_typestore(Stores.ROS2_JAZZY), get_typestore(Stores.ROS2_HUMBLE)
    items = []
    for k in range(4):
        # recorded on Jazzy: its Range has a variance Humble's lacks (4 bytes more)
        items.append(("/sonar", RANGE, _range_bytes(jazzy, k)))
        items.append(("/chatter", "std_msgs/msg/String", _string_bytes(humble, f"hi {k}")))
        # no definition fits: 8 bytes after the string
        items.append(("/odd", "std_msgs/msg/String", _string_bytes(humble, "x") + bytes(8)))
    bag = _bag_without_definitions(tmp_path / "bag", items)
    result = import_bag(bag, tmp_path / "s")
    assert (result.messages, result.skipped_messages) == (8, 4)  # /odd's four: not written
    notes = {p.split(":", 1)[0]: p for p in result.problems if p.startswith("/")}
    assert set(notes) == {"/sonar", "/chatter", "/odd"}
    assert notes["/sonar"] == (
        f"/sonar: the bag stores no definition of {RANGE}; read with the ROS 2 Iron definition "
        "(it fits all 4 sampled messages; ROS 2 Humble: message 1 of 4 leaves 4 bytes unread; "
        "4 more did not fit)"
    )
    assert notes["/chatter"].endswith("read with the ROS 2 Humble definition (comgrasp's default)")
    # /odd shares its type with /chatter: the definition that fits /chatter is kept, /odd skipped
    assert notes["/odd"].endswith("(message 1 of 4 leaves 8 bytes unread); skipped")
    assert all(len(p.splitlines()) == 1 for p in result.problems)
    session = open_session(tmp_path / "s")
    ranges = [msg.range for _, _, msg in session.messages(0, ["/sonar"])]
    assert ranges == [1.0, 2.0, 3.0, 4.0]  # migrated onto our (Humble) Range: variance dropped
    assert RANGE in result.migrated_types
    assert "/odd" not in session.info()["topics"]


def test_a_definition_fits_only_what_it_reads_exactly() -> None:
    from comgrasp.importers.bag_types import misfit, ros2_distributions

    humble, jazzy = get_typestore(Stores.ROS2_HUMBLE), get_typestore(Stores.ROS2_JAZZY)
    assert Stores.ROS2_HUMBLE in ros2_distributions()
    assert Stores.ROS2_JAZZY in ros2_distributions()
    assert misfit(humble, RANGE, _range_bytes(humble, 0)) is None
    assert misfit(jazzy, RANGE, _range_bytes(jazzy, 0)) is None
    assert misfit(humble, RANGE, _range_bytes(jazzy, 0)) == "leaves 4 bytes unread"
    short = misfit(jazzy, RANGE, _range_bytes(humble, 0))  # the variance is missing
    assert short is not None and short.startswith("does not deserialize (")
    text = _string_bytes(humble, "abc")  # 4 + 4 + 4 bytes: no padding
    assert misfit(humble, "std_msgs/msg/String", text) is None
    padded = _string_bytes(humble, "ab")  # 4 + 4 + 3 bytes, one zero to reach 12
    assert misfit(humble, "std_msgs/msg/String", padded + b"\0") is None
    assert misfit(humble, "std_msgs/msg/String", padded + b"\1") == "leaves 1 bytes unread"
    assert misfit(humble, "std_msgs/msg/String", b"\x00") == "not a CDR payload"


def _string_bytes(store: Any, text: str) -> bytes:
    return bytes(
        store.serialize_cdr(store.types["std_msgs/msg/String"](data=text), "std_msgs/msg/String")
    )
