//! Cell-exact candidate sets on the phantom with a synthetic level of every `nth` voxel: set
//! length and build time per builder setting, against a lower bound on the true set (the
//! distinct exact nearest landmarks of many random points of each cell's hull), and a check
//! that every one of those points finds its answer in the set.
//! `cargo run --release --no-default-features --example cell_exact_probe -- X Y Z nth cells
//! [ROUNDS/REFS/ITERATIONS ...]` (default: the shipped setting).
use hsne_volume::dr::NoProgress;
use hsne_volume::mapping::{
    every_nth_voxel, interpolate, CellContext, CellExactBackend, CellExactParams, CellExactSets,
    LevelMaps, MapSearch, SampleGrid,
};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn parse_setting(s: &str) -> CellExactParams {
    let v: Vec<usize> = s
        .split('/')
        .map(|x| x.parse().expect("ROUNDS/REFS/ITERATIONS"))
        .collect();
    CellExactParams {
        refine_rounds: v[0],
        max_references: v[1],
        certificate_iterations: v[2],
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let a: Vec<usize> = args
        .iter()
        .take(5)
        .map(|s| s.parse().expect("numbers"))
        .collect();
    let get = |i: usize, d: usize| a.get(i).copied().unwrap_or(d);
    let mut settings: Vec<CellExactParams> =
        args.iter().skip(5).map(|s| parse_setting(s)).collect();
    if settings.is_empty() {
        settings.push(CellExactParams::default());
    }
    let dims = [get(0, 24), get(1, 24), get(2, 24)];
    let volume = generate(&PhantomParams {
        dims,
        channels: 26,
        seed: 1,
    })
    .expect("phantom");
    let ids = every_nth_voxel(volume.voxel_count(), get(3, 7));
    let maps =
        LevelMaps::build_with(&volume, &ids, None, 16, MapSearch::Exact, &NoProgress).unwrap();
    let grid = SampleGrid::of(&volume);
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let cells: Vec<[f32; 3]> = (0..get(4, 200))
        .map(|_| [0, 1, 2].map(|ax| rng.random_range(0..dims[ax] - 1) as f32))
        .collect();
    // Lower bound on each true set: the answers at many hull points.
    let mut sample = vec![0.0f32; maps.landmarks.stride()];
    let mut truth: Vec<Vec<u32>> = Vec::new();
    for p in &cells {
        let base = grid.cells.context(*p);
        let mut seen = Vec::new();
        for s in 0..400 {
            let mut ctx: CellContext = base;
            let mut w: [f32; 8] = std::array::from_fn(|_| rng.random::<f32>().powi(4));
            if s < 8 {
                w = std::array::from_fn(|c| (c == s) as u8 as f32);
            }
            let total: f32 = w.iter().sum();
            ctx.weights = w.map(|x| x / total);
            interpolate(attrs, d, &ctx, &mut sample);
            seen.push(maps.landmarks.nearest(&sample).0);
        }
        seen.sort_unstable();
        seen.dedup();
        truth.push(seen);
    }
    let lower = truth.iter().map(Vec::len).sum::<usize>() as f64 / truth.len() as f64;
    println!(
        "{} voxels, {} landmarks, {} cells, answers at 400 hull points: {lower:.1} distinct per cell",
        volume.voxel_count(),
        ids.len(),
        cells.len()
    );
    for params in settings {
        let sets = CellExactSets::with_params(grid.cells.dims().iter().product(), params);
        let backend = CellExactBackend::new(
            &maps.landmarks,
            attrs,
            grid,
            &maps.nearest,
            &maps.cell_nearest,
            &sets,
        )
        .unwrap();
        let clock = Instant::now();
        let mut missing = 0;
        for (p, seen) in cells.iter().zip(&truth) {
            let set = backend.set(grid.cells.context(*p).cell);
            missing += seen
                .iter()
                .filter(|l| set.binary_search(l).is_err())
                .count();
        }
        let st = sets.length_stats();
        println!(
            "{params:?}: mean {:.1} p99 {} max {}, {:.2} ms per set, {missing} answers missing",
            st.mean,
            st.p99,
            st.max,
            1e3 * clock.elapsed().as_secs_f64() / st.built.max(1) as f64
        );
    }
}
