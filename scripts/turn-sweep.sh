#!/usr/bin/env bash
# Issue 37: the Logits Regularizer alone (`--preset off`) on pelvis paths that differ only in how
# far they turn: 14 targets every 14 frames at the README circle's speed (1.5 m radius, one turn
# in 196 frames), on arcs of 0 (a straight line), 90, 180 and 360 degrees (the circle), the text
# "a person walks" for all. The train split's 196-frame windows turn 109 degrees at the 99th
# percentile and 251 at most (scripts/path-coverage.py): the sweep shows whether the branch
# steers the turns the data holds and loses the ones it does not.
#
#   scripts/turn-sweep.sh [MODEL_DIR] [SEEDS]     (default: models/cpu, 5 seeds: 0-4)
set -euo pipefail
cd "$(dirname "$0")/.."
model="${1:-models/cpu}"
seeds="${2:-5}"
bin="${MASKCONTROL_BIN:-target/debug/maskcontrol}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
echo "| turn (deg) | with the branch: Avg. Err. (m) | skating | without | skating | paired diff (m) |"
echo "|---:|---:|---:|---:|---:|---:|"
for turn in 0 90 180 360; do
  python3 - "$turn" > "$work/arc.json" <<'EOF'
import json, math, sys
turn = math.radians(float(sys.argv[1]))
step = 2 * math.pi * 1.5 / 196  # m per frame, the README circle's speed
frames = list(range(0, 196, 14))
def at(f):
    s = step * f  # path length so far
    if turn == 0:
        return [0.0, 0.95, s]
    r = step * 196 / turn
    phi = s / r
    return [r * (1 - math.cos(phi)), 0.95, r * math.sin(phi)]
print(json.dumps({"version": 1, "length": 196, "text": "a person walks",
                  "targets": [{"joint": "pelvis", "frames": frames, "positions": [at(f) for f in frames]}]}))
EOF
  for seed in $(seq 0 $((seeds - 1))); do
    for flag in "" --no-regularizer; do
      out="$work/$turn-$seed$flag"
      "$bin" generate --model "$model" --text "a person walks" --control "$work/arc.json" --preset off \
        --seed "$seed" $flag --out "$out" > "$work/log" 2>&1 || { cat "$work/log" >&2; exit 1; }
    done
  done
  python3 - "$work" "$turn" "$seeds" <<'EOF'
import json, math, sys
work, turn, seeds = sys.argv[1], sys.argv[2], int(sys.argv[3])
m = lambda seed, flag: json.load(open(f"{work}/{turn}-{seed}{flag}/report.json"))["metrics"]
w = [m(s, "") for s in range(seeds)]
o = [m(s, "--no-regularizer") for s in range(seeds)]
d = [a["avg_err_m"] - b["avg_err_m"] for a, b in zip(w, o)]
mean = lambda xs: sum(xs) / len(xs)
se = math.sqrt(sum((x - mean(d)) ** 2 for x in d) / (len(d) - 1) / len(d)) if len(d) > 1 else float("nan")
print(f"| {turn} | {mean([x['avg_err_m'] for x in w]):.3f} | {mean([x['foot_skating_ratio'] for x in w]):.2f} "
      f"| {mean([x['avg_err_m'] for x in o]):.3f} | {mean([x['foot_skating_ratio'] for x in o]):.2f} | {mean(d):+.3f} ± {se:.3f} |")
EOF
done
