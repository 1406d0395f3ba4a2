#!/usr/bin/env bash
# Create or update a virtual environment for comgrasp.
#   install-env.sh VENV locked   the tested environment: exactly the versions in lock/project.txt
#                                (hashes checked), comgrasp itself editable; what `make demo`,
#                                `make test` and CI use
#   install-env.sh VENV latest   the newest versions pyproject.toml allows (`make test-latest`):
#                                drift is found on purpose, not by a new user
# uv comes first, from lock/bootstrap.txt through pip with its hashes checked.
set -euo pipefail
venv=$1
mode=${2:-locked}
python=${PYTHON:-python3}
cd "$(dirname "$0")/.."
test -x "$venv/bin/python" || "$python" -m venv "$venv"
py="$venv/bin/python"
uv="$venv/bin/uv"
want_uv=$(sed -n 's/^uv==\([^ ;]*\).*/\1/p' lock/bootstrap.txt)
if ! "$uv" --version 2>/dev/null | grep -qx "uv $want_uv"; then
  "$py" -m pip install --quiet --disable-pip-version-check --require-hashes --no-deps \
    -r lock/bootstrap.txt
fi
case $mode in
  locked)
    # sync: packages the lock does not name are removed, so an old venv becomes the tested one
    # --compile-bytecode: the .pyc files are written once here, as pip does, so no command
    # compiles typer, numpy or comgrasp anew (Python may be told not to write its cache)
    "$uv" pip sync --quiet --python "$py" --require-hashes --compile-bytecode lock/project.txt
    "$uv" pip install --quiet --python "$py" --no-deps --no-build-isolation -e . ;;
  latest)
    "$uv" pip install --quiet --python "$py" --upgrade --resolution highest --compile-bytecode \
      -e '.[dev,notebooks,lab]' ;;
  *) echo "install-env.sh: mode must be 'locked' or 'latest', not '$mode'" >&2; exit 2 ;;
esac
# comgrasp itself is installed editable: its own modules are compiled beside the sources
"$py" -m compileall -q -j 0 src > /dev/null
