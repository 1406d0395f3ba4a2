"""Bags in the wild: nothing to import, not a bag, unknown types, another clock, short reads.

Each bag is written here (rosbags' writers) or crafted; each case ends in a one-line error
or an import that says what it skipped and which clock it kept, never a traceback. Service
event topics recorded with their ``.srv`` text are imported; a ``metadata.yaml`` of another
rosbag2 version never turns into an import of fewer messages than the storage file holds.
"""

from __future__ import annotations

import contextlib
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.interfaces import (
    MessageDefinitionFormat,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from comgrasp import wellknown as wk
from comgrasp.dataset.session import open_session
from comgrasp.errors import ImportDataError
from comgrasp.importers import bag as bag_module
from comgrasp.importers.bag import import_bag
from comgrasp.importers.bag_types import DefinitionError, definition_types
from comgrasp.storage.doctor import check_session

STORE = get_typestore(Stores.ROS2_HUMBLE)
WALL_NS = 1_700_000_000_000_000_000


def _one_line(err: pytest.ExceptionInfo[ImportDataError]) -> str:
    text = str(err.value)
    assert len(text.splitlines()) == 1, text
    return text


def test_random_bytes_named_bag_is_one_line(tmp_path: Path) -> None:
    fake = tmp_path / "x.bag"
    fake.write_bytes(bytes(range(256)) * 20)
    with pytest.raises(ImportDataError) as err:
        import_bag(fake, tmp_path / "out")
    assert "cannot open bag" in _one_line(err)
    assert not (tmp_path / "out").exists()


def test_empty_bags_and_bags_without_messages_are_refused(tmp_path: Path) -> None:
    with Writer1(tmp_path / "empty.bag"):
        pass
    empty2 = Writer2(tmp_path / "empty2", version=8)
    empty2.open()
    empty2.close()
    quiet = Writer2(tmp_path / "quiet", version=8)
    quiet.open()
    quiet.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
    quiet.close()
    for bag in ("empty.bag", "empty2", "quiet"):
        with pytest.raises(ImportDataError) as err:
            import_bag(tmp_path / bag, tmp_path / f"out_{bag}")
        assert "no messages" in _one_line(err)


def _string(text: str) -> bytes:
    msg = STORE.types["std_msgs/msg/String"](data=text)
    return bytes(STORE.serialize_cdr(msg, "std_msgs/msg/String"))


def test_a_type_without_definition_is_skipped_and_the_rest_imported(tmp_path: Path) -> None:
    custom = get_typestore(Stores.ROS2_HUMBLE)
    custom.register(get_types_from_msg("int32 a\n", "lab_msgs/msg/Unknown"))
    path = tmp_path / "bag"
    writer = Writer2(path, version=8, storage_plugin=StoragePlugin.SQLITE3)
    writer.open()
    known = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
    unknown = writer.add_connection("/mystery", "lab_msgs/msg/Unknown", typestore=custom)
    mystery = custom.types["lab_msgs/msg/Unknown"](a=3)
    for i in range(3):
        writer.write(known, WALL_NS + i * 10**9, _string(f"m{i}"))
        payload = custom.serialize_cdr(mystery, "lab_msgs/msg/Unknown")
        writer.write(unknown, WALL_NS + i * 10**9 + 1, bytes(payload))
    writer.close()
    # as bags of older ROS 2 releases: no definition of the lab's type in the bag
    with contextlib.closing(sqlite3.connect(next(path.glob("*.db3")))) as db:
        db.execute("DELETE FROM message_definitions WHERE topic_type = 'lab_msgs/msg/Unknown'")
        db.commit()
    result = import_bag(path, tmp_path / "out")
    assert "/chatter" in result.copied_topics
    assert any("/mystery" in p and "skipped" in p for p in result.problems)
    assert (result.messages, result.skipped_messages) == (3, 3)  # written, not written
    info = open_session(tmp_path / "out").info()
    assert info["topics"]["/chatter"]["count"] == 3
    assert "/mystery" not in info["topics"]


def test_header_stamps_in_sim_time_share_the_bag_clock(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    writer = Writer2(path, version=8)
    writer.open()
    tf_conn = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=STORE)
    chat = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
    t = STORE.types
    for i in range(5):
        sim = t["builtin_interfaces/msg/Time"](sec=10 + i, nanosec=0)  # simulated time
        header = t["std_msgs/msg/Header"](stamp=sim, frame_id="world")
        tr = t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=0.1 * i, y=0.0, z=0.0),
            rotation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        stamped = t["geometry_msgs/msg/TransformStamped"](
            header=header, child_frame_id="tool", transform=tr
        )
        data = STORE.serialize_cdr(
            t["tf2_msgs/msg/TFMessage"](transforms=[stamped]), wk.TYPE_TFMESSAGE
        )
        writer.write(tf_conn, WALL_NS + i * 10**9, bytes(data))
        writer.write(chat, WALL_NS + i * 10**9 + 5, _string("x"))
    writer.close()
    result = import_bag(path, tmp_path / "out")
    assert any("another clock" in p and "receive time" in p for p in result.problems)
    info = open_session(tmp_path / "out").info()
    assert info["duration_s"] < 10.0  # one time base: ~4 s, not 1.7e9 s
    assert check_session(tmp_path / "out").ok


