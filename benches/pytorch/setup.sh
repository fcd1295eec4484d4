#!/usr/bin/env bash
# Makes benches/pytorch/.venv with PyTorch from PyPI, for the side-by-side benchmark
# (benches/pytorch/bench.py). Opt-in: nothing else in the repository needs it.
#
# PyPI's Linux torch wheel is the CUDA build: it runs on the CPU, but pip also fetches the
# NVIDIA runtime wheels it links against (about 3 GB in all). Where a CPU-only index can be
# reached, set TORCH_INDEX (e.g. https://download.pytorch.org/whl/cpu) to get the 200 MB build.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
python3 -m venv "$here/.venv"
"$here/.venv/bin/pip" install --quiet --upgrade pip
if [[ -n "${TORCH_INDEX:-}" ]]; then
    "$here/.venv/bin/pip" install --quiet torch numpy --index-url "$TORCH_INDEX"
else
    "$here/.venv/bin/pip" install --quiet torch numpy
fi
"$here/.venv/bin/python" -c 'import torch; print("torch", torch.__version__, "threads", torch.get_num_threads())'
