#!/usr/bin/env bash
# cell-exact against exact (brute force) at levels 1-3 of the 64³ phantom (labels and random
# TF) and of a real volume, the MNI152 2009a template (T1, GM, WM; 3 channels, unlabelled,
# --downsample 2 --mask auto; random TF), 32×32, 2 threads.
# Usage: run.sh BIN MNI_DIR [OUT]   (MNI_DIR holds nilearn 0.14.1's three *_09a_converted
# NIfTI files; OUT defaults to this folder). About 25 minutes on 2 cores.
set -euo pipefail
BIN=${1:?usage: run.sh BIN MNI_DIR [OUT]}
MNI=${2:?usage: run.sh BIN MNI_DIR [OUT]}
OUT=${3:-$(dirname "$0")}
cache=$(mktemp -d)
trap 'rm -rf "$cache"' EXIT
for level in 3 2 1; do
  for tf in labels random; do
    /usr/bin/time -v "$BIN" render phantom --dims 64,64,64 --cache "$cache" --level $level \
      --mode full --nn cell-exact --tf $tf --size 32x32 --reference --json \
      --out "$cache/f.png" > "$OUT/p64-level$level-$tf.json" 2> "$OUT/p64-level$level-$tf.log"
  done
done
files=("$MNI"/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz
       "$MNI"/mni_icbm152_gm_tal_nlin_sym_09a_converted.nii.gz
       "$MNI"/mni_icbm152_wm_tal_nlin_sym_09a_converted.nii.gz)
sha256sum "${files[@]}" | sed "s|$MNI/||" > "$OUT/mni152-inputs.sha256"
for level in 3 2 1; do
  /usr/bin/time -v "$BIN" render "${files[@]}" --downsample 2 --mask auto --cache "$cache" \
    --level $level --mode full --nn cell-exact --tf random --size 32x32 --reference --json \
    --out "$cache/f.png" > "$OUT/mni152-level$level-random.json" 2> "$OUT/mni152-level$level-random.log"
done
