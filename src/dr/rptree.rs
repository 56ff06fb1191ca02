//! Random-projection trees for the kNN graph of large inputs: a locality ordering of the
//! points and an exact-within-leaf start graph.
//!
//! NN-descent on millions of points is bound by memory latency when neighbours of neighbours
//! lie anywhere in memory. Recursive bisection at the median of a projection puts points that
//! are near in attribute space next to each other in leaf order; permuting the data into that
//! order makes most of the descent's reads cache hits. The leaves also give a good start
//! graph: the exact k nearest neighbours within each leaf.
//!
//! Everything is deterministic: each node's direction comes from a generator seeded by
//! (seed, tree, node), medians are taken by (projection, index), and subtrees and leaves are
//! independent, so the result does not depend on the number of threads.

use super::distance::sq_dist;
use super::walk::WalkRng;
use rayon::prelude::*;
use std::cmp::Ordering;

/// Stream of [`WalkRng`] used for tree directions (walks use 0 and 1, descent's start 2).
const STREAM: u64 = 3;

/// The leaves of one tree: `order` lists the points leaf by leaf, and leaf `l` is
/// `order[bounds[l]..bounds[l + 1]]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Leaves {
    /// Points in leaf order.
    pub order: Vec<u32>,
    /// Leaf boundaries into `order`, starting at 0 and ending at n.
    pub bounds: Vec<usize>,
}

/// Splits the `n = data.len() / d` points into leaves of at most `leaf_size` points (and at
/// least `leaf_size / 2`, since every split is at the median) by recursive median bisection
/// along data-dependent random directions: the difference of two random points of the node,
/// which follows the data's spread the way Annoy's splits do.
pub fn leaves(data: &[f32], d: usize, leaf_size: usize, seed: u64, tree: u64) -> Leaves {
    let n = data.len() / d;
    let mut order: Vec<u32> = (0..n as u32).collect();
    let mut bounds = vec![0];
    split(
        data,
        d,
        leaf_size.max(2),
        seed,
        tree,
        1,
        0,
        &mut order,
        &mut bounds,
    );
    bounds.push(n);
    bounds.dedup();
    Leaves { order, bounds }
}

#[allow(clippy::too_many_arguments)]
fn split(
    data: &[f32],
    d: usize,
    leaf_size: usize,
    seed: u64,
    tree: u64,
    node: u64,
    offset: usize,
    points: &mut [u32],
    bounds: &mut Vec<usize>,
) {
    let m = points.len();
    if m <= leaf_size {
        // Index order within a leaf: canonical, and for voxels spatially coherent.
        points.sort_unstable();
        if offset > 0 {
            bounds.push(offset);
        }
        return;
    }
    let point = |i: u32| &data[i as usize * d..(i as usize + 1) * d];
    let mut rng = WalkRng::new(seed, STREAM, tree, node, 0);
    // A direction through two distinct points; a few tries, then a random one (duplicates).
    let mut dir = vec![0f32; d];
    let mut found = false;
    for _ in 0..8 {
        let a = points[(rng.next_u64() % m as u64) as usize];
        let b = points[(rng.next_u64() % m as u64) as usize];
        for (x, (pa, pb)) in dir.iter_mut().zip(point(a).iter().zip(point(b))) {
            *x = pa - pb;
        }
        if dir.iter().any(|&x| x != 0.0) {
            found = true;
            break;
        }
    }
    if !found {
        for x in dir.iter_mut() {
            *x = rng.next_f64() as f32 - 0.5;
        }
    }
    let mut keyed: Vec<(f32, u32)> = points
        .iter()
        .map(|&i| {
            let x = point(i);
            let proj = x.iter().zip(&dir).map(|(a, b)| a * b).sum::<f32>();
            (proj, i)
        })
        .collect();
    let half = m / 2;
    let by = |a: &(f32, u32), b: &(f32, u32)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    keyed.select_nth_unstable_by(half, by);
    for (slot, e) in points.iter_mut().zip(&keyed) {
        *slot = e.1;
    }
    drop(keyed);
    let (left, right) = points.split_at_mut(half);
    if m > 65_536 {
        // Big nodes in parallel; each side collects its own bounds.
        let mut right_bounds = Vec::new();
        rayon::join(
            || {
                split(
                    data,
                    d,
                    leaf_size,
                    seed,
                    tree,
                    2 * node,
                    offset,
                    left,
                    bounds,
                )
            },
            || {
                split(
                    data,
                    d,
                    leaf_size,
                    seed,
                    tree,
                    2 * node + 1,
                    offset + half,
                    right,
                    &mut right_bounds,
                )
            },
        );
        bounds.push(offset + half);
        bounds.extend(right_bounds);
    } else {
        split(
            data,
            d,
            leaf_size,
            seed,
            tree,
            2 * node,
            offset,
            left,
            bounds,
        );
        bounds.push(offset + half);
        split(
            data,
            d,
            leaf_size,
            seed,
            tree,
            2 * node + 1,
            offset + half,
            right,
            bounds,
        );
    }
}

