#!/usr/bin/env bash
# make fixtures: regenerate the small deterministic sessions under datasets/fixtures/.
# These lines define the fixtures; tests/test_twin.py regenerates the first and compares bytes.
set -euo pipefail
cg=${COMGRASP:-.venv/bin/comgrasp}
dest=${1:-datasets/fixtures}
# numpy, OpenBLAS and numba set to the kernels every x86-64-v3 machine has, so a machine of
# another CPU make can regenerate the same bytes (comgrasp.numeric_platform, docs/determinism.md)
while IFS='=' read -r name value; do export "$name=$value"; done \
  < <("$(dirname "$cg")/python" -m comgrasp.numeric_platform --fixture-env)
mkdir -p "$dest"
$cg record --sim --object bar_a_right --strategy major-axis --trials 18 --validate 3 --seed 3 \
  --out "$dest/major_axis_bar_a_right" --overwrite
# all five actions valid: the signed pitch crosses zero at the CoM (the CoM estimate's case)
$cg record --sim --object handle_b_right --strategy major-axis --trials 18 --validate 2 --seed 2 \
  --out "$dest/major_axis_handle_b_right" --overwrite
$cg record --sim --object hammer_a --strategy grid --trials 13 --validate 2 --seed 5 \
  --out "$dest/grid_hammer_a" --overwrite
# the CPU level and numeric libraries they were made with (under the settings above):
# byte-for-byte regeneration is promised where these are the same (docs/determinism.md)
"$(dirname "$cg")/python" -m comgrasp.numeric_platform > "$dest.platform.json"
du -sh "$dest"/*
