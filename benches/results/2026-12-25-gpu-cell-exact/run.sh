#!/usr/bin/env bash
# GPU full-data mode with the cell-exact sets (gpu-bench --nn cell-exact) on whatever adapter
# exists (lavapipe here), each frame against the CPU renderer's exact backend: the 24³
# phantom's levels 1-2 with and without empty-space skipping and, beside them, the GPU's cell
# search against its CPU twin; then a real volume, the MNI152 2009a template (T1, GM, WM;
# unlabelled, --downsample 4 --mask auto), levels 1-3.
# Usage: run.sh BIN MNI_DIR [OUT]   (MNI_DIR holds nilearn 0.14.1's three *_09a_converted
# NIfTI files; OUT defaults to this folder). About 6 minutes on 2 cores with lavapipe.
set -euo pipefail
BIN=${1:?usage: run.sh BIN MNI_DIR [OUT]}
MNI=${2:?usage: run.sh BIN MNI_DIR [OUT]}
OUT=${3:-$(dirname "$0")}
cache=$(mktemp -d)
trap 'rm -rf "$cache"' EXIT
unset DISPLAY WAYLAND_DISPLAY
common=(phantom --dims 24,24,24 --levels 2 --cache "$cache" --level 1,2 --mode full
        --size 96x72 --frames 3 --warm-up 1)
"$BIN" gpu-bench "${common[@]}" --nn cell-exact --json "$OUT/p24-cell-exact.json" \
    2> "$OUT/p24-cell-exact.log"
"$BIN" gpu-bench "${common[@]}" --nn cell-exact --no-skipping \
    --json "$OUT/p24-cell-exact-no-skipping.json" 2> "$OUT/p24-cell-exact-no-skipping.log"
"$BIN" gpu-bench "${common[@]}" --nn cell --json "$OUT/p24-cell.json" 2> "$OUT/p24-cell.log"
files=("$MNI"/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz
       "$MNI"/mni_icbm152_gm_tal_nlin_sym_09a_converted.nii.gz
       "$MNI"/mni_icbm152_wm_tal_nlin_sym_09a_converted.nii.gz)
sha256sum "${files[@]}" | sed "s|$MNI/||" > "$OUT/mni152-inputs.sha256"
"$BIN" gpu-bench "${files[@]}" --downsample 4 --mask auto --cache "$cache" --mode full \
    --nn cell-exact --size 64x64 --frames 1 --warm-up 0 --json "$OUT/mni152-cell-exact.json" \
    2> "$OUT/mni152-cell-exact.log"
