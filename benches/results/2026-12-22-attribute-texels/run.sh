#!/usr/bin/env bash
# The GPU renderer's attribute texels (commit 9a587b7) against the storage buffer before it
# (b9b474f), with gpu-bench on lavapipe. BEFORE and AFTER are the two builds' binaries.
set -euo pipefail
BEFORE=$1 AFTER=$2 OUT=${3:-.}
C=$OUT/cache
# 32³ × 26: same levels, both binaries, one after the other.
for b in before after; do
  bin=BEFORE; [ $b = after ] && bin=AFTER
  "${!bin}" gpu-bench phantom --dims 32,32,32 --level 1,3 --mode full --size 128x96 \
    --orbit "35,25;250,60" --frames 3 --warm-up 1 --cache "$C/32" --json "$OUT/32-$b.json"
done
# The thesis grid (194×175×175) with 6 channels: 5,941,250 × 6 × 4 B = 143 MB of attributes,
# above lavapipe's 128 MiB storage binding. k = 10 and two levels keep the build short.
T="phantom --dims 194,175,175 --channels 6 --knn 10 --levels 2 --level 2 --size 64x48 --orbit 35,25 --cache $C/thesis"
"$AFTER" gpu-bench $T --mode full,position --frames 2 --warm-up 1 --json "$OUT/thesis-grid-6ch-step0.5-after.json"
for s in 2 4; do
  "$AFTER" gpu-bench $T --mode full,position --frames 1 --warm-up 1 --step $s --json "$OUT/thesis-grid-6ch-step$s-after.json"
done
"$BEFORE" gpu-bench $T --mode full --frames 1 --warm-up 1 --step 2 > /dev/null 2> "$OUT/thesis-grid-6ch-step2-before.log" || true
# Long rays on lavapipe: 32³ at step 0.1 (both binaries), the thesis grid with early
# termination at 0.3.
for b in before after; do
  bin=BEFORE; [ $b = after ] && bin=AFTER
  "${!bin}" gpu-bench phantom --dims 32,32,32 --level 1 --mode full --size 64x48 --orbit 35,25 \
    --frames 1 --warm-up 1 --step 0.1 --cache "$C/32" --json "$OUT/32-step0.1-$b.json"
done
"$AFTER" gpu-bench $T --mode full --frames 1 --warm-up 1 --early-termination 0.3 --json "$OUT/thesis-grid-6ch-step0.5-et0.3-after.json"
