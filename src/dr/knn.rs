//! The kNN graph of all voxels, with recall measured against exact search on a sample.
//!
//! Backends: brute force for small inputs; deterministic NN-descent ([`super::descent`], the
//! default for large ones); and HNSW through hnsw_rs. For HNSW, hnsw_rs draws node levels from
//! a generator with a fixed seed, so inserting points one by one in index order builds the
//! same graph every time; searching a finished graph is read-only, so the searches run in
//! parallel. `parallel_insert` is faster but makes the graph depend on thread timing. Every
//! result is re-scored with exact squared distances and sorted by (distance, index), which
//! makes the graph canonical.

use super::descent::{self, DescentParams};
use super::progress::Progress;
use hnsw_rs::prelude::{DistL2, Hnsw};
use rayon::prelude::*;

/// How the approximate graph of a large input is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum KnnBackend {
    /// Deterministic NN-descent (the default).
    Descent,
    /// HNSW through hnsw_rs.
    Hnsw,
    /// Brute force whatever the size.
    Exact,
}

/// Parameters of the kNN graph (METHOD.md defaults).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KnnParams {
    /// Backend for inputs larger than `exact_up_to`.
    pub backend: KnnBackend,
    /// NN-descent settings.
    pub descent: DescentParams,
    /// Neighbours per voxel, self excluded (clamped to N − 1).
    pub k: usize,
    /// HNSW links per node (M).
    pub m: usize,
    /// HNSW construction beam width.
    pub ef_construction: usize,
    /// HNSW search beam width (at least k + 1 is used).
    pub ef_search: usize,
    /// Up to this many points the exact graph is computed by brute force.
    pub exact_up_to: usize,
    /// Insert points into HNSW from several threads (faster, not reproducible).
    pub parallel_insert: bool,
    /// Voxels sampled to measure recall against exact search.
    pub recall_sample: usize,
}

impl Default for KnnParams {
    fn default() -> Self {
        Self {
            backend: KnnBackend::Descent,
            descent: DescentParams::default(),
            k: 90,
            m: 16,
            ef_construction: 200,
            ef_search: 200,
            exact_up_to: 5000,
            parallel_insert: false,
            recall_sample: 500,
        }
    }
}

/// k nearest neighbours of every point (self excluded), nearest first.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct KnnGraph {
    /// Points.
    pub n: usize,
    /// Neighbours per point.
    pub k: usize,
    /// n × k neighbour indices.
    pub neighbours: Vec<u32>,
    /// n × k squared Euclidean distances, ascending per row; empty in a [`super::Hierarchy`]
    /// (see [`super::Hierarchy::knn_with_distances`]).
    pub sq_distances: Vec<f32>,
}

impl KnnGraph {
    /// Neighbours of point `i`, nearest first.
    pub fn neighbours_of(&self, i: usize) -> &[u32] {
        &self.neighbours[i * self.k..(i + 1) * self.k]
    }

    /// Neighbours and squared distances of point `i` (a graph that holds its distances).
    pub fn row(&self, i: usize) -> (&[u32], &[f32]) {
        let span = i * self.k..(i + 1) * self.k;
        (&self.neighbours[span.clone()], &self.sq_distances[span])
    }
}

/// How the graph was built and how good it is.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KnnReport {
    /// Neighbours per point actually used.
    pub k: usize,
    /// True when computed by brute force (recall is then 1 by construction).
    pub exact: bool,
    /// Share of the true k nearest neighbours found, over the sampled points.
    pub recall: f64,
    /// Points sampled for the recall.
    pub recall_sample: usize,
}

/// Wall-clock seconds of the kNN stages (not part of the graph's identity).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct KnnSeconds {
    /// Index construction (0 for brute force).
    pub insert: f64,
    /// Queries (or the brute-force search).
    pub search: f64,
    /// Exact search on the recall sample.
    pub recall: f64,
}

use descent::sq_dist;

fn point(data: &[f32], d: usize, i: usize) -> &[f32] {
    &data[i * d..(i + 1) * d]
}

/// The exact k nearest neighbours of point `i`, sorted by (distance, index).
fn exact_row(data: &[f32], d: usize, n: usize, k: usize, i: usize) -> Vec<(f32, u32)> {
    let mut all = Vec::new();
    exact_row_in(data, d, n, k, i, &mut all);
    // The row is kept: give back the n − k entries it no longer needs (at N = 4096 the
    // retained capacity was 134 MB, 40× the graph itself).
    all.shrink_to_fit();
    all
}