/// The rows' order: by distance, then index.
pub(crate) fn cmp(a: &(f32, u32), b: &(f32, u32)) -> Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// The exact k nearest neighbours of every point within its leaf, written in leaf order:
/// row `r` of `nbr`/`dist` (k wide) belongs to point `leaves.order[r]`. Rows are sorted by
/// (distance, index); a leaf with fewer than k + 1 points pads its rows with its last entry
/// repeated, which callers merge away (leaves have at least `leaf_size / 2 > k` points).
pub fn leaf_knn(
    data: &[f32],
    d: usize,
    k: usize,
    leaves: &Leaves,
    nbr: &mut [u32],
    dist: &mut [f32],
) {
    // Hand every leaf its own rows, so leaves run in parallel without sharing.
    let mut jobs: Vec<(&[u32], &mut [u32], &mut [f32])> = Vec::with_capacity(leaves.bounds.len());
    let (mut nb_rest, mut ds_rest) = (nbr, dist);
    for w in leaves.bounds.windows(2) {
        let len = w[1] - w[0];
        let (nb, nr) = nb_rest.split_at_mut(len * k);
        let (ds, dr) = ds_rest.split_at_mut(len * k);
        jobs.push((&leaves.order[w[0]..w[1]], nb, ds));
        nb_rest = nr;
        ds_rest = dr;
    }
    jobs.into_par_iter().for_each_init(
        || (Vec::new(), Vec::new()),
        |(buf, row): &mut (Vec<f32>, Vec<(f32, u32)>), (members, nb, ds)| {
            leaf_rows(data, d, k, members, buf, row, |a, row| {
                let last = *row.last().unwrap_or(&(f32::INFINITY, members[a]));
                for s in 0..k {
                    (ds[a * k + s], nb[a * k + s]) = row.get(s).copied().unwrap_or(last);
                }
            });
        },
    );
}

/// The exact k nearest of each member of one leaf within the leaf, sorted by (distance,
/// index): `emit(a, row)` for member `a` (a row shorter than k only in a leaf of k or fewer
/// points; a leaf of one point gets (∞, itself)).
fn leaf_rows(
    data: &[f32],
    d: usize,
    k: usize,
    members: &[u32],
    buf: &mut Vec<f32>,
    row: &mut Vec<(f32, u32)>,
    mut emit: impl FnMut(usize, &[(f32, u32)]),
) {
    // Gather the leaf into one contiguous block: it then sits in L2 for all pairs.
    buf.clear();
    for &i in members {
        buf.extend_from_slice(&data[i as usize * d..(i as usize + 1) * d]);
    }
    for (a, &i) in members.iter().enumerate() {
        row.clear();
        leaf_distances(buf, d, a, members, row);
        if row.is_empty() {
            row.push((f32::INFINITY, i));
        }
        if k < row.len() {
            row.select_nth_unstable_by(k, cmp);
            row.truncate(k);
        }
        row.sort_unstable_by(cmp);
        emit(a, row);
    }
}

/// Appends (distance, index) from member `a` of a gathered leaf to every other member: the
/// leaves' all-pairs distances, compute-bound in L2, so with AVX2 where the CPU has it (the
/// same lane-wise operations in wider registers: the same bits).
fn leaf_distances(buf: &[f32], d: usize, a: usize, members: &[u32], row: &mut Vec<(f32, u32)>) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { leaf_distances_avx2(buf, d, a, members, row) };
        }
    }
    leaf_distances_generic(buf, d, a, members, row)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn leaf_distances_avx2(
    buf: &[f32],
    d: usize,
    a: usize,
    members: &[u32],
    row: &mut Vec<(f32, u32)>,
) {
    leaf_distances_generic(buf, d, a, members, row)
}

#[inline(always)]
fn leaf_distances_generic(
    buf: &[f32],
    d: usize,
    a: usize,
    members: &[u32],
    row: &mut Vec<(f32, u32)>,
) {
    let x = &buf[a * d..(a + 1) * d];
    row.reserve(members.len());
    for (b, &j) in members.iter().enumerate() {
        if b != a {
            row.push((sq_dist(x, &buf[b * d..(b + 1) * d]), j));
        }
    }
}

