#!/usr/bin/env bash
# Issue 37: does the branch fit its own training clips, and does more training make it? The
# learning curve's 50 % branch (scripts/regularizer-learning-curve.sh, 900 iterations) resumed
# to each iteration count given, with the same recipe (the lr drops to a fifth at 2,000, the
# config's milestone); at each count a snapshot of the folder and, on it, the regularizer alone
# (`--preset off`, no body stage):
#   - fit: every pelvis frame a target, 1 step, CFG 1, near-argmax codes (temperature 0.05), on
#     130 train clips and the 130 val clips: what the branch learnt, with no sampler in the way;
#   - val: the default sampler (10 steps, CFG 4, guidance `once`), mixed densities, the 130 val
#     clips (the base's cases: docs/results/issue37/default-val-pelvis.json).
# A count whose files exist is skipped; ~0.5 it/s and ~5 min of evaluation per count on 2 cores.
#
#   scripts/regularizer-iterations.sh [COUNT ...]        (default: 1500 2700)
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${MASKCONTROL_BIN:-target/debug/maskcontrol}"
out=docs/results/issue37
run=runs/regularizer-straight-through-50
counts=("$@")
[ ${#counts[@]} -gt 0 ] || counts=(1500 2700)
[ -e "$run/train.toml" ] || { echo "$run: train the 50 % share first (scripts/regularizer-learning-curve.sh 0.5)" >&2; exit 1; }
last=${counts[-1]}
config=runs/curve-50-long.toml
sed "s/^iterations = .*/iterations = $last/" runs/curve-50.toml > "$config"
off=(--data data/bandai-namco-hml --clips 130 --protocol pelvis --preset off --body-iters 0 --no-base)
for n in "${counts[@]}"; do
  snap="runs/long50-$n"
  if [ ! -e "$snap/regularizer.safetensors" ]; then
    at=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["iteration"])' "$run/checkpoint/state.json")
    if [ "$at" -lt "$n" ]; then
      echo "== training $at -> $n ($(date -u +%H:%M:%S))"
      "$bin" train regularizer --config "$config" --resume --stop-after $((n - at)) --quiet
    elif [ "$at" -gt "$n" ]; then
      echo "$run is at $at, past $n: its snapshot is gone" >&2; exit 1
    fi
    rm -rf "$snap.tmp" && mkdir -p "$snap.tmp"
    find "$run" -maxdepth 1 -type f -exec cp {} "$snap.tmp/" \;
    mv "$snap.tmp" "$snap"
  fi
  for split in train val; do
    json="$out/long50-$n-fit-$split-100pct.json"
    [ -e "$json" ] || { "$bin" eval control --model "$snap" --split $split "${off[@]}" --steps 1 --cfg 1 \
      --temperature 0.05 --density 100% --json "$json.tmp" > /dev/null && mv "$json.tmp" "$json"; }
  done
  json="$out/long50-$n-val-pelvis.json"
  [ -e "$json" ] || { "$bin" eval control --model "$snap" --split val "${off[@]}" --control-guidance once \
    --json "$json.tmp" > /dev/null && mv "$json.tmp" "$json"; }
  echo "== $n iterations"
  python3 - "$out" "$n" <<'EOF'
import json, sys
out, n = sys.argv[1:]
for name in ("fit-train-100pct", "fit-val-100pct", "val-pelvis"):
    r = json.load(open(f"{out}/long50-{n}-{name}.json"))["reports"][0]
    c = [x["mean"] for x in r["controlled"]]
    print(f"  {name:<18} regularizer {sum(c) / len(c):.3f} m over {len(c)} cases")
EOF
done
