//! What crosses bricks in the kNN graph (docs/scaling.md): for evenly spaced sample voxels of
//! the phantom, their exact k nearest neighbours in attribute space over the whole volume and
//! over their own brick alone (the grid cut into 2 × 2 × 2 bricks), by brute force. Prints
//! the share of the whole-volume neighbours that lie in the voxel's own brick (the recall that
//! the union of exact per-brick graphs would have), the share in each brick, and how much
//! farther the k-th neighbour is when only the own brick is searched.
//!
//! `cargo run --release --no-default-features --example brick_knn_probe -- X Y Z [SAMPLES] [K]`
//! (the thesis size is 194 175 175; default 1000 samples, k = 90, the hierarchy's default).

use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;
use rayon::prelude::*;
use std::collections::BinaryHeap;
use std::time::Instant;

/// A neighbour candidate ordered by distance (then index), largest first in the heap.
struct Candidate(f32, u32);

impl PartialEq for Candidate {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other).is_eq()
    }
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0).then(self.1.cmp(&other.1))
    }
}

/// Keeps the `k` nearest in `heap`.
fn offer(heap: &mut BinaryHeap<Candidate>, k: usize, d: f32, i: u32) {
    if heap.len() < k {
        heap.push(Candidate(d, i));
    } else if heap.peek().is_some_and(|top| d < top.0) {
        heap.pop();
        heap.push(Candidate(d, i));
    }
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("arguments are numbers"))
        .collect();
    let dims = [args[0], args[1], args[2]];
    let samples = args.get(3).copied().unwrap_or(1000).max(1);
    let k = args.get(4).copied().unwrap_or(90).max(1);
    let clock = Instant::now();
    let mut volume = generate(&PhantomParams {
        dims,
        channels: PhantomParams::DEFAULT_CHANNELS,
        seed: PhantomParams::DEFAULT_SEED,
    })
    .expect("a phantom");
    volume.normalise(Normalisation::MinMax);
    let n = volume.voxel_count();
    let d = volume.channel_count();
    let attrs = volume.attributes_slice();
    eprintln!(
        "phantom {dims:?} × {d}: {:.1} s",
        clock.elapsed().as_secs_f64()
    );
    // Brick of a voxel: one bit per axis, the halves of the grid as `--crop` cuts them.
    let half = dims.map(|n| n.div_ceil(2));
    let brick = |v: usize| -> usize {
        let (x, y, z) = (
            v % dims[0],
            (v / dims[0]) % dims[1],
            v / (dims[0] * dims[1]),
        );
        usize::from(x >= half[0]) | usize::from(y >= half[1]) << 1 | usize::from(z >= half[2]) << 2
    };
    let step = n.div_ceil(samples);
    let queries: Vec<usize> = (0..n).step_by(step).collect();
    let clock = Instant::now();
    let rows: Vec<(f64, [usize; 8], f64)> = queries
        .par_iter()
        .map(|&q| {
            let row = &attrs[q * d..(q + 1) * d];
            let own = brick(q);
            let (mut whole, mut local) = (BinaryHeap::new(), BinaryHeap::new());
            for v in 0..n {
                if v == q {
                    continue;
                }
                let other = &attrs[v * d..(v + 1) * d];
                let dist: f32 = row.iter().zip(other).map(|(a, b)| (a - b) * (a - b)).sum();
                offer(&mut whole, k, dist, v as u32);
                if brick(v) == own {
                    offer(&mut local, k, dist, v as u32);
                }
            }
            let mut per_brick = [0usize; 8];
            for c in whole.iter() {
                per_brick[brick(c.1 as usize)] += 1;
            }
            let inside = per_brick[own] as f64 / whole.len() as f64;
            let far_whole = whole.peek().map_or(0.0, |c| c.0.sqrt()) as f64;
            let far_local = local.peek().map_or(0.0, |c| c.0.sqrt()) as f64;
            let ratio = if far_whole > 0.0 {
                far_local / far_whole
            } else {
                1.0
            };
            // Bricks ranked by how many neighbours they hold, the own brick first.
            let mut ranked = per_brick;
            ranked.swap(0, own);
            ranked[1..].sort_unstable_by(|a, b| b.cmp(a));
            (inside, ranked, ratio)
        })
        .collect();
    let m = rows.len() as f64;
    let inside = rows.iter().map(|r| r.0).sum::<f64>() / m;
    let mut ratios: Vec<f64> = rows.iter().map(|r| r.2).collect();
    ratios.sort_by(f64::total_cmp);
    let mut spread = [0.0f64; 8];
    for r in &rows {
        for (s, &c) in spread.iter_mut().zip(&r.1) {
            *s += c as f64 / k as f64 / m;
        }
    }
    println!(
        "{} voxels, {} samples, k = {k}, brute force {:.1} s on {} threads",
        n,
        rows.len(),
        clock.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    println!(
        "share of the whole-volume {k} nearest neighbours in the voxel's own brick: {inside:.4}"
    );
    println!(
        "share per brick (own, then the others from most to fewest): {}",
        spread
            .iter()
            .map(|s| format!("{s:.4}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    println!(
        "k-th neighbour distance, own brick only / whole volume: median {:.4}, p90 {:.4}, max {:.4}",
        ratios[ratios.len() / 2],
        ratios[ratios.len() * 9 / 10],
        ratios[ratios.len() - 1]
    );
}