def test_an_import_reading_fewer_messages_than_the_bag_lists_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "bag"
    writer = Writer2(path, version=8)
    writer.open()
    chat = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
    for i in range(4):
        writer.write(chat, WALL_NS + i, _string("x"))
    writer.close()
    # what a metadata.yaml of another rosbag2 version does to a reader: no messages come out
    monkeypatch.setattr(bag_module, "_iter_messages", lambda reader, tmap: iter(()))
    with pytest.raises(ImportDataError) as err:
        import_bag(path, tmp_path / "out")
    assert "read 0 of the 4 messages" in _one_line(err)
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------------------------
# Service events, actions and bad definitions: parsed, or that topic skipped, never the bag

SRV_TYPE = "example_interfaces/srv/AddTwoInts_Event"
SRV_TEXT = "int64 a\nint64 b\n---\nint64 sum\n"  # what rosbag2 embeds: the .srv text itself


def _srv_store() -> Typestore:
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(definition_types(SRV_TYPE, MessageDefinitionFormat.MSG, SRV_TEXT))
    return store


def _srv_event(store: Typestore, i: int) -> bytes:
    t = store.types
    info = t["service_msgs/msg/ServiceEventInfo"](
        event_type=2,
        stamp=t["builtin_interfaces/msg/Time"](sec=1_700_000_000 + i, nanosec=5),
        client_gid=np.arange(16, dtype=np.uint8),
        sequence_number=i,
    )
    req = t["example_interfaces/srv/msg/AddTwoInts_Request"](a=i, b=2 * i)
    res = t["example_interfaces/srv/msg/AddTwoInts_Response"](sum=3 * i)
    event = t[SRV_TYPE](info=info, request=[req], response=[res])
    return bytes(store.serialize_cdr(event, SRV_TYPE))


def _session_payloads(session: Path, topic: str) -> tuple[list[bytes], str]:
    """Raw payloads of ``topic`` over a session's trial files, and its schema text."""
    payloads: list[bytes] = []
    schema = ""
    for trial in sorted(session.glob("*.mcap")):
        with trial.open("rb") as f:
            for sch, channel, message in make_reader(f).iter_messages(topics=[topic]):
                payloads.append(bytes(message.data))
                schema = sch.data.decode() if sch is not None else ""
                assert channel.topic == topic
    return payloads, schema


