#!/usr/bin/env bash
# Level maps on a real hierarchy: the landmark graph from the level's transition matrix against
# the NN-descent graph, side by side (issue 19, item 2).
# Usage: run.sh BIN_DIR OUT   (BIN_DIR holds hsne-volume and examples/level_maps_probe,
# e.g. $CARGO_TARGET_DIR/release after `cargo build --release --no-default-features
# --example level_maps_probe`).
set -euo pipefail
BIN=$1
OUT=$2
mkdir -p "$OUT"
for DIMS in 64 96; do
  CACHE=$OUT/cache$DIMS
  "$BIN/hsne-volume" preprocess phantom --dims $DIMS,$DIMS,$DIMS --no-embed --cache "$CACHE"
  H=$(ls "$CACHE"/hierarchy-*.hsne)
  # Every voxel against brute force at 64³; the 2,000-point check only at 96³ (brute force
  # there is about half an hour per level on 2 cores).
  EXACT=exact
  [ "$DIMS" = 96 ] && EXACT=noexact
  "$BIN/examples/level_maps_probe" "$H" $DIMS $DIMS $DIMS 3,2,1 $EXACT 96/16/4/3/16 \
    | tee "$OUT/probe-$DIMS.txt"
done
