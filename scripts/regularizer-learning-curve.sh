#!/usr/bin/env bash
# Issue 37's learning curve: the branch of models/cpu (configs/cpu/regularizer-straight-through.toml,
# read with guidance `once`) trained on a share of the train split's clips, then the
# regularizer alone (`--preset off`) on the test split, 200 pelvis clips, 3 seeds, without the
# base (its cases: docs/results/issue37/st-once-test-pelvis-3seeds.json, the same clips, targets
# and seeds). The 100 % point is models/cpu itself. Each share trains about 30 min and
# evaluates about 8 min on 2 cores; a share whose JSON exists is skipped (resumable).
#
#   scripts/regularizer-learning-curve.sh [SHARE ...]        (default: 0.25 0.5)
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${MASKCONTROL_BIN:-target/debug/maskcontrol}"
out=docs/results/issue37
base=configs/cpu/regularizer-straight-through.toml
shares=("$@")
[ ${#shares[@]} -gt 0 ] || shares=(0.25 0.5)
for s in "${shares[@]}"; do
  pct=$(python3 -c "print(round($s * 100))")
  name="curve-$pct"
  json="$out/$name-test-pelvis-3seeds.json"
  if [ -e "$json" ]; then echo "== $name: done before ($json)"; continue; fi
  run="runs/regularizer-straight-through-$pct"
  config="runs/$name.toml"
  mkdir -p runs
  # The same recipe, a share of the clips, guidance `once` written into the folder.
  sed -e "s|^max_frames = 196|max_frames = 196\ntrain_share = $s|" \
      -e "s|^branch_text = false|branch_text = false\nguidance = \"once\"|" \
      -e "s|^out = .*|out = \"$run\"|" "$base" > "$config"
  grep -q "train_share = $s" "$config" && grep -q 'guidance = "once"' "$config"
  # A run stopped midway resumes from its last checkpoint; a finished one is kept.
  iterations=$(sed -n 's/^iterations = //p' "$config")
  last=$({ tail -n 1 "$run/metrics.jsonl" 2>/dev/null || true; } | python3 -c 'import json,sys; print(json.loads(sys.stdin.read() or "{}").get("iteration", 0))')
  if [ "$last" != "$iterations" ]; then
    echo "== $name: training ($(date -u +%H:%M:%S))"
    resume=(); [ -e "$run/train.toml" ] && resume=(--resume)
    "$bin" train regularizer --config "$config" "${resume[@]}"
  fi
  "$bin" model pack --from "$run" --from models/cpu --out "runs/$name-packed" --half regularizer
  echo "== $name: evaluating ($(date -u +%H:%M:%S))"
  "$bin" eval control --model "runs/$name-packed" --data data/bandai-namco-hml --split test \
    --clips 200 --protocol pelvis --preset off --repeats 3 --no-base \
    --json "$json.tmp" --markdown "$out/$name-test-pelvis-3seeds.md"
  mv "$json.tmp" "$json"
  scripts/paired-errors.py "$json" --base-from "$out/st-once-test-pelvis-3seeds.json"
done
