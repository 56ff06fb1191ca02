#!/usr/bin/env bash
# Level maps from the voxels' own kNN lists beside the NN-descent path, on real cached
# hierarchies of the phantom (seed 1, min-max), 2 cores. Build the hierarchies first:
#   hsne-volume preprocess phantom --dims 64,64,64 --cache C64
#   hsne-volume preprocess phantom --dims 96,96,96 --no-embed --cache C96
set -euo pipefail
cargo build --release --no-default-features --example level_maps_probe
P=${CARGO_TARGET_DIR:-target}/release/examples/level_maps_probe
# 64³: against brute force over every voxel and cell centre (cached beside the hierarchy).
PROBE_WHOLE_ROWS=1 $P "$C64"/hierarchy-*.hsne 64 64 64 1,2,3 exact > probe-64.txt
# 96³: the sampled check only (2,000 voxels and cell centres).
$P "$C96"/hierarchy-*.hsne 96 96 96 1,3 noexact > probe-96.txt
# Thesis size (194×175×175 × 26), the maps as the product builds them, then saved and loaded:
#   hsne-volume preprocess phantom --dims 194,175,175 --no-embed --cache CT
PROBE_PRODUCT=1 /usr/bin/time -v $P "$CT"/hierarchy-*.hsne 194 175 175 1,2,3 > probe-thesis.txt
# A real volume: MNI152 2009a T1, GM, WM (nilearn 0.14.1's wheel), half resolution, masked:
#   hsne-volume preprocess T1 GM WM --downsample 2 --mask auto --levels 3 --no-embed --cache CM
cargo build --release --no-default-features --example real_maps_probe
${CARGO_TARGET_DIR:-target}/release/examples/real_maps_probe --hierarchy "$CM"/hierarchy-*.hsne \
  --levels 1 "$T1" "$GM" "$WM" --downsample 2 --mask auto > mni152.txt
