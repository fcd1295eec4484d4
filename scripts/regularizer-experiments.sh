#!/usr/bin/env bash
# Issue 37's experiments on the Logits Regularizer alone (`--preset off`), pelvis protocol,
# mixed densities: docs/results/regularizer.md ("Issue 37: the five hypotheses") reads their
# outputs. Each writes docs/results/issue37/NAME.{json,md} and is skipped when its JSON exists,
# so an interrupted run resumes where it stopped. About 8 min on 2 cores (dev profile).
#
#   scripts/regularizer-experiments.sh [--model DIR] [--clips N] [--only NAME,NAME]
#                                      [--prefix P] [--no-base]
#
# The validation split has 130 usable clips; --clips above that takes them all. Another branch
# (e.g. `--model runs/regularizer-sparse-cpu --prefix sparse --no-base`) writes P-NAME files;
# `scripts/paired-errors.py P-NAME.json --base-from NAME.json` compares it with the base's
# cases (the same clips, targets and seeds).
set -euo pipefail
cd "$(dirname "$0")/.."
model=models/cpu
clips=200
only=""
prefix=""
no_base=()
while [ $# -gt 0 ]; do
  case "$1" in
    --model) model="$2"; shift 2 ;;
    --clips) clips="$2"; shift 2 ;;
    --only) only="$2"; shift 2 ;;
    --prefix) prefix="$2-"; shift 2 ;;
    --no-base) no_base=(--no-base); shift ;;
    *) echo "unknown argument: $1" >&2; exit 2 ;;
  esac
done
bin="${MASKCONTROL_BIN:-target/debug/maskcontrol}"
out=docs/results/issue37
mkdir -p "$out"

run() {
  local name="$1" split="$2"
  shift 2
  if [ -n "$only" ] && [[ ",$only," != *",$name,"* ]]; then return; fi
  name="$prefix$name"
  if [ -e "$out/$name.json" ]; then echo "== $name: done before ($out/$name.json)"; return; fi
  echo "== $name ($(date -u +%H:%M:%S))"
  local start=$SECONDS extra=("${no_base[@]}")
  if [[ " $* " == *" --no-base "* ]]; then extra=(); fi
  "$bin" eval control --model "$model" --data data/bandai-namco-hml --split "$split" \
    --clips "$clips" --protocol pelvis --preset off \
    --json "$out/$name.json.tmp" --markdown "$out/$name.md" "${extra[@]}" "$@"
  mv "$out/$name.json.tmp" "$out/$name.json"
  echo "== $name: $((SECONDS - start)) s"
}

# The default sampler (10 steps, CFG 4), with the per-step trace (hypothesis 2, A.10).
run default-val-pelvis val --trace "$out/${prefix}trace-val-pelvis.json"
# Hypothesis 1: 1 step, CFG 1, decoding at temperature 1 against near-argmax, val and train.
run h1-val-1step-t1 val --steps 1 --cfg 1 --temperature 1
run h1-val-1step-t005 val --steps 1 --cfg 1 --temperature 0.05
run h1-train-1step-t1 train --steps 1 --cfg 1 --temperature 1
run h1-train-1step-t005 train --steps 1 --cfg 1 --temperature 0.05
run h1-train-10steps train --trace "$out/${prefix}trace-train-pelvis.json"
# Hypothesis 4: the branch in the conditional pass only, or its change added once.
run h4-val-conditional val --no-base --control-guidance conditional
run h4-val-once val --no-base --control-guidance once
# Hypothesis 5 (the padding read as masked, `--masked-pads`) was rejected and its flag retired
# (h5-val-masked-pads.json: 0.425 against 0.426 m; git keeps it, before this script's commit).
# A.9: 4 steps with the branch (against 10 without: default-val-pelvis's base row).
run a9-val-4steps val --no-base --steps 4
