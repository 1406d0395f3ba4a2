#!/usr/bin/env bash
# make demo: record a session on the twin, replay it offline and write a report.
set -euo pipefail
out=${1:-demo-out}
cg=.venv/bin/comgrasp
mkdir -p "$out"
session="$out/bar_a_right"
echo "== recording a major-axis session on the twin into $session (replacing an earlier demo)"
$cg record --sim --object bar_a_right --strategy major-axis --trials 20 --validate 5 --seed 1 \
  --out "$session" --overwrite
echo "== what was recorded"
$cg info "$session"
echo "== stability metrics recomputed from the raw clouds (compared with the online values)"
$cg replay stability "$session" --out "$out/stability.parquet"
echo "== per-action statistics, the selected action and its ties"
$cg summary "$session" --by action
echo "== Q-learning replayed with another learning rate"
$cg replay learning "$session" --alpha 0.1
echo "== centre of mass from signed pitch against grasp offset"
$cg com "$session"
if $cg report --help >/dev/null 2>&1; then
  echo "== report"
  $cg report "$session" --out "$out/report"
  echo "report: $out/report/report.html"
fi
echo "== done; to run comgrasp yourself (the README's tour): source .venv/bin/activate"
