#!/usr/bin/env bash
# The thesis-size phantom (194×175×175 × 26) cut into 2 × 2 × 2 bricks, each brick's
# hierarchy built alone (`preprocess --crop --no-embed`, default settings) from the phantom
# written once as NIfTI: per-stage seconds from `preprocess --json`, wall time and peak RSS
# from GNU time. One brick at a time. Each run reads the whole file (618 MB of f32) before it
# crops, so its peak RSS includes that.
#
#   run.sh BIN OUT [BRICK ...]     # bricks 0..7 by default; brick b = (bx, by, bz) bits of b
set -euo pipefail
bin=${1:?usage: run.sh BIN OUT [BRICK ...]}
out=${2:?usage: run.sh BIN OUT [BRICK ...]}
shift 2
bricks=("$@")
[ ${#bricks[@]} -gt 0 ] || bricks=(0 1 2 3 4 5 6 7)
mkdir -p "$out"
data=$(mktemp -d)
trap 'rm -rf "$data"' EXIT
echo "machine: $(nproc) threads, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)" | tee -a "$out/run.log"
/usr/bin/time -v "$bin" phantom --dims 194,175,175 --out "$data" > /dev/null 2> "$out/phantom.time"
echo "phantom written:" | tee -a "$out/run.log"
grep -E "Elapsed|Maximum resident" "$out/phantom.time" | tee -a "$out/run.log"
xs=(0:97 97:194); ys=(0:88 88:175); zs=(0:88 88:175)
for b in "${bricks[@]}"; do
    crop="${xs[$((b & 1))]},${ys[$(((b >> 1) & 1))]},${zs[$(((b >> 2) & 1))]}"
    cache=$(mktemp -d)
    echo "brick $b: --crop $crop (start $(date -u +%T), cpu pressure $(head -1 /proc/pressure/cpu))" | tee -a "$out/run.log"
    /usr/bin/time -v "$bin" preprocess "$data/phantom_attributes.nii.gz" \
        --label-file "$data/phantom_labels.nii.gz" --crop "$crop" --no-embed \
        --cache "$cache" --rebuild --json > "$out/brick$b.json" 2> "$out/brick$b.time"
    rm -rf "$cache"
    grep -E "Elapsed|Maximum resident" "$out/brick$b.time" | tee -a "$out/run.log"
done
