#!/usr/bin/env bash
# Issue 38: every request in examples/control under `accurate`, with the body stage (the
# default) and without it (`--body-iters 0`): foot skating, bone-length ranges, target errors,
# the targets given up, and how far `export bvh` of joints.npy reads back.
#
#   scripts/realism-examples.sh [SEED=0]
set -euo pipefail
cd "$(dirname "$0")/.."
seed="${1:-0}"
bin="${MASKCONTROL_BIN:-target/debug/maskcontrol}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
echo "| request | body stage | skating | bone range mean / worst (cm) | mean / worst target (cm) | given up | beyond a body | BVH read-back (mm) |"
echo "|---|---|---:|---:|---:|---:|---:|---:|"
for file in examples/control/*.json; do
  name="$(basename "$file" .json)"
  for variant in on off; do
    flags=()
    [ "$variant" = off ] && flags=(--body-iters 0)
    out="$work/$name-$variant"
    "$bin" generate --control "$file" --seed "$seed" "${flags[@]}" --out "$out" > "$work/log" 2>&1 || { cat "$work/log" >&2; exit 1; }
    bvh="$("$bin" export bvh --joints "$out/joints.npy" --out "$out/motion.bvh" | sed -E 's/.*within ([0-9.]+) mm.*/\1/')"
    python3 - "$out/report.json" "$name" "$variant" "$bvh" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); m = r["metrics"]; q = m["realism"]
print(f"| {sys.argv[2]} | {sys.argv[3]} | {q['foot_skating_ratio']:.2f} | {q['bone_range_mean_m']*100:.1f} / {q['bone_range_worst_m']*100:.1f} "
      f"| {m['avg_err_m']*100:.2f} / {m['max_err_m']*100:.2f} | {len(r['given_up'])} | {len(r['beyond_a_body'])} | {float(sys.argv[4]):.2f} |")
PY
  done
done
