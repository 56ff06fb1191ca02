#!/usr/bin/env bash
# The thesis-size phantom's level 3, cell-exact, 16×16, every sample searched (--skip-empty
# false), rendered twice on one cache: the first run builds the sets its rays reach and stores
# them, the second loads them.
# Usage: run.sh BIN CACHE OUT; CACHE holds the thesis hierarchy and level 3's maps and
# embedding (a thesis-size `bench` writes them), and no cellsets-*.hsne yet.
set -uo pipefail
BIN=$1; CACHE=$2; OUT=$3
for run in first second; do
  /usr/bin/time -v "$BIN" render phantom --dims 194,175,175 --cache "$CACHE" --level 3 --mode full \
    --nn cell-exact --tf labels --skip-empty false --size 16x16 --json --out "$OUT/$run.png" \
    > "$OUT/thesis-level3-$run.json" 2> "$OUT/thesis-level3-$run.log"
  echo "$run rc=$?"
done
