#!/usr/bin/env bash
# Unpack the Bandai-Namco archives (if needed) and build the project's standard training
# dataset at data/bandai-namco-hml/ (HumanML3D layout, mirrored copies included).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
"$root/scripts/unpack-bandai.sh"
cd "$root"
cargo run -- prepare bvh --input data/bandai-namco --preset bandai-namco --mirror --overwrite \
  --out data/bandai-namco-hml "$@"