/// Leaves per batch of [`merge_leaf_knn`]: enough to keep every thread busy, few enough that
/// a batch's merged rows stay a small fraction of the graph.
const MERGE_BATCH: usize = 64;

/// Merges each point's exact k nearest within its leaf of `leaves` into its sorted row of
/// (`nbr`, `dist`), keeping the k nearest distinct entries: the same rows as [`leaf_knn`]
/// into a second graph and [`merge_row`] of each row with it, without that second n × k
/// graph (4.3 GB at the thesis size). Leaves are merged a batch at a time; the rows of a
/// leaf belong to no other leaf, so the order of the batches does not matter.
pub fn merge_leaf_knn(
    data: &[f32],
    d: usize,
    k: usize,
    leaves: &Leaves,
    nbr: &mut [u32],
    dist: &mut [f32],
) {
    let leaf_count = leaves.bounds.len().saturating_sub(1);
    for first in (0..leaf_count).step_by(MERGE_BATCH) {
        let last = (first + MERGE_BATCH).min(leaf_count);
        let (nbr_ref, dist_ref) = (&*nbr, &*dist);
        // Per leaf of the batch: its members' merged rows, k entries each.
        let merged: Vec<Vec<(f32, u32)>> = (first..last)
            .into_par_iter()
            .map_init(
                || (Vec::new(), Vec::new(), Vec::new(), Vec::new()),
                |(buf, row, own, out), l| {
                    let members = &leaves.order[leaves.bounds[l]..leaves.bounds[l + 1]];
                    let mut rows = Vec::with_capacity(members.len() * k);
                    leaf_rows(data, d, k, members, buf, row, |a, cand| {
                        let span = members[a] as usize * k..(members[a] as usize + 1) * k;
                        own.clear();
                        own.extend(
                            dist_ref[span.clone()]
                                .iter()
                                .copied()
                                .zip(nbr_ref[span].iter().copied()),
                        );
                        merge_row(own, cand, k, out);
                        // Slots the merge did not fill keep what they held.
                        let filled = out.len().min(k);
                        rows.extend_from_slice(&out[..filled]);
                        rows.extend_from_slice(&own[filled..]);
                    });
                    rows
                },
            )
            .collect();
        for (l, rows) in (first..last).zip(&merged) {
            let members = &leaves.order[leaves.bounds[l]..leaves.bounds[l + 1]];
            for (&p, row) in members.iter().zip(rows.chunks_exact(k)) {
                let span = p as usize * k..(p as usize + 1) * k;
                for ((nb, ds), &(dd, q)) in
                    nbr[span.clone()].iter_mut().zip(&mut dist[span]).zip(row)
                {
                    (*nb, *ds) = (q, dd);
                }
            }
        }
    }
}

