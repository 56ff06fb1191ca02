#!/usr/bin/env bash
# Full-data mode's first maps at the thesis size, the code of 49fc304 against the code before
# (3ab3b63), 2 cores. CT is a cache folder holding the thesis-size hierarchy and its chains as
# `preprocess --no-embed` leaves them (the first command; about 50 minutes, 17 GiB). Each probe
# builds the full maps a folder lacks and caches them, so the maps files are removed before
# each run to time a first build.
set -euo pipefail
B=${CARGO_TARGET_DIR:-target}/release
THESIS="phantom --dims 194,175,175"
export HSNE_VOLUME_MEMORY_LIMIT=off
cargo build --release --no-default-features --bin hsne-volume --example position_maps_probe
$B/hsne-volume preprocess $THESIS --no-embed --cache "$CT" --json > /dev/null
# This commit's code, twice, on a quiet machine.
for run in 1 2; do
  rm -f "$CT"/maps-*
  /usr/bin/time -v $B/examples/position_maps_probe --cache "$CT" --levels 3,2,1 $THESIS \
    > probe-thesis-run$run.txt 2>&1
done
# Not run for this report: side by side, OLD being position_maps_probe built from 3ab3b63 and
# NEW this commit's, alternated on the same quiet machine.
for side in old new old new; do
  P=$OLD; [ $side = new ] && P=$NEW
  rm -f "$CT"/maps-*
  $P --cache "$CT" --levels 3,2,1 $THESIS > ab-$side-$((++n)).txt 2>&1
done
