#!/usr/bin/env bash
# The viewer's first run: `hsne-volume` with no arguments (the 48³ × 26 phantom, --mode auto)
# and an empty cache, until the coarsest level is shown with its embedding and TF, then a
# screenshot and exit. Prints each run's "level N ready … after S s" line, the wall time and
# the CPU seconds (user + system) of the whole run: on a shared machine the wall time moves
# with other tenants' load, the CPU seconds much less.
# Usage: run.sh BIN OUT_DIR [RUNS] [extra viewer arguments...]
set -euo pipefail
bin=$1; out=$2; runs=${3:-2}; shift 3 || shift $#
mkdir -p "$out"
export XDG_RUNTIME_DIR=$(mktemp -d); chmod 700 "$XDG_RUNTIME_DIR"
for i in $(seq "$runs"); do
  cache=$(mktemp -d)
  /usr/bin/time -f "cpu %U %S wall %e" -o "$out/time-$i.txt" \
    xvfb-run -a -s "-screen 0 1280x720x24" "$bin" --cache "$cache" "$@" \
    --screenshot "$out/first-run-$i.png" --frames 10 2>&1 \
    | sed 's/\x1b\[[0-9;]*m//g' > "$out/first-run-$i.log"
  line=$(grep -E "level [0-9]+ ready" "$out/first-run-$i.log" || echo "no level shown")
  read -r _ user sys _ wall < "$out/time-$i.txt"
  printf 'run %d: %s; %.1f s wall to exit, %.1f CPU s\n' "$i" "${line#*INFO }" "$wall" \
    "$(echo "$user + $sys" | bc)"
  rm -rf "$cache"
done
