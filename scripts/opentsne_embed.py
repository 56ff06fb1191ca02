#!/usr/bin/env python3
"""Run openTSNE on exactly the t-SNE problem hsne-volume solved, and compare.

Reads P (CSR: p_indptr.npy, p_indices.npy, p_data.npy) and the initialisation (init.npy)
written by `hsne-volume export --affinities DIR`, runs openTSNE's optimiser with the same
iteration counts, exaggeration, momentum and learning rate, and evaluates the KL divergence of
both embeddings (ours from --ours) with one evaluator: openTSNE's FFT-interpolated KL on a fine
grid (5 nodes per interval, >= 200 intervals), so the two numbers are comparable.

Prints one JSON object. The project itself never depends on Python: this runs in a throw-away
venv (see scripts/compare_opentsne.sh).
"""
import argparse
import json
import time

import numpy as np
import scipy.sparse as sp
import openTSNE
from openTSNE import TSNEEmbedding
from openTSNE.affinity import PrecomputedAffinities
from openTSNE.tsne import kl_divergence_fft


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("dir", help="folder written by `hsne-volume export --affinities`")
    ap.add_argument("--ours", required=True, help="our embedding, L×2 float32 .npy")
    ap.add_argument("--exaggeration-iterations", type=int, default=250)
    ap.add_argument("--iterations", type=int, default=750)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    d = args.dir
    indptr = np.load(f"{d}/p_indptr.npy")
    indices = np.load(f"{d}/p_indices.npy")
    data = np.load(f"{d}/p_data.npy").astype(np.float64)
    init = np.load(f"{d}/init.npy").astype(np.float64)
    n = init.shape[0]
    P = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    lr = max(n / 12.0, 200.0)  # hsne-volume's default, given to both
    method = "fft" if n >= 10000 else "bh"  # openTSNE's own "auto" rule, and ours

    affinities = PrecomputedAffinities(P, normalize=False)
    start = time.perf_counter()
    emb = TSNEEmbedding(
        init.copy(), affinities, negative_gradient_method=method, n_jobs=args.threads,
        random_state=1,
    )
    emb = emb.optimize(n_iter=args.exaggeration_iterations, exaggeration=12, momentum=0.5,
                       learning_rate=lr, max_step_norm=None)
    emb = emb.optimize(n_iter=args.iterations, exaggeration=1, momentum=0.8,
                       learning_rate=lr, max_step_norm=None)
    seconds = time.perf_counter() - start

    fine = dict(n_interpolation_points=5, min_num_intervals=200, ints_in_interval=1)

    def kl(y):
        y = np.ascontiguousarray(y, dtype=np.float64)
        value, _ = kl_divergence_fft(y, P, 1, fine, should_eval_error=True, n_jobs=args.threads)
        return float(value)

    ours = np.load(args.ours).astype(np.float64)
    print(json.dumps({
        "points": n,
        "p_entries": int(P.nnz),
        "repulsion": method,
        "learning_rate": lr,
        "opentsne_version": openTSNE.__version__,
        "opentsne_seconds": seconds,
        "opentsne_kl_own": float(emb.kl_divergence),
        "opentsne_kl": kl(np.asarray(emb)),
        "ours_kl": kl(ours),
    }))


if __name__ == "__main__":
    main()
