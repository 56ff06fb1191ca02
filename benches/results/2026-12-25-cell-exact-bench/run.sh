#!/usr/bin/env bash
# Issue 20's "all in one run" at the thesis size: level 3's index, empty-TF frames (16×16, and
# 512×512 for the fast backends), the labels-TF trade (16×16) and the cell-exact rows beside
# cell, cell-list and HNSW (usearch, the fastest HNSW measured here). Level 3 only: a
# cell-exact set costs ~10 ms of CPU there and more on the larger levels.
# Usage: run.sh BIN CACHE [OUT]; CACHE holds the thesis hierarchy and level 3's maps (a
# thesis-size `bench` or `preprocess --dims 194,175,175 --full-maps` writes them).
set -euo pipefail
BIN=${1:?usage: run.sh BIN CACHE [OUT]}
CACHE=${2:?usage: run.sh BIN CACHE [OUT]}
OUT=${3:-$(dirname "$0")}
/usr/bin/time -v "$BIN" bench --size thesis --reuse-hierarchy --cache "$CACHE" \
  --sections rendering --scales 3 --cell-exact --image 16x16 --trade-image 16x16 --runs 1 \
  --scaling none --out "$OUT/bench-thesis-level3" 2>&1 | tee "$OUT/bench-thesis-level3.log"
