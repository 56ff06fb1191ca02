//! Deterministic nearest-neighbour descent: an approximate kNN graph that is bit-identical on
//! any number of threads and much faster than HNSW at k = 90 on few cores.
//!
//! It is NN-descent (Dong et al. 2011). Its rounds are a local join by default
//! ([`super::join`]: each point measures the pairs of its near neighbours in cache). The
//! earlier "pull" form stays for `--descent-pull` and the maps' landmark graphs: in every
//! round each point looks at the neighbours of its neighbours (and of its reverse neighbours)
//! in the previous round's graph and keeps the k nearest it has seen. Either way every
//! candidate list is sorted by (distance, index), so the result depends only on the data and
//! the seed. Volumes are spatially coherent, so the start
//! graph takes each voxel's grid neighbours as candidates along with random ones.
//!
//! Large inputs (at least [`DescentParams::tree_from`] points) first go through
//! random-projection trees ([`super::rptree`]): the data is permuted into the first tree's
//! leaf order, the start graph is the exact kNN within the leaves of every tree (plus the grid
//! neighbours), and the rounds run on the permuted copy, where neighbours of neighbours mostly
//! lie close in memory. Without this a round over millions of points waits on DRAM for every
//! candidate. The rows are mapped back to the original indices at the end and re-sorted by
//! (distance, index), so the result is canonical.

pub use super::distance::sq_dist;
use super::progress::Progress;
use super::rptree::{self, Leaves};
use super::walk::WalkRng;
use crate::volume::prefetch::prefetch;
use rayon::prelude::*;

/// Parameters of the descent.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DescentParams {
    /// Maximum rounds.
    pub max_rounds: usize,
    /// Stop when fewer than this share of the n·k entries changed in a round.
    pub min_change: f64,
    /// Pull rounds: how many of a neighbour's own neighbours are looked at (nearest first).
    pub sample: usize,
    /// How many of a point's own neighbours (nearest first) join (local join) or are
    /// expanded (pull) per round.
    pub expand: usize,
    /// Reverse neighbours kept per point.
    pub reverse: usize,
    /// Seed of the random start candidates (and of the trees' directions).
    pub seed: u64,
    /// Random-projection trees for the start graph of large inputs (0: never use trees).
    #[serde(default = "default_trees")]
    pub trees: usize,
    /// Most points per tree leaf (at least 2·(k + 1) is used, so leaves hold k + 1).
    #[serde(default = "default_leaf_size")]
    pub leaf_size: usize,
    /// Inputs with at least this many points use the trees; smaller ones keep the grid and
    /// random start in the original order, where everything already sits in cache.
    #[serde(default = "default_tree_from")]
    pub tree_from: usize,
    /// Rounds by local join ([`super::join`]): each point measures the pairs of its `expand`
    /// nearest and `reverse` reverse neighbours in cache, instead of fetching its neighbours'
    /// `sample` neighbours one random row each.
    #[serde(default)]
    pub local_join: bool,
}

fn default_trees() -> usize {
    // Measured on the 96³ × 26 phantom (k = 90, 2 cores): 4 trees 132 s at recall 0.968,
    // 2 trees 142 s at 0.959; the better start saves more descent than the leaves cost.
    4
}

fn default_leaf_size() -> usize {
    1024
}

fn default_tree_from() -> usize {
    200_000
}

impl Default for DescentParams {
    /// Local-join rounds over the 40 nearest and 40 reverse neighbours. Measured on the 96³
    /// phantom (k = 90, 2 cores): recall 0.979 against the pull rounds' 0.967, in about half
    /// their time (`benches/results/2026-12-25-local-join/`).
    fn default() -> Self {
        Self {
            expand: 40,
            reverse: 40,
            local_join: true,
            ..Self::pull()
        }
    }
}

impl DescentParams {
    /// The pull rounds: each point measures the 90 nearest neighbours of its 15 nearest and 15
    /// reverse neighbours. Measured on the phantom (32³ and 48³, k = 90): expanding the 15
    /// nearest neighbours fully reaches the recall of expanding all 90 by 40 in two thirds of
    /// the time.
    pub fn pull() -> Self {
        Self {
            max_rounds: 12,
            min_change: 0.001,
            sample: 90,
            expand: 15,
            reverse: 15,
            seed: 1,
            trees: default_trees(),
            leaf_size: default_leaf_size(),
            tree_from: default_tree_from(),
            local_join: false,
        }
    }
}

