#!/usr/bin/env bash
# HNSW side by side on the same points: hnsw_rs (examples/hnsw_side_by_side.rs, what
# `--nn hnsw` uses) and hnswlib (the C++ library of the thesis's renderer, through its Python
# binding), M 16, ef_construction 200, both indexes built on the same number of threads, 1-NN
# queries at ef 8 / 32 / 128 for renderer-like samples with recall against exact search.
# Usage: compare_hnswlib.sh EXAMPLE_BIN X,Y,Z D QUERIES [THREADS]
# (needs `pip install hnswlib numpy`; PYTHONPATH may point at a --target folder).
set -euo pipefail
bin=$1; IFS=, read -r x y z <<< "$2"; d=$3; queries=$4; threads=${5:-2}
work=$(mktemp -d)
RAYON_NUM_THREADS=$threads "$bin" "$x" "$y" "$z" "$d" "$queries" "$work"
python3 "$(dirname "$0")/compare_hnswlib.py" "$work" "$threads"
rm -rf "$work"
