//! Level 1's transition matrix T¹ = Iᵀ·diag(w)·I (normalised and pruned) summed brick by brick
//! (issue 19 item 6, docs/scaling.md): the voxels cut into 2 × 2 × 2 bricks (the halves of
//! each axis), each brick's partial product computed from its own voxels' influence rows
//! alone, as a worker holding only its brick would, then the partial rows added landmark by
//! landmark in brick order and normalised as the single-machine product does. Prints the
//! seconds of the single product and of each partial product and the merge, the partial rows'
//! size (what a reduce-by-key would move), and how far the merged T¹ is from the hierarchy's.
//!
//! `cargo run --release --no-default-features --example brick_transition_probe -- X Y Z`

use hsne_volume::dr::hsne::{accumulate_product_row, finish_product_row, finish_product_row_of};
use hsne_volume::dr::sparse::Csr;
use hsne_volume::dr::{build_hierarchy, HierarchyParams, NoProgress};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;
use rayon::prelude::*;
use std::time::Instant;

/// Rows of the product over the points of `influence` (rows: points, columns: landmarks),
/// unnormalised, each in first-touch order.
fn partial_rows(influence: &Csr, weights: &[f32]) -> Vec<Vec<(u32, f64)>> {
    let landmarks = influence.ncols;
    let by_landmark = influence.transpose();
    (0..landmarks)
        .into_par_iter()
        .map_init(
            || (vec![0f64; landmarks], Vec::new()),
            |(acc, touched), l| {
                accumulate_product_row(l, (influence, &by_landmark), weights, acc, touched);
                let row = touched.iter().map(|&k| (k, acc[k as usize])).collect();
                for &k in touched.iter() {
                    acc[k as usize] = 0.0;
                }
                touched.clear();
                row
            },
        )
        .collect()
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("arguments are numbers"))
        .collect();
    assert!(args.len() == 3, "usage: brick_transition_probe X Y Z");
    let dims = [args[0], args[1], args[2]];
    let phantom = PhantomParams {
        dims,
        ..PhantomParams::default()
    };
    let mut volume = generate(&phantom).expect("a phantom");
    volume.normalise(Normalisation::MinMax);
    let mut params = HierarchyParams::default();
    params.hsne.scales = 2;
    let clock = Instant::now();
    let (hierarchy, _) = build_hierarchy(
        volume.attributes_slice(),
        volume.channel_count(),
        Some(dims),
        &params,
        &NoProgress,
    )
    .expect("a hierarchy");
    let level = &hierarchy.levels[0];
    let (n, landmarks) = (hierarchy.voxels, level.len());
    println!(
        "phantom {dims:?}: {n} voxels, level 1 {landmarks} landmarks, T¹ {} entries; hierarchy {:.1} s, {} threads",
        level.transition.nnz(),
        clock.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    let influence = &level.influence;
    let weights = vec![1f32; n];
    let prune = params.hsne.prune;

    // The single-machine product, as the hierarchy computes it.
    let clock = Instant::now();
    let by_landmark = influence.transpose();
    let single: Vec<Vec<(u32, f32)>> = (0..landmarks)
        .into_par_iter()
        .map_init(
            || (vec![0f64; landmarks], Vec::new()),
            |(acc, touched), l| {
                accumulate_product_row(l, (influence, &by_landmark), &weights, acc, touched);
                finish_product_row(acc, touched, prune)
            },
        )
        .collect();
    let single = Csr::from_rows(single, landmarks);
    let single_s = clock.elapsed().as_secs_f64();
    assert_eq!(
        single, level.transition,
        "the probe computes the hierarchy's T¹"
    );
    drop(by_landmark);

    // Partial products, one per brick.
    let half = dims.map(|a| a.div_ceil(2));
    let brick_of = |v: usize| {
        let (x, y, z) = (
            v % dims[0],
            (v / dims[0]) % dims[1],
            v / (dims[0] * dims[1]),
        );
        usize::from(x >= half[0]) | usize::from(y >= half[1]) << 1 | usize::from(z >= half[2]) << 2
    };
    let mut partials = Vec::new();
    let mut partial_entries = 0usize;
    for b in 0..8 {
        let rows: Vec<Vec<(u32, f32)>> = (0..n)
            .filter(|&v| brick_of(v) == b)
            .map(|v| {
                let (cols, vals) = influence.row(v);
                cols.iter().copied().zip(vals.iter().copied()).collect()
            })
            .collect();
        let voxels = rows.len();
        let sub = Csr::from_rows(rows, landmarks);
        let clock = Instant::now();
        let rows = partial_rows(&sub, &weights[..voxels]);
        let entries: usize = rows.iter().map(Vec::len).sum();
        println!(
            "brick {b}: {voxels} voxels, {} influence entries, partial product {:.2} s, {entries} partial entries",
            sub.nnz(),
            clock.elapsed().as_secs_f64()
        );
        partial_entries += entries;
        partials.push(rows);
    }

    // The merge: per landmark, the bricks' partial rows added in brick order.
    let clock = Instant::now();
    let merged: Vec<Vec<(u32, f32)>> = (0..landmarks)
        .into_par_iter()
        .map_init(
            || (vec![0f64; landmarks], Vec::new()),
            |(acc, touched), l| {
                for part in &partials {
                    for &(k, v) in &part[l] {
                        if acc[k as usize] == 0.0 {
                            touched.push(k);
                        }
                        acc[k as usize] += v;
                    }
                }
                finish_product_row(acc, touched, prune)
            },
        )
        .collect();
    let merged = Csr::from_rows(merged, landmarks);
    let merge_s = clock.elapsed().as_secs_f64();

    println!(
        "single product {single_s:.2} s; merge {merge_s:.2} s; partial entries {partial_entries} ({:.1} MB at 12 B each) for {} entries of T¹",
        partial_entries as f64 * 12.0 / 1e6,
        single.nnz()
    );
    let (two_phase, sent, fixups, two_phase_s) = two_phase_reduce(&partials, prune);
    println!(
        "two-phase reduce: row totals ({landmarks} per brick), then {sent} entries above prune·total/8 ({:.1} MB) and {fixups} fix-up values for keys another brick sent; {two_phase_s:.2} s",
        sent as f64 * 12.0 / 1e6
    );
    compare("merged T¹", &merged, &single);
    compare("two-phase T¹", &two_phase, &single);
}

