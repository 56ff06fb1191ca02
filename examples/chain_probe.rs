//! The influence chain of a cached hierarchy, measured: the shape of each level's areas of
//! influence (row lengths, bytes), how many entries pass the threshold per step, and the
//! chain's time as of commit 3db8848, level by level, and in one pass over every level in
//! brick order, with the strongest landmarks compared.
//! `cargo run --release --no-default-features --example chain_probe -- HIERARCHY.hsne X Y Z
//! LEVEL [BRICKS]`: an unmasked X×Y×Z hierarchy; BRICKS the sides of the brick orders to
//! time, like `4,8,16` (default 8). `PROBE_QUICK=1` chains only the top level alone.
use hsne_volume::dr::cache;
use hsne_volume::dr::hsne::LandmarkLevel;
use hsne_volume::dr::influence::{
    max_influence_landmarks, max_influence_landmarks_in, DEFAULT_THRESHOLD,
};
use hsne_volume::dr::NoProgress;
use rayon::prelude::*;
use std::time::Instant;

#[derive(Default)]
struct Scratch {
    acc: Vec<f32>,
    touched: Vec<u32>,
    row: Vec<(u32, f32)>,
}

fn normalise(row: &mut Vec<(u32, f32)>) {
    let sum: f64 = row.iter().map(|e| e.1 as f64).sum();
    if sum > 0.0 {
        row.iter_mut().for_each(|e| e.1 = (e.1 as f64 / sum) as f32);
    } else {
        row.clear();
    }
}

/// `dr::influence::chain_into` as of commit 3db8848, kept to time the change beside it.
fn chain_before(
    levels: &[LandmarkLevel],
    level: usize,
    threshold: f32,
    voxel: usize,
    s: &mut Scratch,
) {
    let (c, w) = levels[0].influence.row(voxel);
    s.row.clear();
    s.row.extend(c.iter().copied().zip(w.iter().copied()));
    normalise(&mut s.row);
    for next in &levels[1..level] {
        if s.row.is_empty() {
            return;
        }
        if s.acc.len() < next.len() {
            s.acc.resize(next.len(), 0.0);
        }
        let mut theta = threshold;
        for _attempt in 0..4 {
            s.touched.clear();
            for &(l, wl) in s.row.iter().filter(|e| e.1 >= theta) {
                let (ks, iks) = next.influence.row(l as usize);
                for (&k, &ik) in ks.iter().zip(iks) {
                    if s.acc[k as usize] == 0.0 {
                        s.touched.push(k);
                    }
                    s.acc[k as usize] += wl * ik;
                }
            }
            if !s.touched.is_empty() {
                break;
            }
            theta *= 0.1;
        }
        s.row.clear();
        for &k in &s.touched {
            s.row.push((k, std::mem::take(&mut s.acc[k as usize])));
        }
        normalise(&mut s.row);
    }
}

