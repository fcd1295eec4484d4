#!/usr/bin/env bash
# Side-by-side benchmark: `maskcontrol bench --sizes paper` (the parts) and benches/pytorch/bench.py
# (the same shapes in PyTorch), in turn, ROUNDS times, on the same machine in the same run; prints
# each part's median over the rounds and the ratio ours / PyTorch.
#
#   benches/pytorch/setup.sh                 # once: the virtualenv with torch
#   cargo build --release
#   benches/pytorch/compare.sh [BATCH]       # BATCH defaults to 1; ROUNDS=3 RUNS=5 THREADS=2
#
# Figures go to out/bench-compare/batch-BATCH.json. Opt-in: not part of any test.
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
batch="${1:-1}"
rounds="${ROUNDS:-3}"
runs="${RUNS:-5}"
threads="${THREADS:-2}"
bin="${MASKCONTROL_BIN:-$root/target/release/maskcontrol}"
python="$root/benches/pytorch/.venv/bin/python"
[[ -x "$python" ]] || { echo "compare.sh: no $python; run benches/pytorch/setup.sh first" >&2; exit 1; }
[[ -x "$bin" ]] || { echo "compare.sh: no $bin; run cargo build --release first" >&2; exit 1; }
out="$root/out/bench-compare"
mkdir -p "$out"
for r in $(seq 1 "$rounds"); do
    echo "round $r/$rounds: ours" >&2
    "$bin" bench --sizes paper --batch "$batch" --presets none --runs "$runs" --threads "$threads" --json "$out/ours-$batch-$r.json" >/dev/null
    echo "round $r/$rounds: PyTorch" >&2
    "$python" "$root/benches/pytorch/bench.py" --batch "$batch" --runs "$runs" --threads "$threads" >"$out/torch-$batch-$r.json"
done
"$python" - "$out" "$batch" "$rounds" <<'PY'
import json, statistics, sys
out, batch, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
ours = [json.load(open(f"{out}/ours-{batch}-{r}.json"))["parts"] for r in range(1, rounds + 1)]
theirs = [json.load(open(f"{out}/torch-{batch}-{r}.json")) for r in range(1, rounds + 1)]
rows = {}
print(f"batch {batch}, {rounds} rounds (median of the rounds' medians); torch {theirs[0]['torch']}, {theirs[0]['threads']} threads")
print(f"{'part':44} {'ours ms':>10} {'PyTorch ms':>11} {'ours/PyTorch':>13}")
for part in theirs[0]["parts"]:
    if part not in ours[0]:
        continue
    a = statistics.median(o[part]["ms"] for o in ours)
    b = statistics.median(t["parts"][part]["ms"] for t in theirs)
    # The ratio per round (ours and PyTorch measured back to back), then its median.
    ratio = statistics.median(o[part]["ms"] / t["parts"][part]["ms"] for o, t in zip(ours, theirs))
    rows[part] = {"ours_ms": a, "pytorch_ms": b, "ratio": ratio}
    print(f"{part:44} {a:10.2f} {b:11.2f} {ratio:13.2f}")
json.dump({"batch": int(batch), "rounds": rounds, "torch": theirs[0]["torch"], "parts": rows}, open(f"{out}/batch-{batch}.json", "w"), indent=2)
PY
