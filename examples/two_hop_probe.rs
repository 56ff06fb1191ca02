//! Nearest landmarks of a coarse level from the voxels' kNN lists two hops deep, measured: a
//! voxel's candidates are the landmarks its list holds and those its listed voxels' lists
//! hold. Prints, per level, the time for every voxel, the candidates per voxel, the voxels
//! with none, and the agreement with brute force on evenly spaced voxels.
//! `cargo run --release --no-default-features --example two_hop_probe -- HIERARCHY.hsne X Y Z
//! LEVELS [SAMPLE]` (the phantom of X×Y×Z × 26, seed 1, min–max normalised, as
//! `preprocess phantom --dims X,Y,Z` built it; LEVELS like `2,3`).
use hsne_volume::dr::cache;
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Normalisation;
use rayon::prelude::*;
use std::time::Instant;

const NONE: u32 = u32::MAX;

fn sq(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = std::path::PathBuf::from(&args[0]);
    let dims = [1, 2, 3].map(|i| args[i].parse::<usize>().expect("X Y Z"));
    let levels: Vec<usize> = args[4].split(',').map(|s| s.parse().unwrap()).collect();
    let sample_n: usize = args.get(5).map_or(4000, |s| s.parse().unwrap());
    let mut volume = generate(&PhantomParams {
        dims,
        channels: 26,
        seed: 1,
    })
    .expect("phantom");
    volume.normalise(Normalisation::MinMax);
    let key = path
        .file_stem()
        .and_then(|s| s.to_str())
        .and_then(|s| s.strip_prefix("hierarchy-"))
        .map(|h| u64::from_str_radix(h, 16).expect("hex key"))
        .expect("a hierarchy-KEY.hsne file");
    let h = cache::load(&path, key).expect("hierarchy");
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    let n = volume.voxel_count();
    let (k, lists) = (h.knn.k, &h.knn.neighbours);
    println!(
        "{n} voxels, k {k}, {} threads",
        rayon::current_num_threads()
    );
    for level in levels {
        let original = &h.levels[level - 1].original_voxel;
        let row = |v: usize| &attrs[v * d..(v + 1) * d];
        let mut at = vec![NONE; n];
        for (l, &v) in original.iter().enumerate() {
            if at[v as usize] == NONE {
                at[v as usize] = l as u32;
            }
        }
        let clock = Instant::now();
        // Per voxel the landmarks its own list holds (and itself), as a CSR table.
        let per_voxel: Vec<Vec<u32>> = (0..n)
            .into_par_iter()
            .map(|v| {
                let mut own: Vec<u32> = std::iter::once(at[v])
                    .chain(lists[v * k..(v + 1) * k].iter().map(|&u| at[u as usize]))
                    .filter(|&l| l != NONE)
                    .collect();
                own.sort_unstable();
                own.dedup();
                own
            })
            .collect();
        let table_s = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let answers: Vec<(u32, usize)> = (0..n)
            .into_par_iter()
            .map_init(Vec::new, |cands: &mut Vec<u32>, v| {
                cands.clear();
                cands.extend_from_slice(&per_voxel[v]);
                for &u in &lists[v * k..(v + 1) * k] {
                    cands.extend_from_slice(&per_voxel[u as usize]);
                }
                cands.sort_unstable();
                cands.dedup();
                let q = row(v);
                let mut best = (f32::INFINITY, NONE);
                for &l in cands.iter() {
                    let dist = sq(q, row(original[l as usize] as usize));
                    if dist < best.0 {
                        best = (dist, l);
                    }
                }
                (best.1, cands.len())
            })
            .collect();
        let two_hop_s = clock.elapsed().as_secs_f64();
        let one_hop: Vec<u32> = (0..n)
            .into_par_iter()
            .map(|v| {
                let q = row(v);
                let mut best = (f32::INFINITY, NONE);
                for &l in &per_voxel[v] {
                    let dist = sq(q, row(original[l as usize] as usize));
                    if dist < best.0 {
                        best = (dist, l);
                    }
                }
                best.1
            })
            .collect();
        let missing2 = answers.iter().filter(|a| a.0 == NONE).count();
        let missing1 = one_hop.iter().filter(|&&a| a == NONE).count();
        let mut sizes: Vec<usize> = answers.iter().map(|a| a.1).collect();
        sizes.sort_unstable();
        let sample: Vec<usize> = (0..n).step_by((n / sample_n).max(1)).collect();
        let clock = Instant::now();
        let exact: Vec<u32> = sample
            .par_iter()
            .map(|&v| {
                let q = row(v);
                let mut best = (f32::INFINITY, NONE);
                for (l, &lv) in original.iter().enumerate() {
                    let dist = sq(q, row(lv as usize));
                    if dist < best.0 {
                        best = (dist, l as u32);
                    }
                }
                best.1
            })
            .collect();
        let brute_s = clock.elapsed().as_secs_f64() * n as f64 / sample.len() as f64;
        let agree = |a: &dyn Fn(usize) -> u32| {
            let answered: Vec<(usize, u32)> = sample
                .iter()
                .zip(&exact)
                .filter(|(&v, _)| a(v) != NONE)
                .map(|(&v, &e)| (v, e))
                .collect();
            let same = answered.iter().filter(|(v, e)| a(*v) == *e).count();
            (same as f64 / answered.len().max(1) as f64, answered.len())
        };
        let (a2, n2) = agree(&|v| answers[v].0);
        let (a1, n1) = agree(&|v| one_hop[v]);
        println!(
            "level {level}: {} landmarks ({:.2} per list); table {table_s:.2} s",
            original.len(),
            k as f64 * original.len() as f64 / n as f64
        );
        println!(
            "  one hop: no candidate for {missing1} voxels ({:.2} %); agreement {a1:.4} of {n1} \
             answered samples",
            100.0 * missing1 as f64 / n as f64
        );
        println!(
            "  two hops: {two_hop_s:.2} s for every voxel; candidates median {} p1 {} p99 {}; \
             no candidate for {missing2} voxels; agreement {a2:.4} of {n2} answered samples",
            sizes[n / 2],
            sizes[n / 100],
            sizes[n * 99 / 100]
        );
        println!("  brute force over every voxel would take about {brute_s:.0} s");
    }
}