fn cmp(a: &(f32, u32), b: &(f32, u32)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// Builds the graph: `n × k` (squared distance, index) rows, nearest first, self excluded.
/// `grid` (X, Y, Z with N = X·Y·Z) adds each voxel's grid neighbours to the start candidates.
/// Returns the neighbours, the squared distances and the rounds run.
pub fn build(
    data: &[f32],
    d: usize,
    k: usize,
    grid: Option<[usize; 3]>,
    params: &DescentParams,
    progress: &dyn Progress,
) -> (Vec<u32>, Vec<f32>, usize) {
    build_seeded(data, d, k, grid, None, params, progress)
}

/// A start graph known beforehand: n rows of k (neighbour, squared distance) entries in the
/// input's own indices, sorted by (distance, index), such as the union of graphs built brick
/// by brick (`examples/brick_merge_probe`).
#[derive(Debug, Clone, Copy)]
pub struct Seeds<'a> {
    /// n × k neighbour indices.
    pub neighbours: &'a [u32],
    /// n × k squared distances, as [`sq_dist`] gives them.
    pub sq_distances: &'a [f32],
}

/// [`build`] with `seeds` merged into the start graph (each row keeps its k nearest distinct
/// entries of both); the same as [`build`] when `seeds` is `None`. Seeds whose shape is not
/// n × k are ignored.
pub fn build_seeded(
    data: &[f32],
    d: usize,
    k: usize,
    grid: Option<[usize; 3]>,
    seeds: Option<Seeds<'_>>,
    params: &DescentParams,
    progress: &dyn Progress,
) -> (Vec<u32>, Vec<f32>, usize) {
    let n = data.len() / d;
    let grid = grid.filter(|g| g[0] * g[1] * g[2] == n);
    let seeds = seeds.filter(|s| s.neighbours.len() == n * k && s.sq_distances.len() == n * k);
    let leaf_size = params.leaf_size.max(2 * (k + 1));
    if params.trees == 0 || n < params.tree_from || n < 2 * leaf_size {
        let (mut nbr, mut dist) = grid_start(data, d, k, grid, params, progress);
        if let Some(s) = seeds {
            merge_rows(k, &mut nbr, &mut dist, |p, cand| {
                let r = p * k..(p + 1) * k;
                cand.extend(
                    s.sq_distances[r.clone()]
                        .iter()
                        .copied()
                        .zip(s.neighbours[r].iter().copied()),
                );
            });
        }
        return any_rounds(data, d, k, nbr, dist, None, params, progress);
    }
    tree_build(data, d, k, (grid, seeds), leaf_size, params, progress)
}

/// The start graph of small inputs: grid neighbours and random points.
fn grid_start(
    data: &[f32],
    d: usize,
    k: usize,
    grid: Option<[usize; 3]>,
    params: &DescentParams,
    progress: &dyn Progress,
) -> (Vec<u32>, Vec<f32>) {
    let n = data.len() / d;
    let point = |i: usize| &data[i * d..(i + 1) * d];
    progress.stage("kNN graph: start candidates", n as u64);
    let mut nbr = vec![0u32; n * k];
    let mut dist = vec![0f32; n * k];
    nbr.par_chunks_mut(k)
        .zip(dist.par_chunks_mut(k))
        .enumerate()
        .for_each(|(p, (nb, ds))| {
            let mut cand: Vec<u32> = Vec::with_capacity(2 * k + 125);
            if let Some([gx, gy, gz]) = grid {
                let (x, y, z) = (p % gx, (p / gx) % gy, p / (gx * gy));
                for dz in -2i64..=2 {
                    for dy in -2i64..=2 {
                        for dx in -2i64..=2 {
                            let (qx, qy, qz) = (x as i64 + dx, y as i64 + dy, z as i64 + dz);
                            if qx < 0 || qy < 0 || qz < 0 {
                                continue;
                            }
                            let (qx, qy, qz) = (qx as usize, qy as usize, qz as usize);
                            if qx < gx && qy < gy && qz < gz {
                                cand.push((qx + gx * (qy + gy * qz)) as u32);
                            }
                        }
                    }
                }
            }
            let mut rng = WalkRng::new(params.seed, 2, 0, p as u64, 0);
            let want = cand.len() + k + 1;
            let mut tries = 0;
            while cand.len() < want && tries < 4 * want {
                cand.push((rng.next_u64() % n as u64) as u32);
                tries += 1;
            }
            cand.sort_unstable();
            cand.dedup();
            let mut scored: Vec<(f32, u32)> = cand
                .iter()
                .filter(|&&q| q as usize != p)
                .map(|&q| (sq_dist(point(p), point(q as usize)), q))
                .collect();
            if scored.len() < k {
                // Tiny inputs: take everyone.
                scored = (0..n as u32)
                    .filter(|&q| q as usize != p)
                    .map(|q| (sq_dist(point(p), point(q as usize)), q))
                    .collect();
            }
            scored.sort_unstable_by(cmp);
            for (j, e) in scored.iter().take(k).enumerate() {
                nb[j] = e.1;
                ds[j] = e.0;
            }
            if p % 4096 == 0 {
                progress.advance(4096);
            }
        });
    progress.finish();

    (nbr, dist)
}

