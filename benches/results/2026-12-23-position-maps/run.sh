#!/usr/bin/env bash
# A level's first visit in 2D-position mode from the chains `preprocess` stores, against the
# full maps full-data mode builds from the same chain (2 cores). Set C64, CT and CM to empty
# cache folders; T1, GM, WM to the MNI152 2009a files of nilearn 0.14.1's wheel
# (../2026-12-22-chain/mni152-inputs.sha256).
set -euo pipefail
cargo build --release --bin hsne-volume --example position_maps_probe
B=${CARGO_TARGET_DIR:-target}/release
P=$B/examples/position_maps_probe
$B/hsne-volume preprocess phantom --dims 64,64,64 --no-embed --cache "$C64" --json > pre-64.json
$P --cache "$C64" --levels 3,2,1 phantom --dims 64,64,64 > probe-64.txt
$B/hsne-volume preprocess "$T1" "$GM" "$WM" --downsample 2 --mask auto --levels 3 --no-embed \
  --cache "$CM" --json > pre-mni152.json
HSNE_VOLUME_MEMORY_LIMIT=off $P --cache "$CM" --levels 3,2,1 "$T1" "$GM" "$WM" --downsample 2 --mask auto > probe-mni152.txt
# Thesis size: the hierarchy (about 50 minutes), then the chain of every level.
/usr/bin/time -v $B/hsne-volume preprocess phantom --dims 194,175,175 --no-embed --cache "$CT" \
  --json > pre-thesis.json 2> pre-thesis.time
# One run per level (each loads the hierarchy); the memory guard estimates a whole build even
# for a cached hierarchy, so it is switched off for the probe. The level 2 and 1 runs were
# stopped once their 2D-position line was printed.
for L in 3 2 1; do
  HSNE_VOLUME_MEMORY_LIMIT=off $P --cache "$CT" --levels $L phantom --dims 194,175,175 \
    > probe-thesis-$L.txt
done
# probe-thesis-3-full.txt: the level 3 command run again to its end (full maps built, stored,
# loaded back).
