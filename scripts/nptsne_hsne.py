#!/usr/bin/env python3
"""Reference HSNE build with HDILib, through PyPI's ``nptsne`` wheel.

This script is a measuring aid only. The hsne-volume crate never depends on Python:
nothing in the build, the tests or the binary calls this file. It exists so that the
landmark counts and build time of the Rust HSNE can be set beside those of HDILib
(Pezzotti et al.'s C++ implementation) on the same data.

Setup (a throw-away venv; nptsne 2.0.3 installs as a manylinux wheel on CPython 3.11)::

    python3 -m venv /tmp/nptsne-venv
    /tmp/nptsne-venv/bin/pip install nptsne==2.0.3 numpy

Usage::

    /tmp/nptsne-venv/bin/python scripts/nptsne_hsne.py DATA.npy [--levels 4] [--knn 90] \
        [--seed 1] [--json] [--quiet] [--save-landmarks OUT.npz]

DATA.npy is an N x D array (float32; other dtypes are cast). The data are assumed to be
normalised already and are used as is. ``--levels`` is passed on as nptsne's
``num_scales``, which counts scale 0 (the data points themselves): ``--levels 4`` gives
scale 0 with N points and three landmark scales above it. Only ``HSne.create_hsne`` is
timed (time.perf_counter), which covers the kNN, the scale-0 transition matrix and every
landmark scale. OpenMP threads: set OMP_NUM_THREADS in the environment to pin the count.

What nptsne lets you set, and what it does not
----------------------------------------------
nptsne 2.0.3's Python API for HSNE is only ``HSne(verbose=False)`` and
``HSne.create_hsne(X, num_scales[, point_ids])``. Every other HDILib parameter is fixed in
nptsne's C++ ``HSne::set_default_hsne_params()``:

====================================  ==========================  ======================
HDILib parameter                      nptsne 2.0.3 (fixed)        wanted here
====================================  ==========================  ======================
_num_neighbors (k)                    90                          --knn (90)
_mcmcs_num_walks                      15                          15
_mcmcs_walk_length                    15                          15
_mcmcs_landmark_thresh                1.5                         1.5
_monte_carlo_sampling                 true                        true
_num_walks_per_landmark (AoI walks)   100                         100
_seed                                 -1 (clock seed every run)   --seed
_aknn_algorithm                       FLANN kd-trees              HNSW
_aknn_num_trees / _aknn_num_checks    3 / 256                     (HNSW M=16, ef=200)
_aknn_metric                          Euclidean                   Euclidean
_transition_matrix_prune_thresh       0                           -
_out_of_core_computation              true (AoI walks <= 200)     -
====================================  ==========================  ======================

So ``--knn`` and ``--seed`` cannot reach HDILib through nptsne. They are recorded under
"requested", and anything nptsne could not honour is listed under "not_applied" in the
output. nptsne always uses FLANN (randomised kd-trees, 3 trees, 256 checks), not HNSW
or Annoy. HDILib seeds with the system clock when _seed <= 0, and its OpenMP random walks
share one generator, so landmark counts vary a little between runs even on one thread.
HDILib asks the kNN for k+1 neighbours (the point itself comes first) and calibrates the
scale-0 Gaussians with perplexity k/3. A landmark is a point whose count of walk end
points exceeds int(walks * threshold) = int(15 * 1.5) = 22. The values in the table come
from nptsne's src/cpp/HSne.cpp. The installed 2.0.3 wheel agrees with them: its log says
"Computing approximated knn with Flann", reports 15 * N landmark-selection walks and
100 * N area-of-influence walks, and every scale-0 transition-matrix row has 90 entries.

HDILib's C++ logger writes to stdout even with verbose=False. This script sends that log
to stderr (or to /dev/null with --quiet), so that stdout carries only the result.

Output (--json: one JSON line; otherwise the same object, indented)::

    {"tool": "nptsne", "version": "2.0.3", "points": N, "dims": D, "seconds": t,
     "levels": [{"level": 0, "points": N}, {"level": 1, "points": ...}, ...],
     "params": {...exactly what was passed to nptsne...},
     "nptsne_fixed": {...}, "requested": {...}, "not_applied": [...]}
"""

import argparse
import ctypes
import json
import os
import sys
import time
from contextlib import contextmanager

import numpy as np

