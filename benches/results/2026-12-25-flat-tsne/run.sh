#!/usr/bin/env bash
# The flat t-SNE baseline (every voxel embedded) timed iteration by iteration with
# examples/flat_tsne_probe: in full at 64³, and at the thesis size as far as a session allows
# (stop it with Ctrl-C; each 10 iterations are logged as they finish). Then the thesis size's
# peak memory with 1 + 1 iterations. Needs the hierarchies in the caches (`preprocess phantom
# --dims 64,64,64 --no-embed --no-chain --cache C64`, and the thesis-size build in CT).
# Usage: run.sh PROBE C64/hierarchy-KEY.hsne CT/hierarchy-KEY.hsne [OUT]
set -euo pipefail
PROBE=${1:?usage: run.sh PROBE H64 HTHESIS [OUT]}
H64=${2:?usage: run.sh PROBE H64 HTHESIS [OUT]}
HT=${3:?usage: run.sh PROBE H64 HTHESIS [OUT]}
OUT=${4:-$(dirname "$0")}
/usr/bin/time -v "$PROBE" "$H64" 64 64 64 250 750 50 > "$OUT/p64.log" 2>&1
PROBE_SAVE=1 /usr/bin/time -v "$PROBE" "$HT" 194 175 175 250 750 10 > "$OUT/thesis.log" 2>&1 || true
/usr/bin/time -v "$PROBE" "$HT" 194 175 175 1 1 1 > "$OUT/thesis-peak.log" 2>&1