/// [`exact_row`] into `all`, whose capacity is reused: the recall check's rows are scratch,
/// and a fresh n-entry buffer per row (47 MB at the thesis size) cost its page faults.
fn exact_row_in(data: &[f32], d: usize, n: usize, k: usize, i: usize, all: &mut Vec<(f32, u32)>) {
    all.clear();
    all_distances(data, d, n, i, all);
    let by = |a: &(f32, u32), b: &(f32, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    if k < all.len() {
        all.select_nth_unstable_by(k, by);
        all.truncate(k);
    }
    all.sort_unstable_by(by);
}

/// (distance, index) from point `i` to every other point, with AVX2 where the CPU has it
/// (the same lane-wise operations: the same bits).
fn all_distances(data: &[f32], d: usize, n: usize, i: usize, all: &mut Vec<(f32, u32)>) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { all_distances_avx2(data, d, n, i, all) };
        }
    }
    all_distances_generic(data, d, n, i, all)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn all_distances_avx2(
    data: &[f32],
    d: usize,
    n: usize,
    i: usize,
    all: &mut Vec<(f32, u32)>,
) {
    all_distances_generic(data, d, n, i, all)
}

#[inline(always)]
fn all_distances_generic(data: &[f32], d: usize, n: usize, i: usize, all: &mut Vec<(f32, u32)>) {
    let x = point(data, d, i);
    all.reserve(n);
    for j in 0..n {
        if j != i {
            all.push((sq_dist(x, point(data, d, j)), j as u32));
        }
    }
}

/// Builds the kNN graph of `n` points of `d` attributes (`data` is n × d, row-major). `grid`
/// is the volume's (X, Y, Z) when the points are its voxels; NN-descent starts from grid
/// neighbours then.
pub fn build(
    data: &[f32],
    d: usize,
    grid: Option<[usize; 3]>,
    params: &KnnParams,
    progress: &dyn Progress,
) -> (KnnGraph, KnnReport, KnnSeconds) {
    let mut seconds = KnnSeconds::default();
    let n = data.len().checked_div(d).unwrap_or(0);
    let k = params.k.min(n.saturating_sub(1));
    if k == 0 {
        let report = KnnReport {
            k,
            exact: true,
            recall: 1.0,
            recall_sample: 0,
        };
        return (
            KnnGraph {
                n,
                k,
                ..Default::default()
            },
            report,
            seconds,
        );
    }
    let exact = n <= params.exact_up_to || params.backend == KnnBackend::Exact;
    let clock = std::time::Instant::now();
    let rows: Vec<Vec<(f32, u32)>> = if exact {
        progress.stage("kNN graph (exact)", n as u64);
        let rows = (0..n)
            .into_par_iter()
            .map(|i| {
                let r = exact_row(data, d, n, k, i);
                progress.advance(1);
                r
            })
            .collect();
        progress.finish();
        seconds.search = clock.elapsed().as_secs_f64();
        rows
    } else if params.backend == KnnBackend::Hnsw {
        hnsw_rows(data, d, n, k, params, progress, &mut seconds)
    } else {
        let (nbr, dist, _rounds) = descent::build(data, d, k, grid, &params.descent, progress);
        seconds.search = clock.elapsed().as_secs_f64();
        let graph = KnnGraph {
            n,
            k,
            neighbours: nbr,
            sq_distances: dist,
        };
        return finish(data, d, graph, params, progress, seconds);
    };
    let mut graph = KnnGraph {
        n,
        k,
        neighbours: Vec::with_capacity(n * k),
        sq_distances: Vec::with_capacity(n * k),
    };
    for row in rows {
        debug_assert_eq!(row.len(), k);
        for (dist, j) in row {
            graph.neighbours.push(j);
            graph.sq_distances.push(dist);
        }
    }
    if exact {
        let report = KnnReport {
            k,
            exact,
            recall: 1.0,
            recall_sample: 0,
        };
        return (graph, report, seconds);
    }
    finish(data, d, graph, params, progress, seconds)
}

/// Measures the recall of an approximate graph and packs the report.
fn finish(
    data: &[f32],
    d: usize,
    graph: KnnGraph,
    params: &KnnParams,
    progress: &dyn Progress,
    mut seconds: KnnSeconds,
) -> (KnnGraph, KnnReport, KnnSeconds) {
    let k = graph.k;
    let clock = std::time::Instant::now();
    let (recall, sample) = measure_recall(data, d, &graph, params.recall_sample, progress);
    seconds.recall = clock.elapsed().as_secs_f64();
    let report = KnnReport {
        k,
        exact: false,
        recall,
        recall_sample: sample,
    };
    (graph, report, seconds)
}

