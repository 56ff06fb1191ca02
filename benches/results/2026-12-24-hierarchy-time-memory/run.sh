#!/usr/bin/env bash
# Hierarchy time and memory, 2026-12-24 (second session). 2 cores (AMD EPYC, 24 GiB).
# Binaries: `cargo build --release --no-default-features` at each commit named below.
set -euo pipefail
# 1. The kNN trees' in-place merge and back-permutation (f074db7) against 12d8c22: same files.
/usr/bin/time -v $BIN_12d8c22 preprocess --dims 64,64,64 --no-embed --cache /tmp/c64-old \
  > preprocess-64-12d8c22.time 2>&1
/usr/bin/time -v $BIN_f074db7 preprocess --dims 64,64,64 --no-embed --cache /tmp/c64-new \
  > preprocess-64-f074db7.time 2>&1
for f in /tmp/c64-old/*; do cmp "$f" /tmp/c64-new/"$(basename "$f")"; done
# 2. 64³ stage times, one after the other on a quiet machine; the hierarchy files compared.
#    eced9e6: the binary of f074db7 plus the hierarchy without kNN distances (eced9e6 less its
#    checkpoint's recall bits); 2801240: walks, products and descent prefetch; 8729aa4: grid
#    prefetch and the bit seen-set.
for c in eced9e6 2801240 8729aa4; do
  B=BIN_$c
  ${!B} bench --size small --sections hierarchy --scaling none --out bench-64-$c \
    --cache /tmp/s64-$c > /tmp/s64-$c.log 2>&1
  cmp /tmp/s64-eced9e6/hierarchy-*.hsne /tmp/s64-$c/hierarchy-*.hsne
done
# 3. Thesis size, stage by stage (time and heap peak), 8729aa4 alone on the machine.
HSNE_VOLUME_MEMORY_LIMIT=off /usr/bin/time -v $BIN_8729aa4 bench --size thesis \
  --sections hierarchy --scaling none --out bench-thesis-8729aa4 --cache /tmp/tb-cache \
  > bench-thesis-8729aa4/bench.log 2>&1
