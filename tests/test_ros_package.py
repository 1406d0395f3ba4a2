"""The committed ROS 2 interface package is generated from the package's own .msg files."""

from __future__ import annotations

from pathlib import Path

from comgrasp.msgs.ros_package import package_files


def test_committed_ros_package_matches_generator(repo_root: Path) -> None:
    pkg = repo_root / "ros" / "comgrasp_msgs"
    expected = package_files()
    on_disk = {
        str(p.relative_to(pkg)): p.read_text(encoding="utf-8")
        for p in pkg.rglob("*")
        if p.is_file()
    }
    assert on_disk == expected, (
        "ros/comgrasp_msgs is stale: run `python -m comgrasp.msgs.ros_package` via make ros-msgs"
    )


def test_cmakelists_lists_every_message() -> None:
    files = package_files()
    cmake = files["CMakeLists.txt"]
    for rel in files:
        if rel.startswith("msg/"):
            assert f'"{rel}"' in cmake
    assert "<name>comgrasp_msgs</name>" in files["package.xml"]
