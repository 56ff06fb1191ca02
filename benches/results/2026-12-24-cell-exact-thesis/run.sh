#!/usr/bin/env bash
# cell-exact at level 3 of the thesis-size phantom, 32×32, labels and random TF, against
# exact (brute force). Needs the thesis hierarchy and level 3's maps in CACHE (a thesis-size
# `bench` run or `preprocess --dims 194,175,175 --full-maps` builds them). About 7 minutes
# on 2 cores.
set -euo pipefail
BIN=${BIN:-target/release/hsne-volume}
CACHE=${1:?usage: run.sh CACHE [OUT]}
OUT=${2:-.}
for tf in labels random; do
  /usr/bin/time -v "$BIN" render phantom --dims 194,175,175 --cache "$CACHE" --level 3 \
    --mode full --nn cell-exact --tf "$tf" --size 32x32 --reference --json \
    --out "$OUT/l3-$tf.png" > "$OUT/l3-$tf.json" 2> "$OUT/l3-$tf.log"
done
