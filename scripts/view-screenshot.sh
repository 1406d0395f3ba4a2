#!/usr/bin/env bash
# Regenerate docs/img/view.png: the README's 3-D view of a fixture trial, taken by the locked
# rerun viewer itself (`rerun --screenshot-to`) on a virtual screen with Mesa's software Vulkan.
# Needs (installed here when missing): xvfb, xauth, mesa-vulkan-drivers.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/ensure-system-deps.sh xvfb xauth mesa-vulkan-drivers
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
.venv/bin/comgrasp view datasets/fixtures/major_axis_bar_a_right --trial 5 --save "$tmp/trial5.rrd"
xvfb-run -s "-screen 0 1400x900x24" .venv/bin/rerun "$tmp/trial5.rrd" --renderer vulkan \
  --window-size 1280x800 --screenshot-to "$tmp/view.png" > "$tmp/rerun.log" 2>&1 \
  || { tail -5 "$tmp/rerun.log"; exit 1; }
# the viewer renders at scale 2; the README shows it at 1280 px
.venv/bin/python -c "
import sys
from PIL import Image
Image.open(sys.argv[1]).convert('RGB').resize((1280, 800), Image.LANCZOS).save(sys.argv[2], optimize=True)
" "$tmp/view.png" docs/img/view.png
echo "docs/img/view.png from $(.venv/bin/rerun --version)"
