#!/usr/bin/env bash
# HNSW side by side on the same points: hnsw_rs and USearch (examples/hnsw_side_by_side.rs,
# in process) and hnswlib (the C++ library of the thesis's renderer, through its Python
# binding), M 16, ef_construction 200, both indexes built on the same number of threads, 1-NN
# queries at ef 8 / 32 / 128 for renderer-like samples with recall against exact search.
# Usage: compare_hnswlib.sh EXAMPLE_BIN X,Y,Z D QUERIES [THREADS] [LIBRARIES]
# (LIBRARIES: the Rust libraries to build, `hnsw_rs,usearch` by default)
# (needs `pip install hnswlib numpy`; PYTHONPATH may point at a --target folder).
set -euo pipefail
bin=$1; IFS=, read -r x y z <<< "$2"; d=$3; queries=$4; threads=${5:-2}; libraries=${6:-hnsw_rs,usearch}
work=$(mktemp -d)
RAYON_NUM_THREADS=$threads "$bin" "$x" "$y" "$z" "$d" "$queries" "$work" "$libraries"
python3 "$(dirname "$0")/compare_hnswlib.py" "$work" "$threads"
rm -rf "$work"
