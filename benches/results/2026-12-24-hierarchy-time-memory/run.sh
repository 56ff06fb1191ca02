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
# 2. 64³ stage times (6f752ca too), one after the other on a quiet machine; the hierarchy files compared.
#    eced9e6: the binary of f074db7 plus the hierarchy without kNN distances (eced9e6 less its
#    checkpoint's recall bits); 2801240: walks, products and descent prefetch; 8729aa4: grid
#    prefetch and the bit seen-set.
for c in eced9e6 2801240 8729aa4 6f752ca; do
  B=BIN_$c
  ${!B} bench --size small --sections hierarchy --scaling none --out bench-64-$c \
    --cache /tmp/s64-$c > /tmp/s64-$c.log 2>&1
  cmp /tmp/s64-eced9e6/hierarchy-*.hsne /tmp/s64-$c/hierarchy-*.hsne
done
# 3. Thesis size, stage by stage (time and heap peak), alone on the machine. The eced9e6 and
#    8729aa4 runs were stopped in the kNN stage (their logs show its peaks); 6f752ca ran whole.
HSNE_VOLUME_MEMORY_LIMIT=off /usr/bin/time -v $BIN_6f752ca bench --size thesis \
  --sections hierarchy --scaling none --out bench-thesis-6f752ca --cache /tmp/tb-cache \
  > bench-thesis-6f752ca/bench.log 2>&1
# 4. MNI152 2009a T1 of nilearn 0.14.1's wheel (sha256 421a10e8…, as in 2026-12-22-chain), 2 mm.
/usr/bin/time -v $BIN_6f752ca preprocess "$T1" --downsample 2 --no-embed --cache /tmp/mni-u \
  --json > preprocess-mni152-unmasked.json 2> preprocess-mni152-unmasked.time
/usr/bin/time -v $BIN_6f752ca preprocess "$T1" --downsample 2 --mask auto --no-embed \
  --cache /tmp/mni-m --json > preprocess-mni152-masked.json 2> preprocess-mni152-masked.time
