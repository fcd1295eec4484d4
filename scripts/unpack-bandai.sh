#!/usr/bin/env bash
# Unpack the Bandai-Namco motion-capture archives from ../shared into data/bandai-namco/
# (ignored by git). Idempotent: does nothing when they are already there.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
shared="${MASKCONTROL_SHARED:-$root/../shared}"
out="$root/data/bandai-namco"
if [ -d "$out/dataset/Bandai-Namco-Research-Motiondataset-2/data" ] && [ -f "$out/.complete" ]; then
  exit 0
fi
rm -rf "$out.partial" && mkdir -p "$out.partial"
for n in 1 2; do
  tar -xJf "$shared/data/bandai-namco/bandai-namco-$n.tar.xz" -C "$out.partial"
done
cp "$shared/data/bandai-namco/NOTICE.md" "$shared/data/bandai-namco/LICENSE" "$out.partial/"
touch "$out.partial/.complete"
rm -rf "$out" && mv "$out.partial" "$out"
echo "unpacked $(find "$out" -name '*.bvh' | wc -l) BVH clips into $out"
