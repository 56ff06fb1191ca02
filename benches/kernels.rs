//! The hot kernels, one query each, so that a regression shows up in review:
//! `cargo bench --no-default-features --bench kernels`.
//!
//! - `trilinear_fetch`: corners, weights and the D = 26 interpolated attributes of one sample
//!   in the 32³ × 26 phantom;
//! - `nn_query/{exact,cell,hnsw}`: the nearest landmark of one interpolated sample, over a
//!   synthetic level of 2,048 landmarks (every 16th voxel of the 32³ phantom; query cost
//!   depends on the landmarks' number and attributes, not on how they were chosen);
//! - `random_walks_1000x15`: 1,000 random walks of 15 steps on a row-stochastic matrix with
//!   90 entries per row over 32,768 points (scale 0's shape at k = 90), the landmark
//!   selection's inner loop.
//!
//! One t-SNE iteration is `benches/tsne.rs`.

use criterion::{criterion_group, criterion_main, Criterion};
use hsne_volume::dr::sparse::Csr;
use hsne_volume::dr::walk::{Sampler, WalkRng};
use hsne_volume::mapping::{
    every_nth_voxel, interpolate, padded_len, CellContext, CellParams, HnswBackend, HnswParams,
    LevelMaps, NearestLandmark, VoxelGrid, DEFAULT_GRAPH_K,
};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use rand::{Rng, SeedableRng};
use std::hint::black_box;

fn kernels(c: &mut Criterion) {
    let volume = generate(&PhantomParams {
        dims: [32, 32, 32],
        ..Default::default()
    })
    .unwrap();
    let d = volume.channel_count();
    let grid = VoxelGrid::new(volume.dims());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    // Sample points inside the grid, away from voxel centres.
    let points: Vec<[f32; 3]> = (0..1024)
        .map(|_| std::array::from_fn(|_| rng.random_range(0.0f32..31.0)))
        .collect();
    let stride = padded_len(d);
    let mut group = c.benchmark_group("kernels");
    let mut i = 0usize;
    let mut out = vec![0.0f32; stride];
    group.bench_function("trilinear_fetch", |b| {
        b.iter(|| {
            let p = points[i % points.len()];
            i += 1;
            let ctx = grid.context(black_box(p));
            interpolate(volume.attributes_slice(), d, &ctx, &mut out);
            black_box(&out);
        })
    });

    let maps = LevelMaps::build(
        &volume,
        &every_nth_voxel(volume.voxel_count(), 16),
        None,
        DEFAULT_GRAPH_K,
    )
    .unwrap();
    let samples: Vec<(Vec<f32>, CellContext)> = points
        .iter()
        .map(|&p| {
            let ctx = grid.context(p);
            let mut s = vec![0.0f32; stride];
            interpolate(volume.attributes_slice(), d, &ctx, &mut s);
            (s, ctx)
        })
        .collect();
    let exact = maps.exact();
    let cell = maps.cell(CellParams::default()).unwrap();
    // What a full-data sample costs the cell search along rays (consecutive samples 0.5
    // voxels apart, the previous sample's landmark as a candidate): the GPU budget's inputs.
    let mut ray_samples = Vec::new();
    let mut ray_ctxs = Vec::new();
    let mut total = hsne_volume::mapping::SearchCost::default();
    for _ in 0..64 {
        let o: [f32; 3] = std::array::from_fn(|_| rng.random_range(2.0f32..29.0));
        let dir: [f32; 3] = std::array::from_fn(|_| rng.random_range(-1.0f32..1.0));
        let len = dir.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-3);
        ray_samples.clear();
        ray_ctxs.clear();
        for k in 0..60 {
            let p: [f32; 3] =
                std::array::from_fn(|a| (o[a] + dir[a] / len * 0.5 * k as f32).clamp(0.0, 31.0));
            let ctx = grid.context(p);
            let mut s = vec![0.0f32; stride];
            interpolate(volume.attributes_slice(), d, &ctx, &mut s);
            ray_samples.extend(s);
            ray_ctxs.push(ctx);
        }
        let (_, cost) = cell.search_cost(&ray_samples, &ray_ctxs);
        total.searches += cost.searches;
        total.shortcut += cost.shortcut;
        total.distances += cost.distances;
        total.expansions += cost.expansions;
    }
    eprintln!(
        "cell search along 64 rays × 60 samples ({} landmarks, D = {d}): {:.1} % shortcut, \
         {:.1} distances and {:.1} expansions per searched sample",
        maps.landmarks.len(),
        100.0 * total.shortcut as f64 / total.searches as f64,
        total.distances_per_search(),
        total.expansions_per_search()
    );
    let hnsw = HnswBackend::build(&maps.landmarks, HnswParams::default()).unwrap();
    for (name, backend) in [
        ("nn_query/exact", &exact as &dyn NearestLandmark),
        ("nn_query/cell", &cell),
        ("nn_query/hnsw", &hnsw),
    ] {
        let mut i = 0usize;
        group.bench_function(name, |b| {
            b.iter(|| {
                let (s, ctx) = &samples[i % samples.len()];
                i += 1;
                black_box(backend.nearest(black_box(s), ctx))
            })
        });
    }

    let n = 32_768usize;
    let rows: Vec<Vec<(u32, f32)>> = (0..n)
        .map(|r| {
            let mut row: Vec<(u32, f32)> = (0..90)
                .map(|_| (rng.random_range(0..n as u32), rng.random_range(0.1f32..1.0)))
                .filter(|&(c, _)| c as usize != r)
                .collect();
            let s: f32 = row.iter().map(|e| e.1).sum();
            row.iter_mut().for_each(|e| e.1 /= s);
            row
        })
        .collect();
    let t = Csr::from_rows(rows, n);
    let sampler = Sampler::new(&t);
    let mut batch = 0u64;
    group.bench_function("random_walks_1000x15", |b| {
        b.iter(|| {
            batch += 1;
            let mut ends = 0usize;
            for w in 0..1000u64 {
                let mut rng = WalkRng::new(1, 0, 0, w % n as u64, batch);
                let mut at = (w as usize * 31) % n;
                for _ in 0..15 {
                    match sampler.step(at, &mut rng) {
                        Some(next) => at = next,
                        None => break,
                    }
                }
                ends += at;
            }
            black_box(ends)
        })
    });
    group.finish();
}

criterion_group!(benches, kernels);
criterion_main!(benches);
