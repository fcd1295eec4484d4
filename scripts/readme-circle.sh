#!/usr/bin/env bash
# The README's circle with the Logits Regularizer alone (`--preset off`), with and without the
# branch, seeds 0-2 (issue 37's must-show: the branch at most half the base's error).
#
#   scripts/readme-circle.sh [MODEL_DIR]     (default: models/cpu)
set -euo pipefail
cd "$(dirname "$0")/.."
model="${1:-models/cpu}"
bin="${MASKCONTROL_BIN:-target/debug/maskcontrol}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
echo "| seed | with the branch: Avg. Err. (m) | skating | without: Avg. Err. (m) | skating |"
echo "|---:|---:|---:|---:|---:|"
for seed in 0 1 2; do
  row="| $seed"
  for flag in "" --no-regularizer; do
    "$bin" generate --model "$model" --text "a person walks in a circle" \
      --control examples/control/walk-circle.json --preset off --seed "$seed" $flag \
      --out "$work/$seed$flag" > "$work/log" 2>&1 || { cat "$work/log" >&2; exit 1; }
    row="$row | $(python3 -c 'import json,sys; m=json.load(open(sys.argv[1]))["metrics"]; print("%.3f | %.2f" % (m["avg_err_m"], m["foot_skating_ratio"]))' "$work/$seed$flag/report.json")"
  done
  echo "$row |"
done