fn hnsw_rows(
    data: &[f32],
    d: usize,
    n: usize,
    k: usize,
    params: &KnnParams,
    progress: &dyn Progress,
    seconds: &mut KnnSeconds,
) -> Vec<Vec<(f32, u32)>> {
    let clock = std::time::Instant::now();
    let layers = 16;
    let index: Hnsw<f32, DistL2> =
        Hnsw::new(params.m, n, layers, params.ef_construction, DistL2 {});
    progress.stage("kNN graph: HNSW insert", n as u64);
    if params.parallel_insert {
        let batch: Vec<(&[f32], usize)> = (0..n).map(|i| (point(data, d, i), i)).collect();
        for chunk in batch.chunks(8192) {
            index.parallel_insert_slice(&chunk.to_vec());
            progress.advance(chunk.len() as u64);
        }
    } else {
        for i in 0..n {
            index.insert_slice((point(data, d, i), i));
            if i % 1024 == 1023 {
                progress.advance(1024);
            }
        }
    }
    progress.finish();
    seconds.insert = clock.elapsed().as_secs_f64();
    let clock = std::time::Instant::now();
    progress.stage("kNN graph: HNSW search", n as u64);
    // One extra result: the query point itself is in the index.
    let want = k + 1;
    let ef = params.ef_search.max(want);
    let rows = (0..n)
        .into_par_iter()
        .map(|i| {
            let x = point(data, d, i);
            let found = index.search(x, want, ef);
            let mut row: Vec<(f32, u32)> = found
                .iter()
                .filter(|nb| nb.d_id != i)
                .map(|nb| (sq_dist(x, point(data, d, nb.d_id)), nb.d_id as u32))
                .collect();
            row.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            row.dedup_by_key(|e| e.1);
            row.truncate(k);
            if row.len() < k {
                // HNSW came back short (tiny or degenerate data): fill in exactly.
                row = exact_row(data, d, n, k, i);
            }
            if i % 1024 == 0 {
                progress.advance(1024);
            }
            row
        })
        .collect();
    progress.finish();
    seconds.search = clock.elapsed().as_secs_f64();
    rows
}

