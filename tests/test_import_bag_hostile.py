"""Bags in the wild: nothing to import, not a bag, unknown types, another clock, short reads.

Each bag is written here (rosbags' writers) or crafted; each case ends in a one-line error
or an import that says what it skipped and which clock it kept, never a traceback.
"""

from __future__ import annotations

import contextlib
import sqlite3
from pathlib import Path

import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from comgrasp import wellknown as wk
from comgrasp.analysis.session import open_session
from comgrasp.errors import ImportDataError
from comgrasp.importers import bag as bag_module
from comgrasp.importers.bag import import_bag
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
