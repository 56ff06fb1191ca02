#!/usr/bin/env bash
# The influence chain in one pass over every level, and the voxels' answers two hops deep in
# their kNN lists, on real cached hierarchies (2 cores). Build the hierarchies first:
#   hsne-volume preprocess phantom --dims 64,64,64 --no-embed --cache C64
#   hsne-volume preprocess phantom --dims 128,128,128 --no-embed --cache C128
#   hsne-volume preprocess T1 GM WM --downsample 2 --mask auto --levels 3 --no-embed --cache CM
# (T1, GM, WM: the MNI152 2009a files of nilearn 0.14.1's wheel, mni152-inputs.sha256.)
# BEFORE: examples/level_maps_probe built at commit 032f815 (before the two-hop answers).
set -euo pipefail
cargo build --release --no-default-features --example chain_probe --example two_hop_probe \
  --example level_maps_probe --example real_maps_probe
E=${CARGO_TARGET_DIR:-target}/release/examples
$E/chain_probe "$C128"/hierarchy-*.hsne 128 128 128 3 8 > chain-128.txt
$E/two_hop_probe "$C64"/hierarchy-*.hsne 64 64 64 1,2,3 > two-hops-64.txt
PROBE_PRODUCT=1 "$BEFORE" "$C128"/hierarchy-*.hsne 128 128 128 2,3 > maps-128-before.txt
PROBE_PRODUCT=1 $E/level_maps_probe "$C128"/hierarchy-*.hsne 128 128 128 2 > maps-128-after.txt
$E/real_maps_probe --hierarchy "$CM"/hierarchy-*.hsne --levels 1,2,3 "$T1" "$GM" "$WM" \
  --downsample 2 --mask auto > mni152.txt
