#!/usr/bin/env bash
# The hierarchy build's memory before (OLD: the hsne-volume binary of 49fc304, whose hierarchy
# code is 3ab3b63's) and after (NEW: this commit's, 8cc0daf), 2 cores.
set -euo pipefail
# 64³: per-stage seconds and heap peaks, and the cached hierarchies compared.
for side in before after; do
  B=$OLD; [ $side = after ] && B=$NEW
  $B bench --size small --sections hierarchy --scaling none --out bench-64-$side \
    --cache /tmp/b64-$side > bench-64-$side/bench.log 2>&1
  /usr/bin/time -v $B preprocess phantom --dims 64,64,64 --no-embed --cache /tmp/p64-$side \
    --json > preprocess-64-$side.json 2> preprocess-64-$side.time
done
cmp /tmp/b64-before/hierarchy-*.hsne /tmp/b64-after/hierarchy-*.hsne
for f in /tmp/p64-before/*; do cmp "$f" /tmp/p64-after/"$(basename "$f")"; done
# Thesis size. Before: a fresh build; its checkpoint files were hard-linked elsewhere as they
# appeared (the build removes them once the hierarchy is saved). It was stopped after its
# hierarchy and chains were saved.
export HSNE_VOLUME_MEMORY_LIMIT=off
/usr/bin/time -v $OLD preprocess phantom --dims 194,175,175 --no-embed --cache /tmp/hT --json \
  > /dev/null 2> preprocess-thesis-before.time
# After: from the before run's kNN checkpoint only (chain, levels, read-back, save); stopped
# after its hierarchy was saved. VmHWM was read from /proc/PID/status while it ran.
mkdir -p /tmp/hN
ln /tmp/ckpt-save/checkpoint-*-knn.hsck /tmp/hN/
/usr/bin/time -v $NEW preprocess phantom --dims 194,175,175 --no-embed --cache /tmp/hN --json \
  > /dev/null 2> resume-thesis-after.time
cmp /tmp/hN/hierarchy-*.hsne /tmp/ckpt-save/hierarchy-*.hsne  # differs in the recall's last digit
# MNI152 2009a T1 of nilearn 0.14.1's wheel, masked, before and after; files compared.
for side in before after; do
  B=$OLD; [ $side = after ] && B=$NEW
  /usr/bin/time -v $B preprocess "$T1" --downsample 2 --mask auto --no-embed --cache /tmp/mni-$side \
    --json > preprocess-mni152-$side.json 2> preprocess-mni152-$side.time
done
for f in /tmp/mni-before/*; do cmp "$f" /tmp/mni-after/"$(basename "$f")"; done