/// The tree path: order, start from the leaves (and grid), descend, map back.
fn tree_build(
    data: &[f32],
    d: usize,
    k: usize,
    (grid, seeds): (Option<[usize; 3]>, Option<Seeds<'_>>),
    leaf_size: usize,
    params: &DescentParams,
    progress: &dyn Progress,
) -> (Vec<u32>, Vec<f32>, usize) {
    let n = data.len() / d;
    progress.stage("kNN graph: tree order", 1);
    let first = rptree::leaves(data, d, leaf_size, params.seed, 0);
    // perm[new] = old; inv[old] = new.
    let perm = first.order;
    let mut inv = vec![0u32; n];
    for (new, &old) in perm.iter().enumerate() {
        inv[old as usize] = new as u32;
    }
    let mut pdata = vec![0f32; n * d];
    pdata
        .par_chunks_mut(d)
        .zip(perm.par_iter())
        .for_each(|(dst, &o)| dst.copy_from_slice(&data[o as usize * d..(o as usize + 1) * d]));
    progress.finish();

    // The first tree's leaves are contiguous in the permuted order.
    progress.stage("kNN graph: exact kNN in tree leaves", params.trees as u64);
    let bounds = first.bounds;
    let own = Leaves {
        order: (0..n as u32).collect(),
        bounds: bounds.clone(),
    };
    let mut nbr = vec![0u32; n * k];
    let mut dist = vec![0f32; n * k];
    rptree::leaf_knn(&pdata, d, k, &own, &mut nbr, &mut dist);
    drop(own);
    progress.advance(1);
    for tree in 1..params.trees {
        let leaves = rptree::leaves(&pdata, d, leaf_size, params.seed, tree as u64);
        rptree::merge_leaf_knn(&pdata, d, k, &leaves, &mut nbr, &mut dist);
        progress.advance(1);
    }
    progress.finish();

    if let Some(s) = seeds {
        progress.stage("kNN graph: seeds", 1);
        merge_rows(k, &mut nbr, &mut dist, |p, cand| {
            let o = perm[p] as usize;
            let r = o * k..(o + 1) * k;
            cand.extend(
                s.sq_distances[r.clone()]
                    .iter()
                    .zip(&s.neighbours[r])
                    .map(|(&dd, &q)| (dd, inv[q as usize])),
            );
            cand.sort_unstable_by(cmp);
        });
        progress.finish();
    }
    if let Some([gx, gy, gz]) = grid {
        progress.stage("kNN graph: grid neighbours", 1);
        let point = |i: usize| &pdata[i * d..(i + 1) * d];
        merge_rows(k, &mut nbr, &mut dist, |p, cand| {
            let o = perm[p] as usize;
            let (x, y, z) = (o % gx, (o / gx) % gy, o / (gx * gy));
            for qz in z.saturating_sub(2)..(z + 3).min(gz) {
                for qy in y.saturating_sub(2)..(y + 3).min(gy) {
                    for qx in x.saturating_sub(2)..(x + 3).min(gx) {
                        let q = inv[qx + gx * (qy + gy * qz)] as usize;
                        if q != p {
                            prefetch(&pdata, q * d, d);
                            cand.push((0.0, q as u32));
                        }
                    }
                }
            }
            // Grid neighbours lie anywhere in the tree order: all are asked for above, then
            // measured, so their loads overlap.
            for e in cand.iter_mut() {
                e.0 = sq_dist(point(p), point(e.1 as usize));
            }
            cand.sort_unstable_by(cmp);
        });
        progress.finish();
    }
    drop(inv);

    let (pnbr, pdist, rounds) =
        any_rounds(&pdata, d, k, nbr, dist, Some(&bounds), params, progress);
    drop(pdata);
    // Back to the original indices: row o is the permuted row inv(o), relabelled; ties in
    // distance are re-sorted by the original index.
    progress.stage("kNN graph: original order", 1);
    let mut inv = vec![0u32; n];
    for (new, &old) in perm.iter().enumerate() {
        inv[old as usize] = new as u32;
    }
    let (mut out_nbr, mut out_dist) = (pnbr, pdist);
    permute_rows(k, &inv, &mut out_nbr, &mut out_dist);
    out_nbr
        .par_chunks_mut(k)
        .zip(out_dist.par_chunks_mut(k))
        .for_each_init(Vec::new, |row: &mut Vec<(f32, u32)>, (nb, ds)| {
            row.clear();
            row.extend(
                ds.iter()
                    .zip(nb.iter())
                    .map(|(&dd, &q)| (dd, perm[q as usize])),
            );
            row.sort_unstable_by(cmp);
            for (s, e) in row.iter().enumerate() {
                (ds[s], nb[s]) = *e;
            }
        });
    progress.finish();
    (out_nbr, out_dist, rounds)
}

/// Moves row `from[o]` of the n × k graph to row `o`, in place: a permutation is a set of
/// cycles, and each is followed once with one row held aside, so no second graph is needed
/// (4.3 GB at the thesis size).
fn permute_rows(k: usize, from: &[u32], nbr: &mut [u32], dist: &mut [f32]) {
    let n = from.len();
    let mut done = vec![false; n];
    let (mut held_nbr, mut held_dist) = (vec![0u32; k], vec![0f32; k]);
    for start in 0..n {
        if done[start] || from[start] as usize == start {
            continue;
        }
        held_nbr.copy_from_slice(&nbr[start * k..(start + 1) * k]);
        held_dist.copy_from_slice(&dist[start * k..(start + 1) * k]);
        let mut at = start;
        loop {
            done[at] = true;
            let src = from[at] as usize;
            if src == start {
                nbr[at * k..(at + 1) * k].copy_from_slice(&held_nbr);
                dist[at * k..(at + 1) * k].copy_from_slice(&held_dist);
                break;
            }
            nbr.copy_within(src * k..(src + 1) * k, at * k);
            dist.copy_within(src * k..(src + 1) * k, at * k);
            at = src;
        }
    }
}

/// The points one descent step has already seen: one bit per point, cleared by undoing its
/// own insertions. At the thesis size the bits of 5.9 M points are 742 KB, within a core's
/// L2; candidates in tree order are mostly near one another, so their words are too. (It
/// replaced an open-addressing hash set whose probes were 15 % of a 64³ build.) Membership is
/// all it answers, so results do not depend on it.
struct SeenSet {
    words: Vec<u64>,
    used: Vec<u32>,
}

impl SeenSet {
    fn new(n: usize) -> Self {
        Self {
            words: vec![0; n.div_ceil(64)],
            used: Vec::new(),
        }
    }

    fn clear(&mut self) {
        for &w in &self.used {
            self.words[w as usize] = 0;
        }
        self.used.clear();
    }

    /// Inserts `x`; false when it was already there.
    #[inline]
    fn insert(&mut self, x: u32) -> bool {
        let (w, bit) = ((x >> 6) as usize, 1u64 << (x & 63));
        let word = &mut self.words[w];
        if *word & bit != 0 {
            return false;
        }
        if *word == 0 {
            self.used.push(w as u32);
        }
        *word |= bit;
        true
    }
}

/// (squared distance, index) entries of one row.
type Entries = Vec<(f32, u32)>;

/// Merges into every sorted row the candidates `fill(p, cand)` pushes, sorted by
/// (distance, index); rows keep their k nearest distinct entries.
fn merge_rows(
    k: usize,
    nbr: &mut [u32],
    dist: &mut [f32],
    fill: impl Fn(usize, &mut Vec<(f32, u32)>) + Sync,
) {
    nbr.par_chunks_mut(k)
        .zip(dist.par_chunks_mut(k))
        .enumerate()
        .for_each_init(
            || (Vec::new(), Vec::new(), Vec::new()),
            |(row, cand, out): &mut (Entries, Entries, Entries), (p, (nb, ds))| {
                row.clear();
                row.extend(ds.iter().copied().zip(nb.iter().copied()));
                cand.clear();
                fill(p, cand);
                rptree::merge_row(row, cand, k, out);
                for (s, e) in out.iter().enumerate() {
                    (ds[s], nb[s]) = *e;
                }
            },
        );
}

/// The rounds `params` choose: local join or pull.
#[allow(clippy::too_many_arguments)]
fn any_rounds(
    data: &[f32],
    d: usize,
    k: usize,
    nbr: Vec<u32>,
    dist: Vec<f32>,
    leaves: Option<&[usize]>,
    params: &DescentParams,
    progress: &dyn Progress,
) -> (Vec<u32>, Vec<f32>, usize) {
    // The local join flags fresh entries in their indices' high bit.
    if params.local_join && data.len() / d.max(1) < 1 << 31 {
        let schedule = (
            params.expand,
            params.reverse,
            params.max_rounds,
            params.min_change,
        );
        return super::join::rounds(data, d, k, nbr, dist, leaves, schedule, progress);
    }
    rounds(data, d, k, nbr, dist, leaves, params, progress)
}

/// Descent rounds from a start graph (rows sorted by (distance, index)). `leaves`: the
/// boundaries of contiguous index ranges within which every start row already held its exact
/// k nearest (the first tree's leaves in permuted order).
#[allow(clippy::too_many_arguments)]
fn rounds(
    data: &[f32],
    d: usize,
    k: usize,
    mut nbr: Vec<u32>,
    mut dist: Vec<f32>,
    leaves: Option<&[usize]>,
    params: &DescentParams,
    progress: &dyn Progress,
) -> (Vec<u32>, Vec<f32>, usize) {
    let n = data.len() / d;
    let mut fresh = vec![true; n * k];
    let mut rounds = 0;
    for round in 0..params.max_rounds {
        rounds = round + 1;
        progress.stage(&format!("kNN graph: descent round {}", round + 1), n as u64);
        // Reverse neighbours, first `reverse` by point order: deterministic.
        let mut rev_count = vec![0u32; n];
        let mut rev = vec![u32::MAX; n * params.reverse];
        for p in 0..n {
            for &q in &nbr[p * k..(p + 1) * k] {
                let c = &mut rev_count[q as usize];
                if (*c as usize) < params.reverse {
                    rev[q as usize * params.reverse + *c as usize] = p as u32;
                    *c += 1;
                }
            }
        }
        let sample = params.sample.min(k);
        let (nbr_ref, dist_ref, fresh_ref) = (&nbr, &dist, &fresh);
        // A round reads the graph as it was and gives each row the candidates that enter it
        // (a prefix of its sorted better candidates); they are merged in once the round is
        // over. Only those entries are held, not a second graph (4.8 GB at the thesis size,
        // where a round changes a fraction of the entries).
        let entering: Vec<Entering> = (0..n.div_ceil(ROUND_CHUNK))
            .into_par_iter()
            .map_init(
                || (SeenSet::new(n), Vec::new(), Vec::new()),
                |(seen, cand, scored), chunk| {
                    let rows = chunk * ROUND_CHUNK..((chunk + 1) * ROUND_CHUNK).min(n);
                    let mut out = Entering {
                        ends: Vec::with_capacity(rows.len()),
                        entries: Vec::new(),
                    };
                    let end = rows.end;
                    // The rows that the next point expands lie anywhere in the graph: ask for
                    // them while this point's candidates are measured.
                    let ask = |p: usize| {
                        if p >= end {
                            return;
                        }
                        let expanded = nbr_ref[p * k..p * k + params.expand.min(k)].iter();
                        let reverse = rev[p * params.reverse..(p + 1) * params.reverse].iter();
                        for &q in expanded.chain(reverse.take_while(|&&q| q != u32::MAX)) {
                            prefetch(nbr_ref, q as usize * k, sample);
                            prefetch(fresh_ref, q as usize * k, sample);
                        }
                    };
                    if let Some(first) = rows.clone().next() {
                        ask(first);
                    }
                    for p in rows {
                        ask(p + 1);
                        let own = &nbr_ref[p * k..(p + 1) * k];
                        let own_dist = &dist_ref[p * k..(p + 1) * k];
                        seen.clear();
                        seen.insert(p as u32);
                        for &q in own {
                            seen.insert(q);
                        }
                        cand.clear();
                        // A point of p's own leaf that is not in p's row never can be: the
                        // row started as the exact k nearest of the leaf and only got better.
                        // Skipping those (the bulk of the candidates in leaf order) saves
                        // their distances and changes no result.
                        let (lo, hi) = leaves.map_or((0, 0), |b| {
                            let l = b.partition_point(|&x| x <= p) - 1;
                            (b[l] as u32, b[l + 1] as u32)
                        });
                        let mut take = |q: usize, only_fresh: bool, cand: &mut Vec<u32>| {
                            let row = &nbr_ref[q * k..q * k + sample];
                            let fr = &fresh_ref[q * k..q * k + sample];
                            for (&c, &f) in row.iter().zip(fr) {
                                if (!only_fresh || f) && !(lo..hi).contains(&c) && seen.insert(c) {
                                    cand.push(c);
                                }
                            }
                        };
                        for j in 0..params.expand.min(k) {
                            take(own[j] as usize, !fresh_ref[p * k + j], cand);
                        }
                        for &q in &rev[p * params.reverse..(p + 1) * params.reverse] {
                            if q == u32::MAX {
                                break;
                            }
                            take(q as usize, true, cand);
                        }
                        // Only candidates that beat the current k-th neighbour can enter.
                        let worst = (own_dist[k - 1], own[k - 1]);
                        scored.clear();
                        score_candidates(data, d, p, cand, worst, scored);
                        scored.sort_unstable_by(cmp);
                        let entered = merged_row(own, own_dist, scored, k, |_, _, _| {});
                        out.entries.extend(scored[..entered].iter().map(|e| e.1));
                        out.ends.push(out.entries.len() as u32);
                        if p % 4096 == 0 {
                            progress.advance(4096);
                        }
                    }
                    // Held until the round ends: not twice what entered.
                    out.entries.shrink_to_fit();
                    out
                },
            )
            .collect();
        let changed: usize = entering.iter().map(|e| e.entries.len()).sum();
        drop(rev);
        merge_entering((data, d), k, &mut nbr, &mut dist, &mut fresh, &entering);
        progress.finish();
        progress.message(&format!(
            "kNN graph: descent round {}: {changed} of {} entries changed",
            round + 1,
            n * k
        ));
        if (changed as f64) < params.min_change * (n * k) as f64 {
            break;
        }
    }
    (nbr, dist, rounds)
}

/// Appends to `scored` the candidates of point `p` nearer than `worst` (its row's k-th),
/// with AVX2 where the CPU has it (the same lane-wise operations: the same bits).
fn score_candidates(
    data: &[f32],
    d: usize,
    p: usize,
    cand: &[u32],
    worst: (f32, u32),
    scored: &mut Vec<(f32, u32)>,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { score_candidates_avx2(data, d, p, cand, worst, scored) };
        }
    }
    score_candidates_generic(data, d, p, cand, worst, scored)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn score_candidates_avx2(
    data: &[f32],
    d: usize,
    p: usize,
    cand: &[u32],
    worst: (f32, u32),
    scored: &mut Vec<(f32, u32)>,
) {
    score_candidates_generic(data, d, p, cand, worst, scored)
}

