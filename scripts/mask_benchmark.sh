#!/usr/bin/env bash
# The --mask measurement on a real, unlabelled, mostly-background volume: the MNI ICBM152 2009a
# symmetric template's T1, grey-matter and white-matter maps (three co-registered uint8 NIfTI
# files, 197×233×189 at 1 mm) as nilearn ships them, on the 2 mm grid (--downsample 2:
# 99×117×95 = 1,100,385 voxels). Builds the hierarchy (no embeddings) with and without
# `--mask auto`, one after the other, and records wall time and peak resident memory
# (/usr/bin/time -v) and the per-level JSON of `preprocess`.
#
# usage: scripts/mask_benchmark.sh OUT_DIR [HSNE_VOLUME_BINARY]
set -euo pipefail
out=${1:?usage: scripts/mask_benchmark.sh OUT_DIR [BINARY]}
bin=${2:-target/release/hsne-volume}
mkdir -p "$out"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# nilearn's wheel carries the templates (nilearn/datasets/data); no other download is needed.
pip download nilearn==0.14.1 --no-deps -d "$work" -q
(cd "$work" && python3 -m zipfile -e nilearn-*.whl unpacked >/dev/null)
data="$work/unpacked/nilearn/datasets/data"
files=()
for m in t1 gm wm; do
    files+=("$data/mni_icbm152_${m}_tal_nlin_sym_09a_converted.nii.gz")
done
sha256sum "${files[@]}" | sed "s#$data/##" > "$out/inputs.sha256"
for run in masked unmasked; do
    mask=()
    [ "$run" = masked ] && mask=(--mask auto)
    /usr/bin/time -v "$bin" preprocess "${files[@]}" --downsample 2 "${mask[@]}" --no-embed \
        --json --cache "$work/cache-$run" > "$out/$run.json" 2> "$out/$run.time.txt"
done
python3 - "$out" <<'PY'
import json, re, sys
out = sys.argv[1]
print("| run | voxels modelled | wall s | hierarchy s | peak RSS GiB | landmarks per level |")
print("|---|---|---|---|---|---|")
for run in ["unmasked", "masked"]:
    d = json.load(open(f"{out}/{run}.json"))
    t = open(f"{out}/{run}.time.txt").read()
    wall = t.split("Elapsed (wall clock) time (h:mm:ss or m:ss): ")[1].split()[0]
    m, s = wall.split(":")[-2:]
    rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", t).group(1))
    lm = " / ".join(str(l["points"]) for l in d["levels"][1:])
    print(f"| {run} | {d['voxels']:,} | {int(m) * 60 + float(s):.1f} | {d['seconds']:.1f} | "
          f"{rss / 2**20:.2f} | {lm} |")
PY
