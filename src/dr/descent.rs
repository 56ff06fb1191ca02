//! Deterministic nearest-neighbour descent: an approximate kNN graph that is bit-identical on
//! any number of threads and much faster than HNSW at k = 90 on few cores.
//!
//! It is NN-descent (Dong et al. 2011) in "pull" form: in every round each point looks at the
//! neighbours of its neighbours (and of its reverse neighbours) in the previous round's graph
//! and keeps the k nearest it has seen. Rounds read one graph and write another, points are
//! processed independently, and every candidate list is sorted by (distance, index), so the
//! result depends only on the data and the seed. Volumes are spatially coherent, so the start
//! graph takes each voxel's grid neighbours as candidates along with random ones.

use super::progress::Progress;
use super::walk::WalkRng;
use rayon::prelude::*;

/// Parameters of the descent.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DescentParams {
    /// Maximum rounds.
    pub max_rounds: usize,
    /// Stop when fewer than this share of the n·k entries changed in a round.
    pub min_change: f64,
    /// How many of a neighbour's own neighbours are looked at (nearest first).
    pub sample: usize,
    /// How many of a point's own neighbours (nearest first) are expanded per round.
    pub expand: usize,
    /// Reverse neighbours kept per point.
    pub reverse: usize,
    /// Seed of the random start candidates.
    pub seed: u64,
}

impl Default for DescentParams {
    fn default() -> Self {
        Self {
            max_rounds: 12,
            min_change: 0.001,
            // Measured on the phantom (32³ and 48³, k = 90): expanding the 15 nearest
            // neighbours fully reaches the recall of expanding all 90 by 40 in two thirds
            // of the time.
            sample: 90,
            expand: 15,
            reverse: 15,
            seed: 1,
        }
    }
}

/// Squared Euclidean distance, summed in a fixed order in 8 lanes (vectorises, and gives the
/// same bits everywhere).
#[inline]
pub fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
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

fn cmp(a: &(f32, u32), b: &(f32, u32)) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// Builds the graph: `n × k` (squared distance, index) rows, nearest first, self excluded.
/// `grid` (X, Y, Z with N = X·Y·Z) adds each voxel's grid neighbours to the start candidates.
pub fn build(
    data: &[f32],
    d: usize,
    k: usize,
    grid: Option<[usize; 3]>,
    params: &DescentParams,
    progress: &dyn Progress,
) -> (Vec<u32>, Vec<f32>, usize) {
    let n = data.len() / d;
    let point = |i: usize| &data[i * d..(i + 1) * d];
    let grid = grid.filter(|g| g[0] * g[1] * g[2] == n);

    progress.stage("kNN graph: start candidates", n as u64);
    let mut nbr = vec![0u32; n * k];
    let mut dist = vec![0f32; n * k];
    let mut fresh = vec![true; n * k];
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

    // Rounds read one graph and write the other; the two swap.
    let mut next_nbr = vec![0u32; n * k];
    let mut next_dist = vec![0f32; n * k];
    let mut next_fresh = vec![false; n * k];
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
        let changed: usize = next_nbr
            .par_chunks_mut(k)
            .zip(next_dist.par_chunks_mut(k))
            .zip(next_fresh.par_chunks_mut(k))
            .enumerate()
            .map_init(
                || (vec![u32::MAX; n], Vec::new(), Vec::new()),
                |(stamp, cand, scored), (p, ((out_nbr, out_dist), out_fresh))| {
                    let own = &nbr_ref[p * k..(p + 1) * k];
                    let own_dist = &dist_ref[p * k..(p + 1) * k];
                    stamp[p] = p as u32;
                    for &q in own {
                        stamp[q as usize] = p as u32;
                    }
                    cand.clear();
                    let mut take = |q: usize, only_fresh: bool, cand: &mut Vec<u32>| {
                        let row = &nbr_ref[q * k..q * k + sample];
                        let fr = &fresh_ref[q * k..q * k + sample];
                        for (&c, &f) in row.iter().zip(fr) {
                            if (!only_fresh || f) && stamp[c as usize] != p as u32 {
                                stamp[c as usize] = p as u32;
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
                    // Only candidates that beat the current k-th neighbour can enter the row.
                    let worst = (own_dist[k - 1], own[k - 1]);
                    scored.clear();
                    scored.extend(
                        cand.iter()
                            .map(|&c| (sq_dist(point(p), point(c as usize)), c))
                            .filter(|e| cmp(e, &worst).is_lt()),
                    );
                    scored.sort_unstable_by(cmp);
                    // Merge the sorted candidates into the sorted row, keeping k.
                    let (mut i, mut j, mut changed) = (0, 0, 0);
                    for slot in 0..k {
                        let take_new = j < scored.len()
                            && (i >= k || cmp(&scored[j], &(own_dist[i], own[i])).is_lt());
                        if take_new {
                            (out_dist[slot], out_nbr[slot]) = scored[j];
                            out_fresh[slot] = true;
                            changed += 1;
                            j += 1;
                        } else {
                            out_dist[slot] = own_dist[i];
                            out_nbr[slot] = own[i];
                            out_fresh[slot] = false;
                            i += 1;
                        }
                    }
                    if p % 4096 == 0 {
                        progress.advance(4096);
                    }
                    changed
                },
            )
            .sum();
        std::mem::swap(&mut nbr, &mut next_nbr);
        std::mem::swap(&mut dist, &mut next_dist);
        std::mem::swap(&mut fresh, &mut next_fresh);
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
