#!/usr/bin/env bash
# make lock: resolve every environment comgrasp installs anew, on purpose, into lock/.
#   lock/project.txt    runtime + dev + notebooks + lab (pyproject.toml's ranges), for .venv
#   lock/ros2.txt       the ROS 2 wheels of the separate prefix (make ros2, the live tests)
#   lock/bootstrap.txt  uv itself, installed by pip before anything else
# Each pins exact versions with sha256 hashes, for CPython 3.11+ on every platform (--universal).
# Check an upgrade before committing it: docs/install.md, "Upgrading the lock".
set -euo pipefail
cd "$(dirname "$0")/.."
uv=${UV:-.venv/bin/uv}
py=${PY:-.venv/bin/python}
common=(--quiet --universal --python-version 3.11 --generate-hashes --upgrade)
"$uv" pip compile "${common[@]}" pyproject.toml --extra dev --extra notebooks --extra lab -o lock/project.txt
# uv at the version the project lock chose (it is a dev dependency too)
echo uv | "$uv" pip compile "${common[@]}" - -c lock/project.txt -o lock/bootstrap.txt
"$py" -c 'from comgrasp.recorder.ros2_env import ros2_requirements as r; print(*r(), sep="\n")' \
  | "$uv" pip compile "${common[@]}" - -o lock/ros2.txt
git --no-pager diff --stat -- lock/ || true
