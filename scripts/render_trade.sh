#!/usr/bin/env bash
# The speed–accuracy trade of the CPU renderer, side by side in one run: for every level (and
# the flat t-SNE baseline) × mode × NN backend, frame time, sample agreement and PSNR against
# the exact backend, and PSNR against the ground truth, on the phantom.
#
#   scripts/render_trade.sh [DIMS] [SIZE] [TF]     e.g. scripts/render_trade.sh 64 128x128 labels
#
# DIMS is the phantom's side (default 64), SIZE the image (default 128x128), TF `labels`
# (default; early termination at 0.99) or `empty` (the thesis's timing: nothing visible, no
# ray stops early). Prints a Markdown table; the JSON of every frame is kept in $OUT
# (default /tmp/render-trade).
set -euo pipefail
cd "$(dirname "$0")/.."
N=${1:-64}; SIZE=${2:-128x128}; TF=${3:-labels}
OUT=${OUT:-/tmp/render-trade}; CACHE=${CACHE:-$OUT/cache}
mkdir -p "$OUT"
cargo build --release --no-default-features -q
BIN=${CARGO_TARGET_DIR:-target}/release/hsne-volume
common=(phantom --dims "$N,$N,$N" --cache "$CACHE" --size "$SIZE" --tf "$TF" --json)
[ "$TF" = empty ] && common+=(--early-termination 1)
"$BIN" preprocess phantom --dims "$N,$N,$N" --cache "$CACHE" --flat --json > "$OUT/preprocess.json"
for level in 1 2 3; do
  for nn in exact cell cell-list hnsw; do
    ref=(); [ "$nn" != exact ] && ref=(--reference)
    "$BIN" render "${common[@]}" --level $level --mode full --nn $nn "${ref[@]}" \
        --out "$OUT/l$level-full-$nn.png" > "$OUT/l$level-full-$nn.json"
  done
  "$BIN" render "${common[@]}" --level $level --mode position --reference \
      --out "$OUT/l$level-position.png" > "$OUT/l$level-position.json"
done
"$BIN" render "${common[@]}" --level 0 --mode position --out "$OUT/l0-position.png" > "$OUT/l0-position.json"
"$BIN" render "${common[@]}" --level 0 --mode full --nn hnsw --out "$OUT/l0-full-hnsw.png" > "$OUT/l0-full-hnsw.json"
python3 - "$OUT" <<'PY'
import json, glob, os, sys
out = sys.argv[1]
rows = []
for f in sorted(glob.glob(f"{out}/l*.json")):
    d = json.load(open(f))
    rows.append(d)
def fmt(v, p=3):
    return "—" if v is None else (f"{v:.{p}f}" if isinstance(v, float) else str(v))
print(f"| level | landmarks | mode | nn | frame s | samples | ns/sample (CPU) | sample agreement | PSNR vs exact dB | pixels ≠ exact | PSNR vs truth dB |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for d in sorted(rows, key=lambda d: (d["level"], d["mode"], d["nn"] or "")):
    print(f"| {d['level']} | {d['landmarks']} | {d['mode']} | {d['nn'] or '—'} | {fmt(d['seconds']['frame'])} | {d['samples']} | {fmt(d['ns_per_sample_cpu'], 0)} | {fmt(d['sample_agreement'], 4)} | {fmt(d['psnr_vs_exact_db'], 1)} | {fmt(d['differing_pixel_share_vs_exact'], 4)} | {fmt(d['psnr_vs_ground_truth_db'], 1)} |")
PY
