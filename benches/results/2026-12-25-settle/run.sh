#!/usr/bin/env bash
# The tree backend's cell verdicts (render --nn tree, skipping on, the default) against the
# same backend searching every sample (the recorded agreement frame) and brute force (exact):
# time, settled samples, sample agreement and differing pixels. 64³ phantom levels 1-3 at
# 128² (labels TF; random TF at level 1), the thesis-size phantom's level 3 (128² with the
# reference, 512² alone) and level 1 (32² with the reference), the MNI152 2009a template
# (T1, GM, WM; --downsample 2 --mask auto) at level 1, 512², with the embedding TF and with
# half.json (one widget over half the embedding). 2 threads.
# Usage: run.sh BIN MNI_DIR THESIS_CACHE [OUT]   (MNI_DIR holds nilearn 0.14.1's three
# *_09a_converted NIfTI files; THESIS_CACHE a cache with the thesis size's hierarchy and maps,
# or an empty folder to build them, about 25 minutes more; OUT defaults to this folder).
set -euo pipefail
BIN=${1:?usage: run.sh BIN MNI_DIR THESIS_CACHE [OUT]}
MNI=${2:?usage: run.sh BIN MNI_DIR THESIS_CACHE [OUT]}
THESIS=${3:?usage: run.sh BIN MNI_DIR THESIS_CACHE [OUT]}
HERE=$(cd "$(dirname "$0")" && pwd)
OUT=${4:-$HERE}
cache=${CACHE:-$(mktemp -d)}
frame=$(mktemp -d)
trap 'rm -rf "$frame"' EXIT
run() { # name, render arguments...
  local name=$1; shift
  /usr/bin/time -v "$BIN" render "$@" --mode full --nn tree --json --out "$frame/$name.png" \
    > "$OUT/$name.json" 2> "$OUT/$name.log"
}
for level in 3 2 1; do
  run p64-level$level-labels phantom --dims 64,64,64 --cache "$cache" --level $level \
    --size 128x128 --tf labels --reference
done
run p64-level1-random phantom --dims 64,64,64 --cache "$cache" --level 1 --size 128x128 \
  --tf random --reference
# The labels TF does not read the embedding: a short t-SNE is cached, as in 2026-12-25-tree.
short=(--tsne-iterations 50 --exaggeration-iterations 25)
run thesis-level3-labels-128 phantom --dims 194,175,175 --cache "$THESIS" --level 3 \
  --size 128x128 --tf labels --reference "${short[@]}"
run thesis-level3-labels-512 phantom --dims 194,175,175 --cache "$THESIS" --level 3 \
  --size 512x512 --tf labels "${short[@]}"
run thesis-level1-labels-32 phantom --dims 194,175,175 --cache "$THESIS" --level 1 \
  --size 32x32 --tf labels --reference "${short[@]}"
files=("$MNI"/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz
       "$MNI"/mni_icbm152_gm_tal_nlin_sym_09a_converted.nii.gz
       "$MNI"/mni_icbm152_wm_tal_nlin_sym_09a_converted.nii.gz)
sha256sum "${files[@]}" | sed "s|$MNI/||" > "$OUT/mni152-inputs.sha256"
for tf in embedding half; do
  spec=$tf; [ "$tf" = half ] && spec=$HERE/half.json
  run mni152-level1-$tf-512 "${files[@]}" --downsample 2 --mask auto --cache "$cache" \
    --level 1 --size 512x512 --tf "$spec" --reference
done
python3 "$HERE/table.py" "$OUT"