# Hard-coded in nptsne 2.0.3 (HSne::set_default_hsne_params); not reachable from Python.
NPTSNE_FIXED = {
    "num_neighbors": 90,
    "mcmcs_num_walks": 15,
    "mcmcs_walk_length": 15,
    "mcmcs_landmark_thresh": 1.5,
    "monte_carlo_sampling": True,
    "num_walks_per_landmark": 100,
    "seed": -1,
    "aknn_algorithm": "FLANN",
    "aknn_num_trees": 3,
    "aknn_num_checks": 256,
    "aknn_metric": "Euclidean",
    "transition_matrix_prune_thresh": 0.0,
    "out_of_core_computation": True,
}

# What this reference run is meant to match (the hsne-volume defaults).
WANTED = {
    "mcmcs_num_walks": 15,
    "mcmcs_walk_length": 15,
    "mcmcs_landmark_thresh": 1.5,
    "num_walks_per_landmark": 100,
    "aknn_algorithm": "HNSW",
}


@contextmanager
def redirect_c_stdout(to_fd):
    """Point file descriptor 1 at `to_fd` for the block (catches C++ std::cout)."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(to_fd, 1)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)


def main(argv=None):
    ap = argparse.ArgumentParser(description="HDILib HSNE reference build via nptsne.")
    ap.add_argument("data", help="N x D .npy array (already normalised)")
    ap.add_argument("--levels", type=int, default=4,
                    help="nptsne num_scales, scale 0 (the data) included (default 4)")
    ap.add_argument("--knn", type=int, default=90,
                    help="wanted kNN size; nptsne fixes k=90 and cannot take another value")
    ap.add_argument("--seed", type=int, default=1,
                    help="wanted seed; nptsne fixes seed=-1 (clock) and cannot take it")
    ap.add_argument("--json", action="store_true", help="print one compact JSON line")
    ap.add_argument("--quiet", action="store_true", help="drop HDILib's log, do not send it to stderr")
    ap.add_argument("--save-landmarks", metavar="OUT.npz",
                    help="save each scale's landmark original indices as scale_<s> arrays")
    args = ap.parse_args(argv)
    if args.levels < 1:
        ap.error("--levels must be at least 1")

    import nptsne  # imported late so that --help works without the venv

    data = np.load(args.data)
    if data.ndim != 2:
        sys.exit(f"{args.data}: expected a 2-D N x D array, got shape {data.shape}")
    X = np.ascontiguousarray(data, dtype=np.float32)  # cast only; no normalisation
    n, d = X.shape

    not_applied = []
    if args.knn != NPTSNE_FIXED["num_neighbors"]:
        not_applied.append(f"knn={args.knn}: nptsne always uses k={NPTSNE_FIXED['num_neighbors']}")
    not_applied.append(f"seed={args.seed}: nptsne always uses seed=-1 (system-clock seed per run)")
    not_applied.append("knn library HNSW: nptsne always uses FLANN kd-trees (3 trees, 256 checks)")
    if args.knn != NPTSNE_FIXED["num_neighbors"]:
        print(f"warning: {not_applied[0]}", file=sys.stderr)

    hsne = nptsne.HSne(False)
    sink = os.open(os.devnull, os.O_WRONLY) if args.quiet else 2
    try:
        with redirect_c_stdout(sink):
            t0 = time.perf_counter()
            ok = hsne.create_hsne(X, args.levels)
            seconds = time.perf_counter() - t0
    finally:
        if args.quiet:
            os.close(sink)
    if not ok:
        sys.exit("nptsne HSne.create_hsne returned False (see the log on stderr)")

    levels = []
    landmarks = {}
    for s in range(hsne.num_scales):
        scale = hsne.get_scale(s)
        levels.append({"level": s, "points": int(scale.num_points)})
        if args.save_landmarks:
            landmarks[f"scale_{s}"] = np.asarray(scale.landmark_orig_indexes, dtype=np.uint32)
    if args.save_landmarks:
        np.savez_compressed(args.save_landmarks, **landmarks)

    result = {
        "tool": "nptsne",
        "version": nptsne.__version__,
        "points": int(n),
        "dims": int(d),
        "seconds": seconds,
        "levels": levels,
        "params": {
            "HSne": {"verbose": False},
            "create_hsne": {"X": {"shape": [int(n), int(d)], "dtype": "float32"},
                            "num_scales": args.levels},
        },
        "nptsne_fixed": NPTSNE_FIXED,
        "wanted": dict(WANTED, num_neighbors=args.knn, seed=args.seed),
        "requested": {"levels": args.levels, "knn": args.knn, "seed": args.seed},
        "not_applied": not_applied,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
