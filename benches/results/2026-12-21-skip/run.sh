#!/usr/bin/env bash
# Position mode's empty-space skipping, side by side: `render --mode position` with
# --skip-empty false and true on the same cached hierarchy, per level and TF, 512², step 0.5,
# 2 threads; RUNS runs each, interleaved, and a byte comparison of the two images.
# Then skip_probe at the thesis size (footprints per level, occupancy per TF edit).
# Usage: run.sh BIN PROBE_BIN CACHE_DIR [RUNS]
set -euo pipefail
bin=$1; probe=$2; cache=$3; runs=${4:-3}
out=$(mktemp -d)
for level in 3 2; do
  for tf in auto random empty; do
    for r in $(seq "$runs"); do
      for skip in false true; do
        "$bin" render phantom --cache "$cache" --level "$level" --mode position --tf "$tf" \
          --size 512x512 --skip-empty "$skip" --out "$out/$level-$tf-$skip.png" --json 2>/dev/null |
          python3 -c "
import json, sys
j = json.load(sys.stdin)
e = j['empty_space'] or {}
print(json.dumps({'level': $level, 'tf': '$tf', 'run': $r, 'skip': '$skip', 'frame_s': j['seconds']['frame'],
  'samples': j['samples'], 'interpolated': j['interpolated_samples'],
  'passed_over': e.get('samples_passed_over'), 'occupied_cells': e.get('occupied_cell_share'),
  'occupied_bricks': e.get('occupied_brick_share'), 'footprints_s': e.get('footprints_seconds'),
  'occupancy_s': e.get('occupancy_seconds')}))"
      done
      cmp -s "$out/$level-$tf-false.png" "$out/$level-$tf-true.png" &&
        echo "{\"level\": $level, \"tf\": \"$tf\", \"run\": $r, \"images\": \"identical\"}" ||
        echo "{\"level\": $level, \"tf\": \"$tf\", \"run\": $r, \"images\": \"DIFFER\"}"
    done
  done
done
"$probe" 194 175 175 7 3
"$probe" 194 175 175 7 10
rm -rf "$out"