/// Recall of `graph` against brute force on `sample` evenly spaced points, and the points
/// sampled.
pub fn measure_recall(
    data: &[f32],
    d: usize,
    graph: &KnnGraph,
    sample: usize,
    progress: &dyn Progress,
) -> (f64, usize) {
    let n = graph.n;
    let sample = sample.min(n).max(1);
    progress.stage("kNN recall (exact search on a sample)", sample as u64);
    let found: usize = (0..sample)
        .into_par_iter()
        .map_init(Vec::new, |truth, s| {
            // Evenly spaced, offset by half a stride: deterministic and spread over the grid.
            let i = ((s as u128 * 2 + 1) * n as u128 / (2 * sample as u128)) as usize;
            exact_row_in(data, d, n, graph.k, i, truth);
            // Ties at the k-th distance make several answers correct: count by distance.
            let kth = truth.last().map_or(0.0, |t| t.0);
            let (_, dist) = graph.row(i);
            progress.advance(1);
            dist.iter().filter(|&&x| x <= kth).count().min(graph.k)
        })
        .sum();
    progress.finish();
    (found as f64 / (sample * graph.k) as f64, sample)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dr::progress::NoProgress;

    #[test]
    fn exact_distances_are_the_portable_ones_on_this_cpu() {
        let (n, d) = (1500, 13);
        let data: Vec<f32> = (0..n * d)
            .map(|i| ((i * 7919) % 1000) as f32 * 1e-3)
            .collect();
        let (mut fast, mut plain) = (Vec::new(), Vec::new());
        all_distances(&data, d, n, 11, &mut fast);
        all_distances_generic(&data, d, n, 11, &mut plain);
        assert_eq!(fast.len(), n - 1);
        let bits = |v: &[(f32, u32)]| v.iter().map(|e| (e.0.to_bits(), e.1)).collect::<Vec<_>>();
        assert_eq!(bits(&fast), bits(&plain));
        // A reused buffer gives the row a fresh one gives.
        let mut reused = vec![(0.5, 3); 7];
        exact_row_in(&data, d, n, 20, 11, &mut reused);
        assert_eq!(reused, exact_row(&data, d, n, 20, 11));
    }

    /// Builds the graph on a pool of `threads` threads.
    fn build_on(
        threads: usize,
        data: &[f32],
        d: usize,
        grid: Option<[usize; 3]>,
        params: &KnnParams,
    ) -> (KnnGraph, KnnReport, KnnSeconds) {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| build(data, d, grid, params, &NoProgress))
    }

    fn grid_points(n: usize, d: usize) -> Vec<f32> {
        (0..n * d)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0)
            .collect()
    }

    #[test]
    fn exact_graph_is_sorted_and_excludes_self() {
        let data = grid_points(200, 3);
        let (g, r, _) = build(
            &data,
            3,
            None,
            &KnnParams {
                k: 10,
                ..Default::default()
            },
            &NoProgress,
        );
        assert!(r.exact && g.k == 10);
        for i in 0..200 {
            let (nb, dist) = g.row(i);
            assert!(!nb.contains(&(i as u32)));
            assert!(dist.windows(2).all(|w| w[0] <= w[1]));
        }
    }

    #[test]
    fn hnsw_graph_has_high_recall_and_is_reproducible_across_threads() {
        let data = grid_points(3000, 4);
        let params = KnnParams {
            backend: KnnBackend::Hnsw,
            k: 15,
            exact_up_to: 0,
            recall_sample: 200,
            ..Default::default()
        };
        let run = |threads| build_on(threads, &data, 4, None, &params);
        let (g1, r1, _) = run(1);
        let (g2, r2, _) = run(2);
        assert_eq!(g1, g2);
        assert_eq!(r1, r2);
        assert!(!r1.exact && r1.recall > 0.95, "recall {}", r1.recall);
    }

    #[test]
    fn descent_graph_has_high_recall_and_is_reproducible_across_threads() {
        let data = grid_points(4000, 5);
        let params = KnnParams {
            k: 20,
            exact_up_to: 0,
            recall_sample: 300,
            ..Default::default()
        };
        let run = |threads| build_on(threads, &data, 5, Some([20, 20, 10]), &params);
        let (g1, r1, _) = run(1);
        let (g2, r2, _) = run(2);
        assert_eq!(g1, g2);
        assert_eq!(r1, r2);
        assert!(!r1.exact && r1.recall > 0.97, "recall {}", r1.recall);
    }

    #[test]
    fn tree_descent_graph_has_high_recall_is_canonical_and_reproducible_across_threads() {
        let (n, d, k) = (6000, 5, 20);
        // Random points: the periodic test points are mostly duplicates, too easy here.
        let mut rng = crate::dr::walk::WalkRng::new(5, 11, 0, 0, 0);
        let data: Vec<f32> = (0..n * d).map(|_| rng.next_f64() as f32).collect();
        let mut params = KnnParams {
            k,
            exact_up_to: 0,
            recall_sample: 300,
            ..Default::default()
        };
        // Force the tree path (it is automatic only for large inputs) with several leaves.
        params.descent.tree_from = 0;
        params.descent.leaf_size = 256;
        let run =
            |threads, params: &KnnParams| build_on(threads, &data, d, Some([20, 30, 10]), params);
        let (g1, r1, _) = run(1, &params);
        let (g2, r2, _) = run(2, &params);
        assert_eq!(g1, g2);
        assert_eq!(r1, r2);
        assert!(!r1.exact && r1.recall > 0.97, "recall {}", r1.recall);
        for i in 0..n {
            let (nb, dist) = g1.row(i);
            assert!(!nb.contains(&(i as u32)));
            let x = point(&data, d, i);
            for s in 0..k {
                // Distances are those of the original order, rows sorted by (distance, index).
                assert_eq!(dist[s], sq_dist(x, point(&data, d, nb[s] as usize)));
                if s > 0 {
                    assert!((dist[s - 1], nb[s - 1]) < (dist[s], nb[s]));
                }
            }
        }
    }

    #[test]
    fn k_at_least_n_and_tiny_inputs() {
        for n in [1usize, 2, 10] {
            let data = grid_points(n, 2);
            let (g, r, _) = build(&data, 2, None, &KnnParams::default(), &NoProgress);
            assert_eq!(g.k, n - 1);
            assert_eq!(g.neighbours.len(), n * (n - 1));
            assert!(r.exact);
        }
    }

    #[test]
    fn duplicate_points_have_zero_distances() {
        let data = vec![0.5f32; 40 * 3];
        let (g, _, _) = build(
            &data,
            3,
            None,
            &KnnParams {
                k: 5,
                ..Default::default()
            },
            &NoProgress,
        );
        assert!(g.sq_distances.iter().all(|&d| d == 0.0));
    }
}
