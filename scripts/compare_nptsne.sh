#!/usr/bin/env bash
# Side by side, in one run, on the same normalised data and parameters: our HSNE hierarchy
# (hsne-volume preprocess) against HDILib's through PyPI's nptsne (scripts/nptsne_hsne.py).
#
#   python3 -m venv /tmp/nptsne-venv && /tmp/nptsne-venv/bin/pip install nptsne==2.0.3 numpy
#   scripts/compare_nptsne.sh [DIMS] [CHANNELS]        # default 64,64,64 and 26
#
# Both get the phantom after min-max normalisation (exported with `hsne-volume export`), k = 90,
# 15 walks of 15 steps, threshold 1.5, 100 influence walks, 4 scales, and the same threads.
# nptsne cannot be seeded and uses FLANN for its kNN graph (see nptsne_hsne.py). The project
# itself never depends on Python.
set -euo pipefail
cd "$(dirname "$0")/.."
dims=${1:-64,64,64}
channels=${2:-26}
py=${NPTSNE_PYTHON:-/tmp/nptsne-venv/bin/python}
threads=$(nproc)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cargo build --release --quiet
bin=${CARGO_TARGET_DIR:-target}/release/hsne-volume
"$bin" export phantom --dims "$dims" --channels "$channels" --npy "$work/data.npy"
echo "== nptsne (HDILib), $threads threads" >&2
OMP_NUM_THREADS=$threads "$py" scripts/nptsne_hsne.py "$work/data.npy" --levels 4 --json --quiet > "$work/nptsne.json"
echo "== hsne-volume, $threads threads" >&2
"$bin" preprocess phantom --dims "$dims" --channels "$channels" --levels 3 --threads "$threads" \
    --cache "$work/cache" --rebuild --json > "$work/ours.json"
python3 - "$work/nptsne.json" "$work/ours.json" <<'PY'
import json, sys
ref = json.load(open(sys.argv[1]))
ours = json.load(open(sys.argv[2]))
print(f"data: {ours['voxels']} voxels x {ours['channels']} channels, {ours['threads']} threads")
print(f"{'level':>5} {'nptsne':>9} {'ours':>9} {'ours/nptsne':>12}")
for r, o in zip(ref["levels"], ours["levels"]):
    print(f"{o['level']:>5} {r['points']:>9} {o['points']:>9} {o['points'] / r['points']:>12.3f}")
print(f"build seconds: nptsne {ref['seconds']:.1f}, ours {ours['seconds']:.1f}, "
      f"ours/nptsne {ours['seconds'] / ref['seconds']:.3f}")
print(f"our kNN recall {ours['knn']['recall']:.4f} (sample {ours['knn']['recall_sample']})")
PY
