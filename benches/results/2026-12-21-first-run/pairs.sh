#!/usr/bin/env bash
# Side by side on one machine: N pairs of first runs, each pair the full-step preview
# (--coarse-step 1) then the default coarse one (×4), so that both see the same load.
# Usage: pairs.sh BIN OUT_DIR [PAIRS]
set -euo pipefail
bin=$1; out=$2; pairs=${3:-3}
here=$(dirname "$0")
for i in $(seq "$pairs"); do
  "$here/run.sh" "$bin" "$out/full-step-$i" 1 --coarse-step 1 | sed "s/^run 1/pair $i, full step:/"
  "$here/run.sh" "$bin" "$out/coarse-$i" 1 | sed "s/^run 1/pair $i, coarse ×4:/"
done
