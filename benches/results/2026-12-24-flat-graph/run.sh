#!/usr/bin/env bash
# The flat baseline (every voxel a landmark) at the thesis size, searched over the
# hierarchy's kNN graph of the voxels (`--flat graph`): no HNSW index, no t-SNE.
# Needs the thesis hierarchy in CACHE (any earlier `bench --size thesis` builds it; about
# 35 min). About 10 minutes on 2 cores.
set -euo pipefail
BIN=${BIN:-target/release/hsne-volume}
CACHE=${1:?usage: run.sh CACHE [OUT]}
OUT=${2:-bench-thesis-flat-graph}
mkdir -p "$OUT"
/usr/bin/time -v "$BIN" bench --size thesis --reuse-hierarchy --cache "$CACHE" \
  --sections hierarchy,rendering --scales 0 --flat graph --image 64x64 --trade-image 8x8 \
  --runs 1 --scaling none --out "$OUT" 2>&1 | tee "$OUT/run.log"