#[inline(always)]
fn score_candidates_generic(
    data: &[f32],
    d: usize,
    p: usize,
    cand: &[u32],
    worst: (f32, u32),
    scored: &mut Vec<(f32, u32)>,
) {
    let point = |i: usize| &data[i * d..(i + 1) * d];
    // Candidates lie anywhere in memory: ask for rows a few ahead so their loads overlap
    // with the distances being computed.
    const AHEAD: usize = 8;
    for &c in cand.iter().take(AHEAD) {
        prefetch(data, c as usize * d, d);
    }
    for (i, &c) in cand.iter().enumerate() {
        if let Some(&next) = cand.get(i + AHEAD) {
            prefetch(data, next as usize * d, d);
        }
        let e = (sq_dist(point(p), point(c as usize)), c);
        if cmp(&e, &worst).is_lt() {
            scored.push(e);
        }
    }
}

/// Merges what entered each row in a round into the graph; what a row kept is no longer
/// fresh, what entered it is.
fn merge_entering(
    (data, d): (&[f32], usize),
    k: usize,
    nbr: &mut [u32],
    dist: &mut [f32],
    fresh: &mut [bool],
    entering: &[Entering],
) {
    nbr.par_chunks_mut(ROUND_CHUNK * k)
        .zip(dist.par_chunks_mut(ROUND_CHUNK * k))
        .zip(fresh.par_chunks_mut(ROUND_CHUNK * k))
        .zip(entering.par_iter())
        .enumerate()
        .for_each_init(
            || (Vec::with_capacity(k), Vec::with_capacity(k), Vec::new()),
            |(own, own_dist, new), (chunk, (((nb, ds), fr), e))| {
                let mut from = 0;
                for (r, &end) in e.ends.iter().enumerate() {
                    let entered = &e.entries[from..end as usize];
                    from = end as usize;
                    let span = r * k..(r + 1) * k;
                    // What a row keeps is no longer fresh; what entered it is.
                    fr[span.clone()].fill(false);
                    if entered.is_empty() {
                        continue;
                    }
                    // The distances again, the same bits as when they were scored, so still
                    // in (distance, index) order.
                    let p = chunk * ROUND_CHUNK + r;
                    let x = &data[p * d..(p + 1) * d];
                    new.clear();
                    new.extend(
                        entered
                            .iter()
                            .map(|&c| (sq_dist(x, &data[c as usize * d..(c as usize + 1) * d]), c)),
                    );
                    own.clear();
                    own.extend_from_slice(&nb[span.clone()]);
                    own_dist.clear();
                    own_dist.extend_from_slice(&ds[span.clone()]);
                    let (nb, ds, fr) =
                        (&mut nb[span.clone()], &mut ds[span.clone()], &mut fr[span]);
                    merged_row(own, own_dist, new, k, |slot, entry, entered| {
                        (ds[slot], nb[slot]) = entry;
                        fr[slot] = entered;
                    });
                }
            },
        );
}

