#!/usr/bin/env bash
# Issue 38, item 1: where the skating and the stretch come from. The same test clips (pelvis
# protocol, mixed densities) under the regularizer alone (`--preset off`, with the base's
# text-only row beside it) and under each L-BFGS preset and `paper-accurate`; every run reports
# the body stage's row and the same generations before it ("no body stage"). The ground truth,
# the tokenizer's reconstruction and text-only generation on 200 test captions come from
# scripts/realism-text-only.py. JSON, Markdown and logs into docs/results/issue38/. Resumable.
#
#   scripts/realism-sources.sh [CLIPS=200] [SEED=0] [PRESETS="off fast balanced accurate paper-accurate"]
set -euo pipefail
cd "$(dirname "$0")/.."
clips="${1:-200}"
seed="${2:-0}"
presets="${3:-off fast balanced accurate paper-accurate}"
bin="${MASKCONTROL_BIN:-target/debug/maskcontrol}"
out=docs/results/issue38
mkdir -p "$out"
for preset in $presets; do
  name="$out/sources-pelvis-$preset-$clips-seed$seed"
  [ -f "$name.json" ] && continue
  base=(--no-base)
  [ "$preset" = off ] && base=()
  "$bin" eval control --data data/bandai-namco-hml --split test --clips "$clips" --protocol pelvis \
    --preset "$preset" --seed "$seed" "${base[@]}" --json "$name.json" --markdown "$name.md" | tee "$name.log"
done
