#!/usr/bin/env bash
# Issue 37: can the branch fit clips at all, and where does the sampler lose what it fits? The
# straight-through recipe (configs/cpu/regularizer-straight-through.toml) trained on 16 train
# clips and their mirrors only (data/overfit-32, a view of data/bandai-namco-hml whose train
# split is those 32 samples; 60-196 frames, a fixed draw), 400 iterations (~800 views of each
# sample, against ~6 in the 900 iterations on the whole split). Then, on those same clips,
# every pelvis frame a target, the regularizer alone (`--preset off`, no body stage) against
# the base under each sampler setting in turn, from the fit diagnostic (1 step, CFG 1,
# near-argmax) to the default sampler (10 steps, CFG 4, temperature 1), and models/cpu's branch
# beside it. Writes docs/results/issue37/memorise-*.json; ~12 min of training, ~2 min of
# evaluation on 2 cores. A run or JSON that exists is kept.
#
#   scripts/regularizer-memorise.sh [--guided]
#
# --guided: the recipe of configs/cpu/regularizer-guided.toml instead (the control loss under
# CFG 4's text direction; runs/overfit-32-guided, memorise-guided-*.json).
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${MASKCONTROL_BIN:-target/debug/maskcontrol}"
src=data/bandai-namco-hml
data=data/overfit-32
run=runs/overfit-32
out=docs/results/issue37
recipe=configs/cpu/regularizer-straight-through.toml
tag_memorised=memorised
if [ "${1:-}" = --guided ]; then
  run=runs/overfit-32-guided recipe=configs/cpu/regularizer-guided.toml tag_memorised=guided
fi
[ -e "$src/train.txt" ] || { echo "$src: prepare the data first (README, 'Data')" >&2; exit 1; }
if [ ! -e "$data/train.txt" ]; then
  rm -rf "$data.tmp" && mkdir -p "$data.tmp"
  for f in LICENSE NOTICE.md Mean.npy Std.npy new_joint_vecs new_joints texts val.txt test.txt; do
    ln -s "../$(basename "$src")/$f" "$data.tmp/$f"
  done
  python3 - "$src" "$data.tmp" <<'EOF'
import random, sys
import numpy as np
src, out = sys.argv[1:]
ids = [l.strip() for l in open(f"{src}/train.txt") if l.strip() and not l.startswith("M")]
random.seed(5)
random.shuffle(ids)
keep = [i for i in ids if 60 <= np.load(f"{src}/new_joint_vecs/{i}.npy", mmap_mode="r").shape[0] <= 196][:16]
for name in ("train.txt", "train_val.txt", "all.txt"):
    open(f"{out}/{name}", "w").write("".join(f"{i}\n" for i in keep + ["M" + i for i in keep]))
EOF
  mv "$data.tmp" "$data"
fi
if [ ! -e "$run/regularizer.safetensors" ]; then
  config=$run.toml
  sed -e "s#^dataset = .*#dataset = \"$data\"#" -e 's#^iterations = .*#iterations = 400#' \
    -e "s#^out = .*#out = \"$run\"#" -e 's#^validate_every = .*#validate_every = 100000#' \
    -e 's#^milestones = .*#milestones = [100000]#' "$recipe" > "$config"
  "$bin" train regularizer --config "$config" --quiet
  # Read as models/cpu reads its branch.
  [ "$tag_memorised" = guided ] && python3 - "$run/regularizer.json" <<'EOF'
import json, sys
d = json.load(open(sys.argv[1]))
d["guidance"] = "once"
json.dump(d, open(sys.argv[1], "w"), indent=2)
EOF
fi
models=("$run" models/cpu)
[ "$tag_memorised" = guided ] && models=("$run")
every=(--data "$data" --split train --clips 16 --protocol pelvis --density 100% --preset off --body-iters 0)
settings=(
  "fit:--steps 1 --cfg 1 --temperature 0.05"
  "1step-t1:--steps 1 --cfg 1 --temperature 1"
  "1step-cfg4:--steps 1 --cfg 4 --temperature 0.05"
  "10steps-t005:--steps 10 --cfg 1 --temperature 0.05"
  "10steps-t1:--steps 10 --cfg 1 --temperature 1"
  "10steps-cfg2-once:--steps 10 --cfg 2 --temperature 1 --control-guidance once"
  "default-once:--steps 10 --cfg 4 --temperature 1 --control-guidance once"
  "default-both:--steps 10 --cfg 4 --temperature 1 --control-guidance both"
)
for s in "${settings[@]}"; do
  name=${s%%:*}
  read -r -a args <<< "${s#*:}"
  for model in "${models[@]}"; do
    tag=$([ "$model" = "$run" ] && echo $tag_memorised || echo cpu)
    json="$out/memorise-$tag-$name.json"
    extra=()
    [ "$tag" = cpu ] && extra=(--no-base)
    [ "$tag$name" = memorisedfit ] && extra=(--true-base)
    [ -e "$json" ] || { "$bin" eval control --model "$model" "${every[@]}" "${args[@]}" "${extra[@]}" \
      --json "$json.tmp" > /dev/null && mv "$json.tmp" "$json"; }
  done
done
python3 - "$out" "$tag_memorised" "${settings[@]}" <<'EOF'
import json, os, sys
out, tag, settings = sys.argv[1], sys.argv[2], [s.split(":")[0] for s in sys.argv[3:]]
def mean(r, key):
    rows = r.get(key) or []
    return sum(x["mean"] for x in rows) / len(rows) if rows else float("nan")
print(f"{'setting':<20} {tag:>10} {'base':>8} {'models/cpu':>11}")
for name in settings:
    if not os.path.exists(f"{out}/memorise-{tag}-{name}.json"):
        continue
    m = json.load(open(f"{out}/memorise-{tag}-{name}.json"))["reports"][0]
    c = json.load(open(f"{out}/memorise-cpu-{name}.json"))["reports"][0]
    print(f"{name:<20} {mean(m, 'controlled'):>9.3f}m {mean(m, 'base'):>7.3f}m {mean(c, 'controlled'):>10.3f}m")
floor = json.load(open(f"{out}/memorise-memorised-fit.json"))["reports"][0]
print(f"the floor (true base codes): {mean(floor, 'true_base'):.3f} m")
EOF