@pytest.mark.parametrize("plugin", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_service_event_topics_with_srv_text_are_imported(tmp_path: Path, plugin: Any) -> None:
    store = _srv_store()
    path = tmp_path / "bag"
    writer = Writer2(path, version=9, storage_plugin=plugin)
    writer.open()
    chat = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
    srv = writer.add_connection(
        "/add_two_ints/_service_event", SRV_TYPE, msgdef=SRV_TEXT, rihs01="RIHS01_" + "0" * 64
    )
    sent = [_srv_event(store, i) for i in range(3)]
    for i, data in enumerate(sent):
        writer.write(chat, WALL_NS + i * 10**9, _string("x"))
        writer.write(srv, WALL_NS + i * 10**9 + 1, data)
    writer.close()
    result = import_bag(path, tmp_path / "out")
    assert "/add_two_ints/_service_event" in result.copied_topics
    assert not any("skipped" in p for p in result.problems), result.problems
    info = open_session(tmp_path / "out").info()
    assert info["topics"]["/add_two_ints/_service_event"]["count"] == 3
    assert info["topics"]["/add_two_ints/_service_event"]["type"] == SRV_TYPE
    payloads, schema = _session_payloads(tmp_path / "out", "/add_two_ints/_service_event")
    assert payloads == sent  # little-endian CDR in, the same bytes out
    assert "---" not in schema and "MSG: example_interfaces/srv/AddTwoInts_Request" in schema
    assert check_session(tmp_path / "out").ok


def test_action_parts_and_well_formed_event_definitions_parse() -> None:
    goal = definition_types(
        "lab_msgs/action/Grasp_Feedback",
        MessageDefinitionFormat.MSG,
        "int32 order\n---\nint32[] sequence\n---\nint32[] partial\n",
    )
    assert [f for f, _ in goal["lab_msgs/action/Grasp_Feedback"][1]] == ["partial"]
    assert "lab_msgs/action/Grasp_Goal" in goal and "lab_msgs/action/Grasp_Result" in goal
    # the ros2msg text a typestore generates for an event (no ---) names the same type
    text, _ = _srv_store().generate_msgdef(SRV_TYPE, ros_version=2)
    again = definition_types(SRV_TYPE, MessageDefinitionFormat.MSG, text)
    assert [f for f, _ in again[SRV_TYPE][1]] == ["info", "request", "response"]
    with pytest.raises(DefinitionError, match="no service or action"):
        definition_types("lab_msgs/msg/Odd", MessageDefinitionFormat.MSG, "int32 a\n---\n")


def test_a_ros1_topic_whose_definition_does_not_parse_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "x.bag"
    store1 = get_typestore(Stores.ROS1_NOETIC)
    string = store1.types["std_msgs/msg/String"]
    with Writer1(path) as writer:
        chat = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store1)
        odd = writer.add_connection(
            "/odd", "lab_msgs/msg/Odd", msgdef="int32 a\n---\nint32 b\n", md5sum="0" * 32
        )
        for i in range(3):
            writer.write(
                chat,
                WALL_NS + i,
                bytes(store1.serialize_ros1(string(data="x"), "std_msgs/msg/String")),
            )
            writer.write(odd, WALL_NS + i, b"\x01\x00\x00\x00")
    result = import_bag(path, tmp_path / "out")
    assert any("/odd" in p and "lab_msgs/msg/Odd" in p and "skipped" in p for p in result.problems)
    assert all(len(p.splitlines()) == 1 for p in result.problems)
    info = open_session(tmp_path / "out").info()
    assert info["topics"]["/chatter"]["count"] == 3
    assert "/odd" not in info["topics"]


# ---------------------------------------------------------------------------------------------
# metadata.yaml of another rosbag2 version: the storage file's own count is the truth

QOS = Qos(
    QosHistory.KEEP_LAST,
    10,
    QosReliability.RELIABLE,
    QosDurability.VOLATILE,
    QosTime(0, 0),
    QosTime(0, 0),
    QosLiveliness.AUTOMATIC,
    QosTime(0, 0),
    avoid_ros_namespace_conventions=False,
)


_QOS_V9 = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": {"sec": 0, "nsec": 0},
    "lifespan": {"sec": 0, "nsec": 0},
    "liveliness": "automatic",
    "liveliness_lease_duration": {"sec": 0, "nsec": 0},
    "avoid_ros_namespace_conventions": False,
}


def _qos_bag(path: Path, plugin: Any) -> None:
    writer = Writer2(path, version=8, storage_plugin=plugin)
    writer.open()
    chat = writer.add_connection(
        "/chatter", "std_msgs/msg/String", typestore=STORE, offered_qos_profiles=[QOS]
    )
    for i in range(4):
        writer.write(chat, WALL_NS + i * 10**6, _string(f"m{i}"))
    writer.close()