/// One row of the two-phase reduce: its entries, the entries sent and the fix-ups fetched.
type ReducedRow = (Vec<(u32, f32)>, usize, usize);

/// The partial rows reduced in two phases: each row's total first (one number per landmark
/// and brick), then per brick only the entries above prune·total / B. A key that no brick
/// sends has V ≤ B · prune·total / B and would be pruned anyway, so what is kept is exact once
/// the other bricks' values of every sent key are fetched (the fix-ups). Returns T¹, the
/// entries sent, the fix-ups and the seconds.
fn two_phase_reduce(partials: &[Vec<Vec<(u32, f64)>>], prune: f32) -> (Csr, usize, usize, f64) {
    let clock = Instant::now();
    let landmarks = partials[0].len();
    let bricks = partials.len() as f64;
    let rows: Vec<ReducedRow> = (0..landmarks)
        .into_par_iter()
        .map_init(
            || (vec![0f64; landmarks], vec![false; landmarks], Vec::new()),
            |(acc, sent_key, keys), l| {
                let total: f64 = partials
                    .iter()
                    .map(|p| p[l].iter().map(|e| e.1).sum::<f64>())
                    .sum();
                let bar = prune as f64 * total / bricks;
                let mut sent = 0;
                for part in partials {
                    for &(k, v) in &part[l] {
                        if v > bar {
                            sent += 1;
                            if !sent_key[k as usize] {
                                sent_key[k as usize] = true;
                                keys.push(k);
                            }
                        }
                    }
                }
                let mut fixups = 0;
                for part in partials {
                    for &(k, v) in &part[l] {
                        if sent_key[k as usize] {
                            acc[k as usize] += v;
                            fixups += usize::from(v <= bar);
                        }
                    }
                }
                for &k in keys.iter() {
                    sent_key[k as usize] = false;
                }
                let row = finish_product_row_of(acc, keys, total, prune);
                (row, sent, fixups)
            },
        )
        .collect();
    let sent = rows.iter().map(|r| r.1).sum();
    let fixups = rows.iter().map(|r| r.2).sum();
    let csr = Csr::from_rows(rows.into_iter().map(|r| r.0).collect(), landmarks);
    (csr, sent, fixups, clock.elapsed().as_secs_f64())
}

/// Prints how far `merged` is from `single`.
fn compare(what: &str, merged: &Csr, single: &Csr) {
    let same_pattern = merged.row_ptr == single.row_ptr && merged.cols == single.cols;
    let (mut identical, mut max_abs, mut max_rel) = (0usize, 0f64, 0f64);
    if same_pattern {
        for (&a, &b) in merged.vals.iter().zip(&single.vals) {
            identical += usize::from(a == b);
            let diff = (a as f64 - b as f64).abs();
            max_abs = max_abs.max(diff);
            max_rel = max_rel.max(diff / (b as f64).abs().max(f64::MIN_POSITIVE));
        }
    }
    println!(
        "{what}: same entries {same_pattern}, identical values {identical} of {} ({:.4}), max abs diff {max_abs:.3e}, max rel diff {max_rel:.3e}",
        single.nnz(),
        identical as f64 / single.nnz().max(1) as f64
    );
}
