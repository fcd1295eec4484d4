#!/usr/bin/env bash
# The full control table of a model folder (docs/results/regularizer.md, "The six-joint regularizer in
# models/cpu"): the joint protocols on the test split; the regularizer alone beside the base
# alone; `fast` and `accurate` with and without the regularizer; the ground truth beside them.
# Every row on the same clips, targets and seeds. One JSON report per setting, then one
# Markdown table of them all (`eval table`).
#   scripts/full-table.sh [MODEL] [OUT-PREFIX]     env: CLIPS (default 50), DATA, MASKCONTROL
set -euo pipefail
cd "$(dirname "$0")/.."
model="${1:-models/cpu}"
out="${2:-docs/results/full-table-test}"
bin="${MASKCONTROL:-target/debug/maskcontrol}"
common=(eval control --model "$model" --data "${DATA:-data/bandai-namco-hml}" --split test --clips "${CLIPS:-50}"
    --protocol pelvis,left-foot,right-foot,head,left-wrist,right-wrist,lower,cross)
"$bin" "${common[@]}" --preset off --json "$out-off.json"
for preset in fast accurate; do
    "$bin" "${common[@]}" --preset "$preset" --no-base --json "$out-$preset.json"
    "$bin" "${common[@]}" --preset "$preset" --no-base --no-regularizer --json "$out-$preset-noreg.json"
done
"$bin" eval table "$out"-{off,fast,fast-noreg,accurate,accurate-noreg}.json --out "$out.md"
