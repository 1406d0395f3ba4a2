"""Generate the buildable ROS 2 interface package ``comgrasp_msgs`` from our ``.msg`` files.

The lab builds it in its colcon workspace to publish trial events, candidates, actions and
outcomes from its own nodes; the session files embed the very same definitions.
"""

from __future__ import annotations

from pathlib import Path

from comgrasp import __version__
from comgrasp.msgs import MESSAGE_NAMES, PACKAGE, msg_text

_DEPENDENCIES = ("std_msgs", "geometry_msgs")

_PACKAGE_XML = """<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" \
schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>{name}</name>
  <version>{version}</version>
  <description>Messages of comgrasp grasp-stability sessions: trial events, grasp \
candidates, actions and outcomes. Generated from the comgrasp Python package; do not edit.\
</description>
  <maintainer email="comgrasp@example.org">comgrasp</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
{depends}
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
"""

_CMAKELISTS = """cmake_minimum_required(VERSION 3.8)
project({name})

# Generated from the comgrasp Python package; do not edit.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
{find_packages}
rosidl_generate_interfaces(${{PROJECT_NAME}}
{msg_files}
  DEPENDENCIES {deps}
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
"""


def package_files() -> dict[str, str]:
    """Relative path -> text of every file of the generated package."""
    files = {
        "package.xml": _PACKAGE_XML.format(
            name=PACKAGE,
            version=__version__,
            depends="\n".join(f"  <depend>{dep}</depend>" for dep in _DEPENDENCIES),
        ),
        "CMakeLists.txt": _CMAKELISTS.format(
            name=PACKAGE,
            find_packages="\n".join(f"find_package({dep} REQUIRED)" for dep in _DEPENDENCIES),
            msg_files="\n".join(f'  "msg/{name}.msg"' for name in MESSAGE_NAMES),
            deps=" ".join(_DEPENDENCIES),
        ),
    }
    for name in MESSAGE_NAMES:
        files[f"msg/{name}.msg"] = msg_text(name)
    return files


def write_ros_package(dest: Path) -> list[Path]:
    """Write the package under ``dest`` (e.g. ``ros/comgrasp_msgs``); returns the written paths."""
    written = []
    for rel, text in sorted(package_files().items()):
        path = dest / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return written


if __name__ == "__main__":  # pragma: no cover - `make ros-msgs`
    import sys

    for written in write_ros_package(
        Path(sys.argv[1] if len(sys.argv) > 1 else "ros/comgrasp_msgs")
    ):
        print(written)
