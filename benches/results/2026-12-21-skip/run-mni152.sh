#!/usr/bin/env bash
# The same side by side on a real volume: the MNI152 2009a template from nilearn 0.14.1's
# wheel (T1, GM, WM; 3 channels, unlabelled, masked), --downsample 2 --mask auto, position
# mode, 512², levels 3 and 2, TFs auto (the embedding colour map, background transparent),
# random and empty, --skip-empty false/true interleaved, RUNS runs each.
# Usage: run-mni152.sh BIN DIR_WITH_THE_THREE_NIFTI_FILES [RUNS]
set -euo pipefail
bin=$1; dir=$2; runs=${3:-3}
files=("$dir"/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz
       "$dir"/mni_icbm152_gm_tal_nlin_sym_09a_converted.nii.gz
       "$dir"/mni_icbm152_wm_tal_nlin_sym_09a_converted.nii.gz)
sha256sum "${files[@]}" | sed "s|$dir/||" >&2
cache=$(mktemp -d); out=$(mktemp -d)
for level in 3 2; do
  for tf in auto random empty; do
    for r in $(seq "$runs"); do
      for skip in false true; do
        "$bin" render "${files[@]}" --downsample 2 --mask auto --cache "$cache" --level "$level" \
          --mode position --tf "$tf" --size 512x512 --skip-empty "$skip" \
          --out "$out/$level-$tf-$skip.png" --json 2>/dev/null |
          python3 -c "
import json, sys
j = json.load(sys.stdin)
e = j['empty_space'] or {}
print(json.dumps({'data': 'mni152', 'level': $level, 'tf': '$tf', 'run': $r, 'skip': '$skip',
  'frame_s': j['seconds']['frame'], 'samples': j['samples'], 'interpolated': j['interpolated_samples'],
  'passed_over': e.get('samples_passed_over'), 'occupied_cells': e.get('occupied_cell_share'),
  'occupied_bricks': e.get('occupied_brick_share'), 'footprints_s': e.get('footprints_seconds'),
  'occupancy_s': e.get('occupancy_seconds')}))"
      done
      cmp -s "$out/$level-$tf-false.png" "$out/$level-$tf-true.png" &&
        echo "{\"data\": \"mni152\", \"level\": $level, \"tf\": \"$tf\", \"run\": $r, \"images\": \"identical\"}" ||
        echo "{\"data\": \"mni152\", \"level\": $level, \"tf\": \"$tf\", \"run\": $r, \"images\": \"DIFFER\"}"
    done
  done
done
rm -rf "$cache" "$out"
