#!/usr/bin/env bash
# Training survives being killed: a tiny tokenizer training is killed with SIGKILL at random
# moments (at least KILLS times; it writes a checkpoint and its model files at every iteration,
# so many kills land inside those writes), resumed each time, and must end with exactly the
# weights of an uninterrupted run. Meanwhile a reader polls the run folder: every checkpoint it
# finds must be complete (its state parses, its weight file is whole), and the model folder must
# load whenever it exists (`vq reconstruct` through it).
#
#   scripts/kill-resume.sh [BINARY] [KILLS]     (default target/debug/maskcontrol, 20)
#
# Needs data/bandai-namco (scripts/unpack-bandai.sh) and python3.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
bin="$(realpath "${1:-target/debug/maskcontrol}")"
kills="${2:-20}"
iterations=1500
work="$(mktemp -d)"
trap 'touch "$work/stop"; wait 2>/dev/null; [ -n "${KEEP:-}" ] && echo "kept $work" || rm -rf "$work"' EXIT

mkdir -p "$work/bvh"
for clip in dataset-2_walk_normal_001 dataset-2_run_normal_032 dataset-2_wave-left-hand_normal_013 dataset-2_raise-up-right-hand_normal_031; do
  cp "data/bandai-namco/dataset/Bandai-Namco-Research-Motiondataset-2/data/$clip.bvh" "$work/bvh/"
done
"$bin" prepare bvh --input "$work/bvh" --preset bandai-namco --mirror --out "$work/ds" >/dev/null
features="$work/ds/new_joint_vecs/dataset-2_walk_normal_001.npy"
cat >"$work/train.toml" <<TOML
[model]
preset = "tiny"
[data]
dataset = "$work/ds"
window = 32
batch_size = 8
[optim]
lr = 2e-3
[run]
iterations = $iterations
seed = 11
out = "$work/run"
checkpoint_every = 1
validate_every = 100000
log_every = 1
TOML

echo "uninterrupted run ..."
"$bin" train vq --config "$work/train.toml" --out "$work/reference" --quiet >/dev/null

# The reader: polls the run folder until told to stop.
cat >"$work/reader.py" <<'PY'
import json, os, struct, subprocess, sys, time
run, binary, features, stop, log = sys.argv[1:6]
checks = failures = 0
def report(problem):
    global failures
    failures += 1
    print(problem, file=open(log, "a"))
def whole_safetensors(path):
    data = open(path, "rb").read()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    end = max((v["data_offsets"][1] for k, v in header.items() if k != "__metadata__"), default=0)
    return len(data) == 8 + n + end
while not os.path.exists(stop):
    ckpt = os.path.join(run, "checkpoint")
    try:
        state = open(os.path.join(ckpt, "state.json")).read()
        weights = os.path.join(ckpt, "weights.safetensors")
        checks += 1
        json.loads(state)
        if not whole_safetensors(weights):
            report("a checkpoint's weight file is cut short")
    except FileNotFoundError:
        pass  # between two renames, or not written yet: absent is not half-written
    except Exception as e:
        report(f"checkpoint: {e!r}")
    if os.path.exists(os.path.join(run, "manifest.json")):
        checks += 1
        o = subprocess.run([binary, "vq", "reconstruct", "--model", run, "--features", features, "--out", os.path.join(os.path.dirname(stop), "rec.npy")], capture_output=True, text=True)
        if o.returncode != 0:
            report("model folder: " + o.stderr.strip())
    time.sleep(0.02)
print(checks, failures)
PY
python3 "$work/reader.py" "$work/run" "$bin" "$features" "$work/stop" "$work/reader.log" >"$work/reader.out" &
reader=$!

echo "killed run ($kills kills) ..."
iteration_of() { python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["iteration"])' "$1/checkpoint/state.json" 2>/dev/null || echo 0; }
done_kills=0
resumes=0
in_checkpoint=0
in_model_file=0
while [ "$done_kills" -lt "$kills" ]; do
  args=(train vq --config "$work/train.toml" --quiet)
  if [ -n "$(find "$work/run" -maxdepth 2 -path "*checkpoint*" -name state.json 2>/dev/null)" ]; then
    args+=(--resume)
    resumes=$((resumes + 1))
  fi
  "$bin" "${args[@]}" >/dev/null 2>"$work/train.err" &
  pid=$!
  sleep "$(python3 -c 'import random; print(round(random.uniform(0.3, 2.5), 3))')"
  if kill -9 "$pid" 2>/dev/null; then
    done_kills=$((done_kills + 1))
    # What the kill interrupted: a checkpoint being staged or swapped, a model file being written.
    # (the process's id names its staging folder and temporary files).
    [ -n "$(find "$work/run" -maxdepth 1 -name ".checkpoint.*-$pid" 2>/dev/null)" ] && in_checkpoint=$((in_checkpoint + 1))
    [ -n "$(find "$work/run" -maxdepth 1 -name ".*.tmp-$pid" 2>/dev/null)" ] && in_model_file=$((in_model_file + 1))
  fi
  wait "$pid" 2>/dev/null || true
  if grep -q "^error" "$work/train.err"; then
    echo "the training refused to resume: $(cat "$work/train.err")"
    exit 1
  fi
  if [ "$(iteration_of "$work/run")" = "$iterations" ]; then
    echo "the run finished after $done_kills kills: raise the iterations"
    exit 1
  fi
done
"$bin" train vq --config "$work/train.toml" --resume --quiet >/dev/null
resumes=$((resumes + 1))
touch "$work/stop"
wait "$reader"
read -r checks failures <"$work/reader.out"

iteration=$(iteration_of "$work/run")
# Tensor by tensor: the writers may order a file's header differently from run to run.
equal=yes
for f in checkpoint/weights.safetensors checkpoint/optimizer.bpk vq.safetensors; do
  echo "$f: $(python3 scripts/compare-weights.py "$work/reference/$f" "$work/run/$f" 2>&1)"
  python3 scripts/compare-weights.py "$work/reference/$f" "$work/run/$f" >/dev/null 2>&1 || equal=no
done
echo "kills: $done_kills ($in_checkpoint left a checkpoint mid-write, $in_model_file a model file mid-write), resumes: $resumes, final iteration: $iteration of $iterations"
echo "final weights and optimizer state equal to the uninterrupted run's, bit for bit: $equal"
echo "reader: $checks checks of the checkpoint and the model folder, $failures saw a half-written one"
[ -s "$work/reader.log" ] && sed 's/^/  /' "$work/reader.log" | head -20
[ "$equal" = yes ] && [ "$failures" = 0 ] && [ "$iteration" = "$iterations" ]
