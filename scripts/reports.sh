#!/usr/bin/env bash
# Regenerate the committed reports: for every fixture session under FIXTURES (default
# datasets/fixtures), an ablation table and `comgrasp report` into OUT/<session>/ (default
# reports/). Same inputs, same bytes: tests/test_reports.py compares a fresh run with reports/.
set -euo pipefail
cd "$(dirname "$0")/.."
FIXTURES=${1:-datasets/fixtures}
OUT=${2:-reports}
if [ -x .venv/bin/comgrasp ]; then CG=.venv/bin/comgrasp; else CG=comgrasp; fi
shopt -s nullglob
sessions=()
for dir in "$FIXTURES"/*/; do
  if [ -f "$dir/metadata.yaml" ]; then sessions+=("${dir%/}"); fi
done
if [ ${#sessions[@]} -eq 0 ]; then
  echo "no fixture sessions under $FIXTURES (run 'make fixtures' first)"
  exit 0
fi
for dir in "${sessions[@]}"; do
  name=$(basename "$dir")
  dest="$OUT/$name"
  rm -rf "$dest"
  mkdir -p "$dest"
  "$CG" ablate "$dir" --alpha 0.01,0.05,0.1 --gamma 0,0.5,0.95 \
    --reward r_drop=-500,-1000,-2000 --out "$dest/ablation.parquet"
  "$CG" report "$dir" --out "$dest" --ablation "$dest/ablation.parquet" --overwrite
done
