#!/usr/bin/env bash
# Hierarchy build on the phantom at the given sizes: per-stage seconds from
# `preprocess --json`, wall time and peak memory from GNU time.
#
#   scripts/bench_hierarchy.sh [DIMS ...]     # default: 64,64,64 194,175,175
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=${CARGO_TARGET_DIR:-target}/release/hsne-volume
sizes=("$@")
[ ${#sizes[@]} -gt 0 ] || sizes=(64,64,64 194,175,175)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "machine: $(nproc) threads, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
for dims in "${sizes[@]}"; do
    /usr/bin/time -v "$bin" preprocess phantom --dims "$dims" --cache "$work/cache" --rebuild --json \
        > "$work/out.json" 2> "$work/time.txt"
    rm -rf "$work/cache"
    python3 - "$dims" "$work/out.json" "$work/time.txt" <<'PY'
import json, re, sys
dims, out, tim = sys.argv[1], json.load(open(sys.argv[2])), open(sys.argv[3]).read()
rss = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", tim).group(1))
wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", tim).group(1)
print(f"\n== phantom {dims}: {out['voxels']} voxels x {out['channels']} channels, "
      f"{out['threads']} threads; wall {wall}, peak RSS {rss / 1048576:.2f} GiB")
l0 = out["levels"][0]
s = l0["seconds"]
print(f"kNN graph {s['knn']:.1f} s (search {s['knn_search']:.1f}, recall check "
      f"{s['knn_recall_check']:.1f}), recall {out['knn']['recall']:.4f}; "
      f"Markov chain {s['markov_chain']:.1f} s")
after = s["markov_chain"]
for l in out["levels"][1:]:
    t = l["seconds"]
    after += t["landmark_walks"] + t["influence_walks"] + t["transition"]
    print(f"level {l['level']}: {l['points']} landmarks ({l['ratio_to_previous']:.3f} of the level "
          f"below), walks {t['landmark_walks']:.1f} s, influence {t['influence_walks']:.1f} s, "
          f"transition {t['transition']:.1f} s, weight sum {l['weight_sum']:.0f}, "
          f"unreached {l['unreached_share']:.4f}, label purity {l['label_purity']:.3f}")
print(f"everything after the kNN graph: {after:.1f} s")
PY
done
