#!/usr/bin/env bash
# Cell-exact on a real volume: the MNI152 2009a template from nilearn's wheel (T1, GM, WM;
# 3 channels, unlabelled), --downsample 2 --mask auto, levels 1-3, 64x48, random TF, against
# exact. Usage: run-mni152.sh BIN DIR_WITH_THE_THREE_NIFTI_FILES
set -euo pipefail
out=benches/results/2026-12-17-cell-exact
bin=$1
dir=$2
files=("$dir"/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz
       "$dir"/mni_icbm152_gm_tal_nlin_sym_09a_converted.nii.gz
       "$dir"/mni_icbm152_wm_tal_nlin_sym_09a_converted.nii.gz)
sha256sum "${files[@]}" | sed "s|$dir/||" > "$out/mni152-inputs.sha256"
cache=$(mktemp -d)
for level in 3 2 1; do
  for nn in cell-exact cell; do
    "$bin" render "${files[@]}" --downsample 2 --mask auto --cache "$cache" --level $level \
      --nn $nn --tf random --reference --json --size 64x48 --tsne-iterations 300 \
      --out "$cache/f.png" 2>/dev/null > "$out/render-mni152-level$level-$nn.json"
  done
done
rm -rf "$cache"
