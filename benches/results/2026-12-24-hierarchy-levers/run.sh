#!/usr/bin/env bash
# Levers for the hierarchy's 25 min goal weighed on the 128³ phantom, 2026-12-24 (third
# session). 2 cores (AMD EPYC, 24 GiB). Binaries: `cargo build --release --no-default-features`
# at 9d65114 ($BIN), and the same with huge-pages.patch applied ($BIN_THP).
set -euo pipefail
# 1. Transparent huge pages for every block of 8 MiB or more (madvise; the machine's THP mode is
#    `madvise`). One run each, one after the other; the hierarchies compared.
perf record -F 199 -o /tmp/p128.data $BIN preprocess --dims 128,128,128 --no-embed --cache /tmp/p128 \
  > preprocess-128-4k-pages.log 2>&1
/usr/bin/time -v $BIN_THP preprocess --dims 128,128,128 --no-embed --cache /tmp/t128 \
  > preprocess-128-huge-pages.log 2>&1
cmp /tmp/p128/hierarchy-*.hsne /tmp/t128/hierarchy-*.hsne
# 2. Level 1's transition product with landmark / point locality orders (same bits).
cargo run --release --no-default-features --example transition_order_probe -- 128 128 128 /tmp/p128 \
  > transition-order-128.txt
# 3. The descent's schedule: trees, expand, sample, rounds, leaf, reverse, recall sample.
P=target/release/examples/knn_probe
for cfg in "4 15 90 12 1024 15" "4 15 45 12 1024 15" "8 15 90 12 1024 15" "4 10 60 12 1024 10"; do
  echo "== $cfg"; $P 128 128 128 $cfg 3000 2>&1
done > knn-sweep-128-a.log
for cfg in "8 10 90 12 1024 10" "8 15 90 12 512 15"; do
  echo "== $cfg"; $P 128 128 128 $cfg 3000 2>&1
done > knn-sweep-128-b.log
{ echo "== 8 12 90 12 1024 12"; $P 128 128 128 8 12 90 12 1024 12 3000 2>&1; } > knn-sweep-128-c.log