fn quantiles(mut v: Vec<usize>) -> String {
    v.sort_unstable();
    let n = v.len().max(1);
    let mean = v.iter().sum::<usize>() as f64 / n as f64;
    format!(
        "mean {mean:.1} median {} p90 {} p99 {} max {}",
        v.get(n / 2).copied().unwrap_or(0),
        v.get(n * 9 / 10).copied().unwrap_or(0),
        v.get(n * 99 / 100).copied().unwrap_or(0),
        v.last().copied().unwrap_or(0)
    )
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = std::path::PathBuf::from(&args[0]);
    let dims = [1, 2, 3].map(|i| args[i].parse::<usize>().expect("X Y Z"));
    let level: usize = args[4].parse().expect("LEVEL");
    let bricks: Vec<usize> = args
        .get(5)
        .map_or("8", |s| s.as_str())
        .split(',')
        .map(|s| s.parse().expect("BRICKS"))
        .collect();
    let key = path
        .file_stem()
        .and_then(|s| s.to_str())
        .and_then(|s| s.strip_prefix("hierarchy-"))
        .map(|h| u64::from_str_radix(h, 16).expect("hex key"))
        .expect("a hierarchy-KEY.hsne file");
    let h = cache::load(&path, key).expect("hierarchy");
    assert_eq!(h.voxels, dims.iter().product::<usize>(), "X Y Z");
    println!(
        "{} voxels, {} threads",
        h.voxels,
        rayon::current_num_threads()
    );
    for (s, lv) in h.levels.iter().enumerate().take(level) {
        let lens: Vec<usize> = (0..lv.influence.nrows())
            .map(|r| lv.influence.row(r).0.len())
            .collect();
        println!(
            "level {}: {} landmarks; influence rows {} ({:.1} MB): {}",
            s + 1,
            lv.len(),
            lv.influence.nrows(),
            lv.influence.nnz() as f64 * 8e-6,
            quantiles(lens)
        );
    }
    // Per-step passing entries and row lengths on a sample of voxels.
    let sample: Vec<usize> = (0..h.voxels).step_by((h.voxels / 20_000).max(1)).collect();
    let mut passing = vec![Vec::new(); level];
    let mut reached = vec![Vec::new(); level];
    let mut scatter = vec![Vec::new(); level];
    let mut retries = vec![0usize; level];
    for &v in &sample {
        let (c, w) = h.levels[0].influence.row(v);
        let mut row: Vec<(u32, f32)> = c.iter().copied().zip(w.iter().copied()).collect();
        for s in 0..level {
            let sum: f64 = row.iter().map(|e| e.1 as f64).sum();
            row.iter_mut()
                .for_each(|e| e.1 = (e.1 as f64 / sum.max(1e-30)) as f32);
            reached[s].push(row.len());
            if s + 1 == level {
                break;
            }
            let mut theta = DEFAULT_THRESHOLD;
            let mut acc = std::collections::BTreeMap::new();
            let mut work = 0;
            for attempt in 0..4 {
                let pass: Vec<(u32, f32)> = row.iter().copied().filter(|e| e.1 >= theta).collect();
                if attempt == 0 {
                    passing[s].push(pass.len());
                }
                for (l, wl) in pass {
                    let (ks, iks) = h.levels[s + 1].influence.row(l as usize);
                    work += ks.len();
                    for (&k, &ik) in ks.iter().zip(iks) {
                        *acc.entry(k).or_insert(0.0f32) += wl * ik;
                    }
                }
                if !acc.is_empty() {
                    break;
                }
                retries[s] += 1;
                theta *= 0.1;
            }
            scatter[s].push(work);
            row = acc.into_iter().collect();
        }
    }
    for s in 0..level {
        println!(
            "  step to level {}: row {}",
            s + 1,
            quantiles(reached[s].clone())
        );
        if s + 1 < level {
            println!("    passing θ: {}", quantiles(passing[s].clone()));
            println!(
                "    retried at θ/10: {} of {}; products: {}",
                retries[s],
                sample.len(),
                quantiles(scatter[s].clone())
            );
        }
    }
    let clock = Instant::now();
    let before: Vec<Option<u32>> = (0..h.voxels)
        .into_par_iter()
        .map_init(Scratch::default, |s, v| {
            chain_before(&h.levels, level, DEFAULT_THRESHOLD, v, s);
            s.row
                .iter()
                .min_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)))
                .map(|e| e.0)
        })
        .collect();
    println!(
        "chain as of 3db8848 (a branch per product): {:.2} s",
        clock.elapsed().as_secs_f64()
    );
    // Each level chained on its own, as every level's maps did before (with `PROBE_QUICK`,
    // the levels below are taken from the one pass and only its top level is compared).
    let quick = std::env::var("PROBE_QUICK").is_ok();
    let mut alone = Vec::new();
    for s in 1..=level {
        if quick && s < level {
            continue;
        }
        let clock = Instant::now();
        alone.push(max_influence_landmarks(&h.levels, s, DEFAULT_THRESHOLD));
        println!(
            "chain to level {s} alone, voxel order: {:.2} s",
            clock.elapsed().as_secs_f64()
        );
    }
    let same = alone[alone.len() - 1]
        .iter()
        .zip(&before)
        .filter(|(a, b)| a == b)
        .count();
    println!(
        "same strongest landmark as before: {same} of {}",
        before.len()
    );
    for side in bricks {
        let order = brick_order(dims, side);
        let clock = Instant::now();
        let all =
            max_influence_landmarks_in(&h.levels, level, DEFAULT_THRESHOLD, &order, &NoProgress);
        println!(
            "chain to levels 1-{level} in one pass, {side}³ brick order: {:.2} s",
            clock.elapsed().as_secs_f64()
        );
        let skipped = all.len() - alone.len();
        for (s, (a, b)) in all.iter().skip(skipped).zip(&alone).enumerate() {
            let same = a.iter().zip(b).filter(|(x, y)| x == y).count();
            let s = s + skipped + 1;
            println!("  level {s}: same as alone on {same} of {}", a.len());
        }
    }
}

/// Voxel indices brick by brick (x fastest inside a brick, bricks in x, y, z order).
fn brick_order(dims: [usize; 3], b: usize) -> Vec<u32> {
    let [nx, ny, nz] = dims;
    let mut order = Vec::with_capacity(nx * ny * nz);
    for bz in (0..nz).step_by(b) {
        for by in (0..ny).step_by(b) {
            for bx in (0..nx).step_by(b) {
                for z in bz..(bz + b).min(nz) {
                    for y in by..(by + b).min(ny) {
                        for x in bx..(bx + b).min(nx) {
                            order.push((x + nx * (y + ny * z)) as u32);
                        }
                    }
                }
            }
        }
    }
    order
}
