#!/usr/bin/env bash
# Issue 38's runs on the test split: 100 clips each of the pelvis and cross protocols under
# `accurate`, with the body stage (the default) and without it (`--body-iters 0`, the paper's
# method), same clips and seeds; JSON and Markdown into docs/results/issue38/. Resumable: a run
# whose JSON exists is skipped.
#
#   scripts/realism-experiments.sh [SPLIT=test] [CLIPS=100] [SEEDS="0"]
set -euo pipefail
cd "$(dirname "$0")/.."
split="${1:-test}"
clips="${2:-100}"
seeds="${3:-0}"
bin="${MASKCONTROL_BIN:-target/debug/maskcontrol}"
out=docs/results/issue38
mkdir -p "$out"
for seed in $seeds; do
  for protocol in pelvis cross; do
    for variant in body off; do
      flags=()
      [ "$variant" = off ] && flags=(--body-iters 0)
      name="$out/$split-$protocol-$variant-seed$seed"
      [ -f "$name.json" ] && continue
      "$bin" eval control --data data/bandai-namco-hml --split "$split" --clips "$clips" --protocol "$protocol" \
        --preset accurate --no-base --seed "$seed" "${flags[@]}" --json "$name.json" --markdown "$name.md" | tee "$name.log"
    done
  done
done
