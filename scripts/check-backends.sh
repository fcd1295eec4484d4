#!/usr/bin/env bash
# The optional backends must run, not only compile: a short generation with the committed model
# and one tokenizer training step on --backend ndarray and on --backend wgpu (through Mesa's
# software Vulkan driver, lavapipe, where no GPU is present), each compared with the CPU backend.
#
#   scripts/check-backends.sh [BINARY]   (BINARY built with --features ndarray,wgpu;
#                                         default target/debug/maskcontrol)
#
# Generation draws its random numbers on the host, so every backend gets the same ones and the
# joints must agree within 5e-3 m (the pelvis path integrates per-frame velocities, so float
# rounding grows along the motion: with the retrained models/cpu an 80-frame walk differs by up to
# 2.5e-3 m on ndarray and 3.4e-3 m on wgpu, mean 5e-4 to 8e-4 m; a wrong kernel moves joints by
# centimetres to metres); the training step starts from the committed tokenizer
# (models/cpu-tokenizer) with argmin codes and no dropout, so its loss and the validation MPJPE
# of the updated encoder and decoder (the unquantized latent) must agree within 1e-3 (relative).
# The quantized MPJPE is printed but not compared: a weight difference of float rounding can
# move a token whose two nearest codes are almost equally near to the other one, and one code
# changes that figure by tenths of a millimetre. Needs data/bandai-namco
# (scripts/unpack-bandai.sh) and the sentence encoder (scripts/setup-text-encoder.sh).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
bin="${1:-target/debug/maskcontrol}"
backends="${BACKENDS:-ndarray wgpu}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
# The Vulkan loader wants a runtime folder, which a CI shell may not have.
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$work/xdg}"
mkdir -p "$XDG_RUNTIME_DIR" && chmod 700 "$XDG_RUNTIME_DIR"

# A small real dataset: twelve clips, mirrored.
mkdir -p "$work/bvh"
for clip in dataset-2_walk_normal_001 dataset-2_walk_active_005 dataset-2_run_normal_032 dataset-2_wave-left-hand_normal_013 \
  dataset-2_wave-right-hand_active_013 dataset-2_raise-up-right-hand_normal_031 dataset-2_raise-up-left-hand_elderly_009 \
  dataset-2_walk-turn-left_normal_003 dataset-1_bow_active_001 dataset-1_slash_normal_001 \
  dataset-2_walk-turn-left_active_023 dataset-2_raise-up-both-hands_active_014; do  # the last two fall in the val split
  n="${clip:8:1}"
  cp "data/bandai-namco/dataset/Bandai-Namco-Research-Motiondataset-$n/data/$clip.bvh" "$work/bvh/"
done
"$bin" prepare bvh --input "$work/bvh" --preset bandai-namco --mirror --out "$work/ds" >/dev/null

generate() { # backend
  "$bin" --backend "$1" generate --text "a person walks forward and waves" --length 80 --seed 5 --out "$work/gen-$1" >/dev/null
}
train_step() { # backend
  "$bin" --backend "$1" train vq --config configs/cpu/vq-finetune.toml --from models/cpu-tokenizer --dataset "$work/ds" \
    --iterations 1 --out "$work/train-$1" --quiet >/dev/null
  python3 -c 'import json,sys
lines=[json.loads(l) for l in open(sys.argv[1])]
v=next(l["validation"] for l in lines if "validation" in l)
print(next(l["loss"] for l in lines if "loss" in l), v["unquantized_mpjpe_mm"], v["mpjpe_mm"])' "$work/train-$1/metrics.jsonl"
}
agree() { # a b name
  python3 -c 'import sys
a,b=float(sys.argv[1]),float(sys.argv[2])
rel=abs(a-b)/max(abs(a),abs(b),1e-12)
print(f"  {sys.argv[3]}: {a:.6g} vs {b:.6g} (relative difference {rel:.2e})")
sys.exit(0 if rel<=1e-3 else 1)' "$1" "$2" "$3"
}

generate cpu
read -r cpu_loss cpu_mpjpe cpu_quantized < <(train_step cpu)
status=0
for backend in $backends; do
  echo "== $backend"
  if ! generate "$backend"; then echo "  generation failed on $backend"; status=1; continue; fi
  "$bin" motion compare "$work/gen-cpu/joints.npy" "$work/gen-$backend/joints.npy" --max-diff 5e-3 | sed 's/^/  /' || status=1
  if ! out="$(train_step "$backend")"; then echo "  the training step failed on $backend"; status=1; continue; fi
  read -r loss mpjpe quantized <<<"$out"
  agree "$cpu_loss" "$loss" "loss of the step" || status=1
  agree "$cpu_mpjpe" "$mpjpe" "validation MPJPE (mm) of the unquantized latent after it" || status=1
  echo "  validation MPJPE (mm) with codes after it: $cpu_quantized vs $quantized (not compared)"
done
exit $status
