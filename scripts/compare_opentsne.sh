#!/usr/bin/env bash
# Side-by-side t-SNE speed and quality: hsne-volume vs openTSNE on the same P, the same
# initialisation and the same iteration counts. The problems are the flat t-SNE baselines
# (perplexity 30 over the kNN graph) of the phantom at 22³ (10,648 points) and 47³ (103,823).
#
#   scripts/compare_opentsne.sh [DIMS...]      e.g. scripts/compare_opentsne.sh 22 47
#
# Needs python3 with venv; installs openTSNE into a throw-away venv ($VENV, default
# /tmp/opentsne-venv). Prints one JSON line per size with both times, both KL divergences
# (evaluated by the same fine-grid evaluator) and our time / openTSNE's time.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-/tmp/opentsne-venv}
THREADS=${THREADS:-2}
[ -x "$VENV/bin/python" ] || { python3 -m venv "$VENV" && "$VENV/bin/pip" install -q openTSNE numpy scipy; }
cargo build --release --no-default-features -q
BIN=${CARGO_TARGET_DIR:-target}/release/hsne-volume
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
for n in "${@:-22 47}"; do
  dims="$n,$n,$n"
  # Our run: the hierarchy (cached) and the flat embedding, timed by preprocess itself.
  "$BIN" preprocess phantom --dims "$dims" --flat --levels 1 --cache "$WORK/cache" \
      --threads "$THREADS" --json > "$WORK/ours-$n.json"
  "$BIN" export phantom --dims "$dims" --levels 1 --level 0 --cache "$WORK/cache" \
      --affinities "$WORK/p-$n" --embedding "$WORK/ours-$n.npy" 2>/dev/null
  theirs=$("$VENV/bin/python" scripts/opentsne_embed.py "$WORK/p-$n" --ours "$WORK/ours-$n.npy" \
      --threads "$THREADS")
  python3 - "$WORK/ours-$n.json" "$theirs" <<'PY'
import json, sys
ours = json.load(open(sys.argv[1]))["levels"][0]["flat_embedding"]
theirs = json.loads(sys.argv[2])
out = dict(theirs)
out["ours_seconds"] = ours["seconds"]["optimisation"]
out["ours_kl_own"] = ours["kl_divergence"]
out["time_ratio_ours_over_opentsne"] = out["ours_seconds"] / theirs["opentsne_seconds"]
print(json.dumps(out))
PY
done
