#!/usr/bin/env bash
# The long lane: the checks CI (`.ci/run`) leaves out for time. Run it before resolving an issue
# that touches the area of a step; BENCHMARKS.md ("The long lane") has the time of each.
#
#   scripts/full-check.sh [STEP...]      (default: every step, in this order)
#
#   fuzz         1,000,000 mutated inputs per parser (`maskcontrol-fuzz --target all`): no
#                panic, abort or hang
#   kill-resume  a tiny training killed with SIGKILL at least 20 times resumes to exactly the
#                weights of an uninterrupted run (scripts/kill-resume.sh)
#   evaluations  the whole Bandai-Namco test split with the committed models: the tokenizer
#                within 50 mm, the evaluator's ground truth beside its negative controls, and
#                `accurate` putting every target of the paper's three protocols (200 clips each)
#                within 1 mm, Traj. and Loc. Err. 0
#   backends     a second build of the tree with the `ndarray` and `wgpu` features (Mesa's
#                software Vulkan driver where no GPU is present) compared with the CPU backend
#                (scripts/check-backends.sh)
#
# Each step prints its wall time; the script stops at the first failure.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(fuzz kill-resume evaluations backends)
for s in "${steps[@]}"; do
  case "$s" in fuzz | kill-resume | evaluations | backends) ;; *) echo "error: unknown step '$s' (fuzz, kill-resume, evaluations, backends)" >&2; exit 2 ;; esac
done

scripts/setup.sh
# The dev profile, as `cargo run` and `cargo test` build it: no second build of the tree.
cargo build --bins -p maskcontrol -p maskcontrol-fuzz
bin=target/debug/maskcontrol

fuzz() {
  target/debug/maskcontrol-fuzz --target all --inputs 1000000
}

kill_resume() {
  scripts/kill-resume.sh "$bin" 20
}

# `python3 -c CHECK FILE`: CHECK reads the JSON report `r` and exits non-zero with a message.
check_json() {
  python3 -c "import json, sys
r = json.load(open(sys.argv[1]))
$1" "$2"
}

evaluations() {
  local data=data/bandai-namco-hml work
  if [ ! -f "$data/.complete" ]; then
    "$bin" prepare bvh --input data/bandai-namco --preset bandai-namco --mirror --overwrite --out "$data"
    touch "$data/.complete"
  fi
  work="$(mktemp -d)"
  "$bin" vq eval --model models/cpu-tokenizer --data "$data" --split test --json "$work/vq.json"
  check_json 'm = r["mpjpe_mm"]
n = r["motions"]
print(f"tokenizer: {n} test motions, global MPJPE {m:.2f} mm")
sys.exit(0 if m <= 50 else "the committed tokenizer is beyond 50 mm")' "$work/vq.json"
  "$bin" eval text-motion --data "$data" --split test --json "$work/text-motion.json"
  check_json 'g, s, m = (r[k]["r_precision_top3"] for k in ("ground_truth", "shuffled_captions", "mean_motion"))
print(f"evaluator: R-precision top-3 {g:.3f} (shuffled {s:.3f}, mean pose {m:.3f})")
sys.exit(0 if g > 0.8 and s < 0.2 and m < 0.3 else "the evaluator no longer tells the ground truth from its negative controls")' "$work/text-motion.json"
  "$bin" eval control --data "$data" --split test --clips 200 --protocol paper --preset accurate --no-base --json "$work/accurate.json"
  check_json 'line = "{protocol} {name}: Traj. {traj_err_50cm}, Loc. {loc_err_50cm}, Avg. {avg_err_m:.5f} m"
bad = [line.format(**x) for x in r["rows"]
       if x["name"] != "ground truth" and not (x["traj_err_50cm"] == 0 and x["loc_err_50cm"] == 0 and x["avg_err_m"] < 1e-3)]
print("accurate: every protocol within 1 mm" if not bad else "\n".join(bad))
sys.exit("accurate missed its targets" if bad else 0)' "$work/accurate.json"
  rm -rf "$work"
}

backends() {
  if [ ! -e /usr/share/vulkan/icd.d/lvp_icd.x86_64.json ] || ! ldconfig -p | grep -q 'libvulkan\.so\.1'; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mesa-vulkan-drivers libvulkan1 >/dev/null
  fi
  # Its own target folder, so that target/debug/maskcontrol stays the default build (the
  # features change most of the tree: this is a second build of it either way).
  cargo build --features ndarray,wgpu --bin maskcontrol --target-dir target/backends
  scripts/check-backends.sh target/backends/debug/maskcontrol
}

for s in "${steps[@]}"; do
  start=$(date +%s)
  echo "== $s"
  "${s//-/_}"
  echo "== $s: $(($(date +%s) - start)) s"
done
