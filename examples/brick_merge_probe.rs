//! The kNN graph brick by brick, and the cost of merging the bricks (issue 19 item 6,
//! docs/scaling.md). The phantom is cut into 2 × 2 × 2 bricks (the halves of each axis, as
//! `--crop` cuts them); each brick's graph is built alone, as a worker holding only its brick
//! would; their union is the start of an NN-descent over the whole volume, with `MERGE_TREES`
//! random-projection trees to meet the other bricks' points (a voxel's neighbours in attribute
//! space mostly lie in other bricks: `brick_knn_probe`). Beside it, the whole-volume build as
//! `preprocess` runs it. Prints seconds, descent rounds and recall (500 evenly spaced points
//! against brute force, as `preprocess` measures it) of each.
//!
//! `cargo run --release --no-default-features --example brick_merge_probe -- X Y Z [K] [MERGE_TREES] [WHOLE]`
//! (default k = 90, the hierarchy's; 1 tree for the merge; WHOLE 0 skips the whole-volume
//! build, which `preprocess --json` reports anyway).

use hsne_volume::dr::descent::{self, DescentParams, Seeds};
use hsne_volume::dr::knn::{measure_recall, KnnGraph};
use hsne_volume::dr::NoProgress;
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;
use std::time::Instant;

/// Recall of a graph over `data` on 500 points.
fn recall(data: &[f32], d: usize, k: usize, nbr: Vec<u32>, dist: Vec<f32>) -> f64 {
    let graph = KnnGraph {
        n: data.len() / d,
        k,
        neighbours: nbr,
        sq_distances: dist,
    };
    measure_recall(data, d, &graph, 500, &NoProgress).0
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("arguments are numbers"))
        .collect();
    assert!(
        args.len() >= 3,
        "usage: brick_merge_probe X Y Z [K] [MERGE_TREES] [WHOLE]"
    );
    let dims = [args[0], args[1], args[2]];
    let arg = |i: usize, default: usize| args.get(i).copied().unwrap_or(default);
    let (k, merge_trees, whole) = (arg(3, 90), arg(4, 1), arg(5, 1) != 0);
    let phantom = PhantomParams {
        dims,
        ..PhantomParams::default()
    };
    let mut volume = generate(&phantom).expect("a phantom");
    volume.normalise(Normalisation::MinMax);
    let (n, d) = (volume.voxel_count(), volume.channel_count());
    let data = volume.attributes_slice();
    let params = DescentParams::default();
    println!(
        "phantom {dims:?} x {d}: {n} voxels, k = {k}, {} threads",
        rayon::current_num_threads()
    );

    let (mut whole_s, mut whole_recall) = (f64::NAN, f64::NAN);
    if whole {
        let clock = Instant::now();
        let (nbr, dist, rounds) = descent::build(data, d, k, Some(dims), &params, &NoProgress);
        whole_s = clock.elapsed().as_secs_f64();
        whole_recall = recall(data, d, k, nbr, dist);
        println!(
            "whole volume: {whole_s:.1} s, {rounds} rounds, {} trees, recall {whole_recall:.4}",
            params.trees
        );
    }

    // Bricks: one bit per axis, the lower half rounding up.
    let half = dims.map(|a| a.div_ceil(2));
    let mut seeds_nbr = vec![0u32; n * k];
    let mut seeds_dist = vec![0f32; n * k];
    let mut brick_seconds = Vec::new();
    for b in 0..8usize {
        let range = |axis: usize| {
            if b >> axis & 1 == 0 {
                0..half[axis]
            } else {
                half[axis]..dims[axis]
            }
        };
        let (rx, ry, rz) = (range(0), range(1), range(2));
        let bdims = [rx.len(), ry.len(), rz.len()];
        let mut members = Vec::with_capacity(bdims.iter().product());
        for z in rz.clone() {
            for y in ry.clone() {
                for x in rx.clone() {
                    members.push(x + dims[0] * (y + dims[1] * z));
                }
            }
        }
        let rows: Vec<f32> = members
            .iter()
            .flat_map(|&v| data[v * d..(v + 1) * d].iter().copied())
            .collect();
        let bk = k.min(members.len() - 1);
        let clock = Instant::now();
        let (bn, bd, br) = descent::build(&rows, d, bk, Some(bdims), &params, &NoProgress);
        let s = clock.elapsed().as_secs_f64();
        brick_seconds.push(s);
        println!(
            "brick {b} {bdims:?}: {} voxels, {s:.1} s, {br} rounds",
            members.len()
        );
        for (local, &v) in members.iter().enumerate() {
            for j in 0..k {
                // A brick smaller than k + 1 voxels repeats its last neighbour.
                let e = local * bk + j.min(bk - 1);
                seeds_nbr[v * k + j] = members[bn[e] as usize] as u32;
                seeds_dist[v * k + j] = bd[e];
            }
        }
    }
    let total: f64 = brick_seconds.iter().sum();
    let slowest = brick_seconds.iter().copied().fold(0.0, f64::max);
    let union_recall = recall(data, d, k, seeds_nbr.clone(), seeds_dist.clone());
    println!(
        "bricks: {total:.1} s in all, slowest {slowest:.1} s; their union's recall {union_recall:.4}"
    );

    let merge = DescentParams {
        trees: merge_trees,
        ..params
    };
    let clock = Instant::now();
    let (mn, md, mr) = descent::build_seeded(
        data,
        d,
        k,
        Some(dims),
        Some(Seeds {
            neighbours: &seeds_nbr,
            sq_distances: &seeds_dist,
        }),
        &merge,
        &NoProgress,
    );
    let merge_s = clock.elapsed().as_secs_f64();
    drop((seeds_nbr, seeds_dist));
    let merge_recall = recall(data, d, k, mn, md);
    println!(
        "merge ({merge_trees} trees + the bricks' union): {merge_s:.1} s, {mr} rounds, recall {merge_recall:.4}"
    );
    println!(
        "| whole volume | bricks (sum / slowest) | merge | bricks' union recall | merged recall | whole recall |"
    );
    println!(
        "| {whole_s:.1} s | {total:.1} / {slowest:.1} s | {merge_s:.1} s | {union_recall:.4} | {merge_recall:.4} | {whole_recall:.4} |"
    );
}
