#!/usr/bin/env bash
# make fixtures: regenerate the small deterministic sessions under datasets/fixtures/.
# These lines define the fixtures; tests/test_twin.py regenerates the first and compares bytes.
set -euo pipefail
cg=${COMGRASP:-.venv/bin/comgrasp}
dest=${1:-datasets/fixtures}
mkdir -p "$dest"
$cg record --sim --object bar_a_right --strategy major-axis --trials 18 --validate 3 --seed 3 \
  --out "$dest/major_axis_bar_a_right" --overwrite
# all five actions valid: the signed pitch crosses zero at the CoM (the CoM estimate's case)
$cg record --sim --object handle_b_right --strategy major-axis --trials 18 --validate 2 --seed 2 \
  --out "$dest/major_axis_handle_b_right" --overwrite
$cg record --sim --object hammer_a --strategy grid --trials 13 --validate 2 --seed 5 \
  --out "$dest/grid_hammer_a" --overwrite
# the CPU kind and numeric libraries they were made with: byte-for-byte regeneration is
# promised where these are the same (docs/determinism.md)
"$(dirname "$cg")/python" -m comgrasp.numeric_platform > "$dest.platform.json"
du -sh "$dest"/*
