#!/usr/bin/env bash
# NN-descent by local join against the pull rounds, 2026-12-25. 2 cores (AMD EPYC, 24 GiB).
# Binaries: `cargo build --release --no-default-features --bin hsne-volume --example knn_probe
# --example position_maps_probe`: knn_probe and hsne-volume with b33ba2d's code, the probe of the
# maps at 440bfb6 (which only caps the join sets at k members each: nothing changes at k = 90).
# knn_probe X Y Z TREES EXPAND SAMPLE ROUNDS LEAF REVERSE RECALL_SAMPLE JOIN(1)/PULL(0)
set -euo pipefail
B=${CARGO_TARGET_DIR:-target}/release
P=$B/examples/knn_probe
# 96³ side by side, one after another: join 40 + 40 (default), pull 15 + 15 × 90, join 36 + 36.
for c in "40 40 1" "15 15 0" "36 36 1"; do set -- $c; echo "== fwd $1 rev $2 join $3"
  /usr/bin/time -f "%e s %M kB" $P 96 96 96 4 $1 90 12 1024 $2 3000 $3 2>&1
done > knn-96-join-pull-join36.log
# Start graphs with the join (kept only through grep: knn-96-start-graphs.txt).
for c in "2 1024" "1 1024" "4 512" "3 1024"; do set -- $c
  $P 96 96 96 $1 40 90 12 $2 40 3000 1
done
# The thesis-size hierarchy, alone on the machine.
HSNE_VOLUME_MEMORY_LIMIT=off /usr/bin/time -v $B/hsne-volume bench --size thesis \
  --sections hierarchy --scaling none --out bench-thesis-b33ba2d --cache /tmp/tb-join \
  > bench-thesis-b33ba2d/bench.log 2>&1
# The level maps on that hierarchy: chains first (the bench saved the hierarchy), then each
# level's first full maps with their agreement against brute force.
# (This run was stopped once the three chain files were written, about 5 min in, while its
# JSON summary was still re-chaining every level for the label purity.)
HSNE_VOLUME_MEMORY_LIMIT=off $B/hsne-volume preprocess phantom --dims 194,175,175 --no-embed \
  --cache /tmp/tb-join --json > /dev/null
rm -f /tmp/tb-join/maps-*
HSNE_VOLUME_MEMORY_LIMIT=off /usr/bin/time -v $B/examples/position_maps_probe --cache /tmp/tb-join \
  --levels 3,2,1 phantom --dims 194,175,175 > maps-probe-thesis.txt 2>&1