/// Rows per task of a descent round.
const ROUND_CHUNK: usize = 4096;

/// The candidates that enter each row of a chunk of rows in one round: row r's are
/// `entries[ends[r - 1]..ends[r]]`, nearest first. Indices only: the distances are measured
/// again when they are merged, which halves what a round holds (in round 1 at the thesis
/// size about three fifths of the graph's entries enter).
struct Entering {
    ends: Vec<u32>,
    entries: Vec<u32>,
}

/// Merges sorted candidates `new` into the sorted row (`own`, `own_dist`), keeping `k`:
/// `slot(s, entry, entered)` for each slot, `entered` when a candidate took it. Returns how
/// many candidates entered (a prefix of `new`).
fn merged_row(
    own: &[u32],
    own_dist: &[f32],
    new: &[(f32, u32)],
    k: usize,
    mut slot: impl FnMut(usize, (f32, u32), bool),
) -> usize {
    let (mut i, mut j) = (0, 0);
    for s in 0..k {
        let take_new = j < new.len() && (i >= k || cmp(&new[j], &(own_dist[i], own[i])).is_lt());
        if take_new {
            slot(s, new[j], true);
            j += 1;
        } else {
            slot(s, (own_dist[i], own[i]), false);
            i += 1;
        }
    }
    j
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dr::progress::NoProgress;

    /// The summation order of the original loop: graphs and caches built before the
    /// chunked rewrite keep their bits.
    fn reference(a: &[f32], b: &[f32]) -> f32 {
        let mut acc = [0f32; 8];
        let chunks = a.len() / 8;
        for c in 0..chunks {
            for l in 0..8 {
                let x = a[c * 8 + l] - b[c * 8 + l];
                acc[l] += x * x;
            }
        }
        let mut tail = 0f32;
        for i in chunks * 8..a.len() {
            let x = a[i] - b[i];
            tail += x * x;
        }
        ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
    }

    /// Exact rows of every point: (neighbours, squared distances), sorted by (distance, index).
    fn exact(data: &[f32], d: usize, k: usize) -> (Vec<u32>, Vec<f32>) {
        let n = data.len() / d;
        let (mut nbr, mut dist) = (Vec::new(), Vec::new());
        for p in 0..n {
            let mut row: Vec<(f32, u32)> = (0..n)
                .filter(|&q| q != p)
                .map(|q| {
                    (
                        sq_dist(&data[p * d..(p + 1) * d], &data[q * d..(q + 1) * d]),
                        q as u32,
                    )
                })
                .collect();
            row.sort_unstable_by(cmp);
            for &(dd, q) in &row[..k] {
                nbr.push(q);
                dist.push(dd);
            }
        }
        (nbr, dist)
    }

    #[test]
    fn seeds_enter_the_start_graph_on_both_paths() {
        let (n, d, k) = (3000, 5, 10);
        let mut rng = WalkRng::new(5, 1, 0, 0, 0);
        let data: Vec<f32> = (0..n * d).map(|_| rng.next_f64() as f32).collect();
        let (truth_nbr, truth_dist) = exact(&data, d, k);
        let seeds = Seeds {
            neighbours: &truth_nbr,
            sq_distances: &truth_dist,
        };
        // No rounds: the result is the start graph, exact only if the seeds went in.
        let plain = DescentParams {
            max_rounds: 0,
            trees: 0,
            ..DescentParams::default()
        };
        let trees = DescentParams {
            trees: 2,
            tree_from: 0,
            leaf_size: 2 * (k + 1),
            ..plain
        };
        for params in [plain, trees] {
            let unseeded = build(&data, d, k, None, &params, &NoProgress);
            assert_ne!(unseeded.0, truth_nbr, "the start alone is not exact here");
            let seeded = build_seeded(&data, d, k, None, Some(seeds), &params, &NoProgress);
            assert_eq!(
                (seeded.0, seeded.1),
                (truth_nbr.clone(), truth_dist.clone())
            );
            assert_eq!(
                build_seeded(&data, d, k, None, None, &params, &NoProgress),
                unseeded
            );
            // Seeds of another shape are ignored.
            let short = Seeds {
                neighbours: &truth_nbr[k..],
                sq_distances: &truth_dist[k..],
            };
            assert_eq!(
                build_seeded(&data, d, k, None, Some(short), &params, &NoProgress),
                unseeded
            );
        }
    }

    #[test]
    fn rows_permute_in_place_as_gathered() {
        let (n, k) = (500, 3);
        let mut rng = WalkRng::new(11, 1, 0, 0, 0);
        // A random permutation with fixed points and cycles of every length.
        let mut from: Vec<u32> = (0..n as u32).collect();
        for i in (1..n).rev() {
            if !rng.next_u64().is_multiple_of(5) {
                from.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
            }
        }
        let nbr: Vec<u32> = (0..(n * k) as u32).collect();
        let dist: Vec<f32> = nbr.iter().map(|&x| x as f32 * 0.5).collect();
        let gather = |v: &[u32]| -> Vec<u32> {
            from.iter()
                .flat_map(|&f| v[f as usize * k..][..k].to_vec())
                .collect()
        };
        let (want_nbr, want_dist) = (
            gather(&nbr),
            gather(&nbr)
                .iter()
                .map(|&x| x as f32 * 0.5)
                .collect::<Vec<_>>(),
        );
        let (mut got_nbr, mut got_dist) = (nbr, dist);
        permute_rows(k, &from, &mut got_nbr, &mut got_dist);
        assert_eq!((got_nbr, got_dist), (want_nbr, want_dist));
    }

    #[test]
    fn candidates_score_as_the_portable_loop_on_this_cpu() {
        let (n, d) = (2000, 26);
        let mut rng = WalkRng::new(9, 1, 0, 0, 0);
        let data: Vec<f32> = (0..n * d).map(|_| rng.next_f64() as f32).collect();
        let cand: Vec<u32> = (0..n as u32).filter(|c| c % 3 != 0).collect();
        let worst = (3.0, 17);
        let (mut fast, mut plain) = (Vec::new(), Vec::new());
        score_candidates(&data, d, 3, &cand, worst, &mut fast);
        score_candidates_generic(&data, d, 3, &cand, worst, &mut plain);
        assert!(!fast.is_empty() && fast.len() < cand.len());
        let bits = |v: &[(f32, u32)]| v.iter().map(|e| (e.0.to_bits(), e.1)).collect::<Vec<_>>();
        assert_eq!(bits(&fast), bits(&plain));
    }

    /// The pull rounds (`--descent-pull`, and the maps' landmark graphs) on both start graphs:
    /// high recall, and the same bits on one thread and on two.
    #[test]
    fn pull_rounds_recall_well_and_do_not_depend_on_threads() {
        let (n, d, k) = (4000, 5, 12);
        let mut rng = WalkRng::new(8, 1, 0, 0, 0);
        let data: Vec<f32> = (0..n * d).map(|_| rng.next_f64() as f32).collect();
        for trees in [0, 3] {
            let params = DescentParams {
                trees,
                tree_from: 0,
                leaf_size: 256,
                ..DescentParams::pull()
            };
            assert!(!params.local_join);
            let run = |threads| {
                crate::dr::on_threads(threads, || build(&data, d, k, None, &params, &NoProgress))
            };
            let (nbr, dist, rounds) = run(1);
            assert_eq!(run(2), (nbr.clone(), dist, rounds));
            let (want, _) = exact(&data, d, k);
            let found = (0..n)
                .map(|p| {
                    let row = &nbr[p * k..(p + 1) * k];
                    want[p * k..(p + 1) * k]
                        .iter()
                        .filter(|q| row.contains(q))
                        .count()
                })
                .sum::<usize>();
            let recall = found as f64 / (n * k) as f64;
            assert!(recall > 0.97, "trees {trees}: recall {recall}");
        }
    }

    #[test]
    fn sq_dist_keeps_the_bits_of_the_plain_loop() {
        let mut rng = WalkRng::new(3, 7, 0, 0, 0);
        for d in [1usize, 3, 8, 13, 26, 40] {
            for _ in 0..50 {
                let a: Vec<f32> = (0..d).map(|_| rng.next_f64() as f32 * 3.0 - 1.0).collect();
                let b: Vec<f32> = (0..d).map(|_| rng.next_f64() as f32 * 1e3).collect();
                assert_eq!(
                    sq_dist(&a, &b).to_bits(),
                    reference(&a, &b).to_bits(),
                    "d = {d}"
                );
            }
        }
    }
}
