#!/usr/bin/env bash
# The tree backend (--nn tree) against exact (brute force): sample agreement, frame time and
# the share of the level each search measured, at levels 1-3 of the 64³ phantom (32×32), of
# the MNI152 2009a template (T1, GM, WM; --downsample 2 --mask auto; 64×64 and 256×256) and
# at levels 3 and 1 of the thesis size (16×16), random TF, 2 threads.
# Usage: run.sh BIN MNI_DIR THESIS_CACHE [OUT]   (MNI_DIR holds nilearn 0.14.1's three
# *_09a_converted NIfTI files; THESIS_CACHE a cache with the thesis size's hierarchy and maps,
# or an empty folder to build them, about 25 minutes more; OUT defaults to this folder).
set -euo pipefail
BIN=${1:?usage: run.sh BIN MNI_DIR THESIS_CACHE [OUT]}
MNI=${2:?usage: run.sh BIN MNI_DIR THESIS_CACHE [OUT]}
THESIS=${3:?usage: run.sh BIN MNI_DIR THESIS_CACHE [OUT]}
OUT=${4:-$(dirname "$0")}
cache=${CACHE:-$(mktemp -d)}
frame=$(mktemp -d)
trap 'rm -rf "$frame"' EXIT
run() { # name, render arguments...
  local name=$1; shift
  /usr/bin/time -v "$BIN" render "$@" --mode full --nn tree --tf random --reference --json \
    --out "$frame/f.png" > "$OUT/$name.json" 2> "$OUT/$name.log"
}
for level in 3 2 1; do
  run p64-level$level phantom --dims 64,64,64 --cache "$cache" --level $level --size 32x32
done
files=("$MNI"/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz
       "$MNI"/mni_icbm152_gm_tal_nlin_sym_09a_converted.nii.gz
       "$MNI"/mni_icbm152_wm_tal_nlin_sym_09a_converted.nii.gz)
sha256sum "${files[@]}" | sed "s|$MNI/||" > "$OUT/mni152-inputs.sha256"
for level in 3 2 1; do
  run mni152-level$level "${files[@]}" --downsample 2 --mask auto --cache "$cache" \
    --level $level --size 64x64
done
run mni152-level1-256 "${files[@]}" --downsample 2 --mask auto --cache "$cache" --level 1 \
  --size 256x256
# The random TF does not read the embedding, and level 1's full t-SNE (894 k landmarks) would
# take longer than the frames: a short one is cached instead.
for level in 3 1; do
  run thesis-level$level phantom --dims 194,175,175 --cache "$THESIS" --level $level \
    --size 16x16 --tsne-iterations 50 --exaggeration-iterations 25
done
# One channel, no mask: mostly background of one value (binary of 7576344).
run mni152-t1-unmasked-level1 "${files[0]}" --downsample 2 --cache "$cache" --level 1 \
  --size 64x64
# An exact frame of the thesis's image size on the real volume.
run mni152-level1-512 "${files[@]}" --downsample 2 --mask auto --cache "$cache" --level 1 \
  --size 512x512
python3 - "$OUT" <<'PY'
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
print("| run | landmarks | samples | agreement | tree frame s | exact frame s | speed-up | distances per search | share of level |")
print("|---|---|---|---|---|---|---|---|---|")
for f in sorted(out.glob("*.json")):
    r = json.loads(f.read_text())
    t, e = r["seconds"]["frame"], r["exact_frame_seconds"]
    s = r["tree_scan"]
    print(f"| {f.stem} | {r['landmarks']} | {r['samples']} | {r['sample_agreement']} | {t:.3f} | "
          f"{e:.3f} | {e / t:.2f}× | {s['distances_per_search']:.0f} | {s['share_of_level']:.3f} |")
PY
