//! Level 1's transition product T¹ = Iᵀ·diag(w)·I with its memory laid out in attribute-space
//! order (issue 19 item 3): the same sums in the same order, so the same bits, with
//! - the accumulator indexed by a locality order of the landmarks (a row's sums land in
//!   nearby slots),
//! - the points' influence rows stored in a locality order of the points,
//! - rows computed in the landmarks' locality order (consecutive rows share points).
//!
//! Each variant is timed beside the product as the hierarchy builds it and checked for the
//! same bits. Loads the hierarchy that `preprocess --dims X,Y,Z --no-embed --cache DIR` left in
//! DIR. Measured at 128³ (2026-12-24): as built 56.4 s; the ordered variants with the same
//! prefetching 86.3–110.1 s, all the same bits: the orders do not pay for their indirection.
//!
//! `cargo run --release --no-default-features --example transition_order_probe -- X Y Z DIR`

use hsne_volume::dr::hsne::{accumulate_product_row, finish_product_row};
use hsne_volume::dr::rptree;
use hsne_volume::dr::sparse::Csr;
use hsne_volume::dr::{cache, HierarchyParams};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;
use rayon::prelude::*;
use std::time::Instant;

/// Asks for the cache lines of `data[at..at + len]`, as the hierarchy's product does.
fn prefetch<T>(data: &[T], at: usize, len: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let end = at.saturating_add(len).min(data.len());
        let mut i = at;
        while i < end {
            // SAFETY: a prefetch of an address inside the slice.
            unsafe { _mm_prefetch(data[i..].as_ptr().cast::<i8>(), _MM_HINT_T0) };
            i += (64 / std::mem::size_of::<T>()).max(1);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (data, at, len);
}

/// Row `l` summed as [`accumulate_product_row`] does, with the sum for landmark `k` at
/// `acc[slot[k]]` and point `d`'s influence row at row `row_of[d]` of `stored`.
#[allow(clippy::too_many_arguments)]
fn accumulate_ordered(
    l: usize,
    by_landmark: &Csr,
    stored: &Csr,
    row_of: &[u32],
    slot: &[u32],
    weights: &[f32],
    acc: &mut [f64],
    touched: &mut Vec<u32>,
) {
    let (points, i_l) = by_landmark.row(l);
    const AHEAD: usize = 8;
    let at = |i: usize| points.get(i).map(|&d| row_of[d as usize] as usize);
    for (i, (&d, &idl)) in points.iter().zip(i_l).enumerate() {
        if let Some(r) = at(i + 2 * AHEAD) {
            prefetch(&stored.row_ptr, r, 2);
        }
        if let Some(r) = at(i + AHEAD) {
            let (lo, hi) = (stored.row_ptr[r], stored.row_ptr[r + 1]);
            prefetch(&stored.cols, lo, hi - lo);
            prefetch(&stored.vals, lo, hi - lo);
        }
        let (ks, iks) = stored.row(row_of[d as usize] as usize);
        let f = idl as f64 * weights[d as usize] as f64;
        for (&k, &idk) in ks.iter().zip(iks) {
            if k as usize == l {
                continue;
            }
            let s = slot[k as usize] as usize;
            if acc[s] == 0.0 {
                touched.push(k);
            }
            acc[s] += f * idk as f64;
        }
    }
}

/// [`finish_product_row`] over the slots.
fn finish_ordered(
    acc: &mut [f64],
    slot: &[u32],
    touched: &mut Vec<u32>,
    prune: f32,
) -> Vec<(u32, f32)> {
    let total: f64 = touched
        .iter()
        .map(|&k| acc[slot[k as usize] as usize])
        .sum();
    let mut row = Vec::new();
    if total > 0.0 {
        for &k in touched.iter() {
            let v = acc[slot[k as usize] as usize] / total;
            if v > prune as f64 {
                row.push((k, v as f32));
            }
        }
    }
    for &k in touched.iter() {
        acc[slot[k as usize] as usize] = 0.0;
    }
    touched.clear();
    let kept: f64 = row.iter().map(|e| e.1 as f64).sum();
    for e in &mut row {
        e.1 = (e.1 as f64 / kept) as f32;
    }
    row.sort_unstable_by_key(|e| e.0);
    row
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    assert!(args.len() == 4, "usage: transition_order_probe X Y Z DIR");
    let dims = [0, 1, 2].map(|i| args[i].parse::<usize>().expect("a number"));
    let dir = std::path::PathBuf::from(&args[3]);
    let mut volume = generate(&PhantomParams {
        dims,
        ..PhantomParams::default()
    })
    .expect("a phantom");
    volume.normalise(Normalisation::MinMax);
    let (attributes, d) = (volume.attributes_slice(), volume.channel_count());
    let (path, key) = cache::hierarchies_in(&dir).expect("a cache")[0].clone();
    let clock = Instant::now();
    let h = cache::load(&path, key).expect("a hierarchy");
    let level = &h.levels[0];
    let (influence, landmarks, n) = (&level.influence, level.len(), h.voxels);
    println!(
        "{n} voxels, {landmarks} landmarks, influence {} entries, T¹ {} entries; loaded in {:.1} s, {} threads",
        influence.nnz(),
        level.transition.nnz(),
        clock.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    // Level 1 is built on the voxels, each of weight 1.
    let weights = vec![1f32; n];
    let prune = HierarchyParams::default().hsne.prune;
    let by_landmark = influence.transpose();

    let clock = Instant::now();
    let plain = Csr::from_row_fn(
        landmarks,
        landmarks,
        || (vec![0f64; landmarks], Vec::new()),
        |(acc, touched), l| {
            accumulate_product_row(l, (influence, &by_landmark), &weights, acc, touched);
            (finish_product_row(acc, touched, prune), ())
        },
    )
    .0;
    println!(
        "as built:              {:7.2} s",
        clock.elapsed().as_secs_f64()
    );
    assert_eq!(
        plain, level.transition,
        "the probe's product is the hierarchy's"
    );

    // Locality orders: random-projection tree leaves over the attributes.
    let clock = Instant::now();
    let landmark_rows: Vec<f32> = level
        .original_voxel
        .iter()
        .flat_map(|&v| {
            attributes[v as usize * d..(v as usize + 1) * d]
                .iter()
                .copied()
        })
        .collect();
    let landmark_order = rptree::leaves(&landmark_rows, d, 64, 1, 0).order;
    let mut slot = vec![0u32; landmarks];
    for (s, &l) in landmark_order.iter().enumerate() {
        slot[l as usize] = s as u32;
    }
    let point_order = rptree::leaves(attributes, d, 64, 1, 0).order;
    let mut row_of = vec![0u32; n];
    for (s, &p) in point_order.iter().enumerate() {
        row_of[p as usize] = s as u32;
    }
    let stored = Csr::from_rows(
        point_order
            .par_iter()
            .map(|&p| {
                let (c, v) = influence.row(p as usize);
                c.iter().copied().zip(v.iter().copied()).collect()
            })
            .collect(),
        landmarks,
    );
    let points_as_stored: Vec<u32> = (0..n as u32).collect();
    let landmarks_as_numbered: Vec<u32> = (0..landmarks as u32).collect();
    println!(
        "orders:                {:7.2} s",
        clock.elapsed().as_secs_f64()
    );

    let run = |name: &str, stored: &Csr, row_of: &[u32], slot: &[u32], rows: &[u32]| {
        let clock = Instant::now();
        let mut out: Vec<(u32, Vec<(u32, f32)>)> = rows
            .par_chunks(4096)
            .flat_map_iter(|chunk| {
                let mut acc = vec![0f64; landmarks];
                let mut touched = Vec::new();
                chunk
                    .iter()
                    .map(|&l| {
                        accumulate_ordered(
                            l as usize,
                            &by_landmark,
                            stored,
                            row_of,
                            slot,
                            &weights,
                            &mut acc,
                            &mut touched,
                        );
                        (l, finish_ordered(&mut acc, slot, &mut touched, prune))
                    })
                    .collect::<Vec<_>>()
            })
            .collect();
        out.sort_unstable_by_key(|r| r.0);
        let m = Csr::from_rows(out.into_iter().map(|r| r.1).collect(), landmarks);
        println!(
            "{name:22} {:7.2} s, same bits: {}",
            clock.elapsed().as_secs_f64(),
            m == plain
        );
    };
    let (same, numbered) = (&points_as_stored, &landmarks_as_numbered);
    run("indirect, no order:", influence, same, numbered, numbered);
    run("slots ordered:", influence, same, &slot, numbered);
    run(
        "both, rows ordered:",
        &stored,
        &row_of,
        &slot,
        &landmark_order,
    );
    run(
        "stored, rows ordered:",
        &stored,
        &row_of,
        numbered,
        &landmark_order,
    );
}
