#!/usr/bin/env bash
# Full-data mode's first maps without cell centres, and what the centres bought the `cell`
# backend (2 cores). CT, C64 and CM are cache folders holding a hierarchy and its chains as
# `preprocess --no-embed` left them (../2026-12-23-position-maps/run.sh builds all three);
# T1, GM, WM are the MNI152 2009a files of nilearn 0.14.1's wheel
# (../2026-12-22-chain/mni152-inputs.sha256). Each probe builds the full maps a folder lacks
# and caches them; run it on a folder without maps files to time a first build.
set -euo pipefail
cargo build --release --no-default-features --example position_maps_probe --example cell_seed_probe
E=${CARGO_TARGET_DIR:-target}/release/examples
THESIS="phantom --dims 194,175,175"
MNI="$T1 $GM $WM --downsample 2 --mask auto"
export HSNE_VOLUME_MEMORY_LIMIT=off
# What the cell centres buy: run on the commit before this one (f2794f2), whose full maps
# carry searched centres (level 3's maps cached there), then on this one.
$E/cell_seed_probe --cache "$CT" --levels 3 --beams 8,16,24 $THESIS > cellseed-thesis-3.txt
$E/cell_seed_probe --cache "$CT" --levels 2 --beams 8,16,24 $THESIS > cellseed-thesis-2.txt
$E/cell_seed_probe --cache "$C64" --levels 3,2,1 phantom --dims 64,64,64 > cellseed-64.txt
$E/cell_seed_probe --cache "$CM" --levels 3,2,1 $MNI > cellseed-mni152.txt
# First full maps per level without centres (then their cached load). probe-thesis.txt is this
# commit's code. probe-thesis-no-centres.txt, -batched-checks.txt, -prefetch.txt and
# -3-mixed-lists.txt are the same command on the working tree as each step landed (see the
# README's table), and the dropped-*.txt files name the probe-only switch each used.
/usr/bin/time -v $E/position_maps_probe --cache "$CT" --levels 3,2,1 $THESIS > probe-thesis.txt 2>&1
$E/position_maps_probe --cache "$C64" --levels 3,2,1 phantom --dims 64,64,64 > probe-64.txt
$E/position_maps_probe --cache "$CM" --levels 3,2,1 $MNI > probe-mni152.txt
