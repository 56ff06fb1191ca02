#!/usr/bin/env bash
# The influence chain with the next area of influence prefetched, and the voxels' answers two
# hops deep checked after their descent (list 8 where a list holds < 1 landmark), on cached
# hierarchies (2 cores). Build the hierarchies first (as in ../2026-12-22-chain/run.sh):
#   hsne-volume preprocess phantom --dims 64,64,64 --no-embed --cache C64
#   hsne-volume preprocess phantom --dims 128,128,128 --no-embed --cache C128
#   hsne-volume preprocess phantom --dims 194,175,175 --no-embed --cache CT
#   hsne-volume preprocess T1 GM WM --downsample 2 --mask auto --levels 3 --no-embed --cache CM
# (T1, GM, WM: the MNI152 2009a files of nilearn 0.14.1's wheel,
# ../2026-12-22-chain/mni152-inputs.sha256.)
set -euo pipefail
cargo build --release --no-default-features --example chain_probe --example level_maps_probe \
  --example real_maps_probe
E=${CARGO_TARGET_DIR:-target}/release/examples
$E/chain_probe "$C128"/hierarchy-*.hsne 128 128 128 3 8 > chain-128.txt
PROBE_QUICK=1 $E/chain_probe "$C128"/hierarchy-*.hsne 128 128 128 3 1,8 > chain-128-order.txt
# The cell centres' search list and graph (64³, against brute force over every cell centre).
$E/level_maps_probe "$C64"/hierarchy-*.hsne 64 64 64 1,2,3 exact 96/16/4/3/16 96/16/4/3/4 \
  96/16/4/3/2 96/16/4/3/1 > cellbeam-64.txt
$E/level_maps_probe "$C64"/hierarchy-*.hsne 64 64 64 2,3 exact > probe-64.txt
$E/real_maps_probe --hierarchy "$CM"/hierarchy-*.hsne --levels 1,2,3 "$T1" "$GM" "$WM" \
  --downsample 2 --mask auto > mni152.txt
# Thesis size, levels 2 and 3 as the product builds them, chain included.
PROBE_PRODUCT=1 $E/level_maps_probe "$CT"/hierarchy-*.hsne 194 175 175 2,3 > maps-thesis.txt
# cellgraph-64.txt and thesis-l3-beam*.txt came from builds with temporary overrides (the cell
# centres searched on the 32-neighbour diversified graph; the descent's list set by an
# environment variable), which were removed before the commit: see README.md.