def _rewrite_metadata(path: Path, *, qos: object, topic_count: int | None = None) -> None:
    meta = path / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    for entry in doc["rosbag2_bagfile_information"]["topics_with_message_count"]:
        entry["topic_metadata"]["offered_qos_profiles"] = qos
        if topic_count is not None:
            entry["message_count"] = topic_count
    meta.write_text(yaml.safe_dump(doc))


@pytest.mark.parametrize("plugin", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
@pytest.mark.parametrize(
    ("qos", "topic_count"),
    [
        ("", None),  # a version 4-5 writer's empty string beside profiles in the storage file
        ([{"history": 3, "depth": 0, "reliability": 1, "durability": 2}], None),  # keys missing
        ([{**_QOS_V9, "durability": "transient_local"}], None),  # version 9 list, other values
        ("", 0),  # and the topic counts lost too: 0 read would "match" 0 listed
    ],
)
def test_metadata_yaml_of_another_rosbag2_version_is_read_past(
    tmp_path: Path, plugin: Any, qos: object, topic_count: int | None
) -> None:
    path = tmp_path / "bag"
    _qos_bag(path, plugin)
    _rewrite_metadata(path, qos=qos, topic_count=topic_count)
    result = import_bag(path, tmp_path / "out")
    assert result.messages == 4
    assert any("metadata.yaml" in p and "storage file directly" in p for p in result.problems)
    assert open_session(tmp_path / "out").info()["topics"]["/chatter"]["count"] == 4


def test_a_bag_read_short_of_its_storage_count_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "bag"
    _qos_bag(path, StoragePlugin.MCAP)
    _rewrite_metadata(path, qos=None, topic_count=0)  # the metadata lists nothing
    monkeypatch.setattr(bag_module, "_iter_messages", lambda reader, tmap: iter(()))
    with pytest.raises(ImportDataError) as err:
        import_bag(path, tmp_path / "out")
    assert "read 0 of the 4 messages" in _one_line(err)
    assert not (tmp_path / "out").exists()


def test_a_rosbag2_directory_without_metadata_yaml_is_read_from_its_storage(
    tmp_path: Path,
) -> None:
    path = tmp_path / "bag"
    _qos_bag(path, StoragePlugin.MCAP)
    (path / "metadata.yaml").unlink()  # a recorder killed before it wrote the metadata
    result = import_bag(path, tmp_path / "out")
    assert result.messages == 4
    assert any("no metadata.yaml" in p for p in result.problems)
    (tmp_path / "nothing").mkdir()
    with pytest.raises(ImportDataError) as err:
        import_bag(tmp_path / "nothing", tmp_path / "out2")
    assert "not a rosbag2 directory" in _one_line(err)


def test_a_definition_that_contradicts_its_hash_skips_only_its_topic(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    writer = Writer2(path, version=9)
    writer.open()
    chat = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=STORE)
    odd = writer.add_connection(
        "/v", "lab_msgs/msg/V", msgdef="int32 a\n", rihs01="RIHS01_" + "ab" * 32
    )
    for i in range(2):
        writer.write(chat, WALL_NS + i, _string("x"))
        writer.write(odd, WALL_NS + i, b"\x00\x01\x00\x00\x07\x00\x00\x00")
    writer.close()
    result = import_bag(path, tmp_path / "out")
    assert any("/v" in p and "hash" in p and "skipped" in p for p in result.problems)
    assert open_session(tmp_path / "out").info()["topics"]["/chatter"]["count"] == 2


def test_a_bag_holding_more_than_it_lists_is_imported_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "bag"
    _qos_bag(path, StoragePlugin.MCAP)
    # counts that undercount (metadata of a recorder killed before its last update)
    monkeypatch.setattr(bag_module, "_expected_messages", lambda reader, tmap: 2)
    result = import_bag(path, tmp_path / "out")
    assert result.messages == 4
    assert any("read 4 messages, the bag lists 2" in p for p in result.problems)
