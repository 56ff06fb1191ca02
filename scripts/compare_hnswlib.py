#!/usr/bin/env python3
"""hnswlib's side of the HNSW side by side (see scripts/compare_hnswlib.sh): the points,
queries and exact answers that examples/hnsw_side_by_side.rs wrote, an hnswlib index with the
same M and ef_construction built on THREADS threads, and 1-NN queries at ef 8 / 32 / 128, one
query at a time on one thread, with recall against the exact answers. Prints one JSON line."""
import json
import sys
import time

import hnswlib
import numpy as np

folder, threads = sys.argv[1], int(sys.argv[2])
meta = json.load(open(f"{folder}/meta.json"))
n, d, q = meta["points"], meta["dims"], meta["queries"]
points = np.fromfile(f"{folder}/points.f32", dtype="<f4").reshape(n, d)
queries = np.fromfile(f"{folder}/queries.f32", dtype="<f4").reshape(q, d)
exact = np.fromfile(f"{folder}/exact.u32", dtype="<u4")
index = hnswlib.Index(space="l2", dim=d)
index.init_index(max_elements=n, M=16, ef_construction=200, random_seed=100)
start = time.perf_counter()
index.add_items(points, np.arange(n), num_threads=threads)
build_s = time.perf_counter() - start
rows = []
for ef in (8, 32, 128):
    index.set_ef(ef)
    start = time.perf_counter()
    found = np.array([index.knn_query(queries[i : i + 1], k=1, num_threads=1)[0][0, 0]
                      for i in range(q)])
    query_us = (time.perf_counter() - start) * 1e6 / q
    rows.append({"ef": ef, "query_us": round(query_us, 2),
                 "recall_at_1": round(float(np.mean(found == exact)), 4)})
print(json.dumps({"library": f"hnswlib {getattr(hnswlib, '__version__', '0.8.0')} (Python)",
                  "points": n, "dims": d, "queries": q, "m": 16, "ef_construction": 200,
                  "build_threads": threads, "build_s": round(build_s, 2), "search": rows}))