/// Merges sorted candidates into a sorted row of k, dropping duplicates (the same index has
/// the same distance, so duplicates are adjacent). Returns the merged row in `out`.
pub fn merge_row(row: &[(f32, u32)], cand: &[(f32, u32)], k: usize, out: &mut Vec<(f32, u32)>) {
    out.clear();
    let (mut i, mut j) = (0, 0);
    while out.len() < k && (i < row.len() || j < cand.len()) {
        let e = if j >= cand.len() || (i < row.len() && cmp(&row[i], &cand[j]).is_le()) {
            i += 1;
            row[i - 1]
        } else {
            j += 1;
            cand[j - 1]
        };
        if out.last().is_none_or(|l| l.1 != e.1) {
            out.push(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn points(n: usize, d: usize) -> Vec<f32> {
        let mut rng = WalkRng::new(7, 9, 0, 0, 0);
        (0..n * d).map(|_| rng.next_f64() as f32).collect()
    }

    #[test]
    fn leaves_partition_the_points_within_size_bounds() {
        let data = points(5000, 4);
        let l = leaves(&data, 4, 300, 1, 0);
        let mut seen = l.order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..5000).collect::<Vec<u32>>());
        assert_eq!(*l.bounds.first().unwrap(), 0);
        assert_eq!(*l.bounds.last().unwrap(), 5000);
        for w in l.bounds.windows(2) {
            assert!(w[1] - w[0] <= 300 && w[1] - w[0] >= 150, "{w:?}");
        }
        // Another tree differs; the same tree is the same on one and two threads.
        assert_ne!(l.order, leaves(&data, 4, 300, 1, 1).order);
        let on = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| leaves(&data, 4, 300, 1, 0))
        };
        assert_eq!(on(1), on(2));
    }

    #[test]
    fn duplicate_points_still_split() {
        let data = vec![0.25f32; 1000 * 3];
        let l = leaves(&data, 3, 100, 1, 0);
        assert!(l.bounds.len() > 8);
    }

    #[test]
    fn leaf_knn_is_exact_within_leaves() {
        let (n, d, k) = (2000, 3, 10);
        let data = points(n, d);
        let l = leaves(&data, d, 256, 1, 0);
        let mut nb = vec![0u32; n * k];
        let mut ds = vec![0f32; n * k];
        leaf_knn(&data, d, k, &l, &mut nb, &mut ds);
        let leaf = &l.order[l.bounds[1]..l.bounds[2]];
        let r = l.bounds[1] + 5;
        let p = l.order[r] as usize;
        let mut truth: Vec<(f32, u32)> = leaf
            .iter()
            .filter(|&&j| j as usize != p)
            .map(|&j| {
                let (a, b) = (&data[p * d..(p + 1) * d], &data[j as usize * d..][..d]);
                (sq_dist(a, b), j)
            })
            .collect();
        truth.sort_unstable_by(cmp);
        truth.truncate(k);
        let got: Vec<(f32, u32)> = (0..k).map(|s| (ds[r * k + s], nb[r * k + s])).collect();
        assert_eq!(got, truth);
    }

    #[test]
    fn leaf_merge_in_place_is_leaf_knn_then_merge_row() {
        let (n, d, k) = (3000, 4, 12);
        let data = points(n, d);
        let first = leaves(&data, d, 256, 1, 0);
        let own = Leaves {
            order: first.order.clone(),
            bounds: first.bounds.clone(),
        };
        let (mut nb, mut ds) = (vec![0u32; n * k], vec![0f32; n * k]);
        leaf_knn(&data, d, k, &own, &mut nb, &mut ds);
        // Rows of the first tree are in its leaf order; map them to point order.
        let (mut nbr, mut dist) = (vec![0u32; n * k], vec![0f32; n * k]);
        for (r, &p) in own.order.iter().enumerate() {
            nbr[p as usize * k..][..k].copy_from_slice(&nb[r * k..][..k]);
            dist[p as usize * k..][..k].copy_from_slice(&ds[r * k..][..k]);
        }
        let second = leaves(&data, d, 256, 1, 1);
        let (mut tn, mut td) = (vec![0u32; n * k], vec![0f32; n * k]);
        leaf_knn(&data, d, k, &second, &mut tn, &mut td);
        let mut want = (nbr.clone(), dist.clone());
        let mut out = Vec::new();
        for (r, &p) in second.order.iter().enumerate() {
            let p = p as usize;
            let row: Vec<(f32, u32)> = (0..k).map(|s| (dist[p * k + s], nbr[p * k + s])).collect();
            let cand: Vec<(f32, u32)> = (0..k).map(|s| (td[r * k + s], tn[r * k + s])).collect();
            merge_row(&row, &cand, k, &mut out);
            for (s, &(dd, q)) in out.iter().enumerate() {
                (want.1[p * k + s], want.0[p * k + s]) = (dd, q);
            }
        }
        assert_ne!(want.0, nbr, "the second tree changes rows");
        merge_leaf_knn(&data, d, k, &second, &mut nbr, &mut dist);
        assert_eq!((nbr, dist), want);
    }

    #[test]
    fn leaf_distances_are_the_portable_ones_on_this_cpu() {
        let (m, d) = (300, 26);
        let buf = points(m, d);
        let members: Vec<u32> = (0..m as u32).map(|i| i * 7).collect();
        for a in [0, 5, m - 1] {
            let (mut fast, mut plain) = (Vec::new(), Vec::new());
            leaf_distances(&buf, d, a, &members, &mut fast);
            leaf_distances_generic(&buf, d, a, &members, &mut plain);
            assert_eq!(fast.len(), m - 1);
            let bits =
                |v: &[(f32, u32)]| v.iter().map(|e| (e.0.to_bits(), e.1)).collect::<Vec<_>>();
            assert_eq!(bits(&fast), bits(&plain));
        }
    }

    #[test]
    fn merge_drops_duplicates_and_keeps_order() {
        let row = [(1.0, 3), (2.0, 5), (4.0, 1)];
        let cand = [(1.0, 3), (1.5, 9), (4.0, 1), (5.0, 2)];
        let mut out = Vec::new();
        merge_row(&row, &cand, 4, &mut out);
        assert_eq!(out, vec![(1.0, 3), (1.5, 9), (2.0, 5), (4.0, 1)]);
    }
}
