#!/usr/bin/env bash
# The kNN graph and level 1's transition product brick by brick, and their merges
# (examples/brick_merge_probe.rs, examples/brick_transition_probe.rs). Output into this folder.
set -euo pipefail
cd "$(dirname "$0")"
cargo build --release --no-default-features --example brick_merge_probe --example brick_transition_probe
T=${CARGO_TARGET_DIR:-../../../target}/release/examples
for trees in 1 0 2; do "$T/brick_merge_probe" 64 64 64 90 $trees > knn-64-trees$trees.txt; done
"$T/brick_merge_probe" 96 96 96 90 1 > knn-96-trees1.txt
# Holds every brick's unpruned partial product: about 9 GB at 64³.
"$T/brick_transition_probe" 64 64 64 > transition-64.txt
