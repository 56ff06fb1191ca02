#!/usr/bin/env bash
# Cell-exact candidate sets: builder settings on a synthetic level (probe), then whole frames
# against exact on the 24³ phantom's real hierarchy. Run from the repository root.
set -euo pipefail
out=benches/results/2026-12-17-cell-exact
cargo build --release --no-default-features --example cell_exact_probe --bin hsne-volume
bin="${CARGO_TARGET_DIR:-target}/release"
"$bin/examples/cell_exact_probe" 24 24 24 7 60 0/48/0 0/48/64 1/48/64 3/48/64 3/100/200 | tee "$out/probe-24.txt"
"$bin/examples/cell_exact_probe" 64 64 64 64 40 0/48/0 0/48/64 1/48/64 | tee "$out/probe-64.txt"
cache=$(mktemp -d)
for level in 1 2 3; do
  for nn in cell-exact cell; do
    "$bin/hsne-volume" render phantom --dims 24,24,24 --levels 3 --cache "$cache" --level $level \
      --nn $nn --tf random --reference --json --size 64x48 --out "$cache/f.png" 2>/dev/null \
      > "$out/render-24-level$level-$nn.json"
  done
done
rm -rf "$cache"
