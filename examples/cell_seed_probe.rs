//! What the per-cell-centre nearest landmarks buy the `cell` backend, against what they cost
//! to build: full-data mode's first maps spend most of their time on them at the thesis size.
//! Per level, on the cached full maps of a hierarchy `preprocess` built: the cell centres as
//! the full maps store them, none at all, the nearest of the corners' answers, and short
//! searches on the search graph (each build timed over the whole grid); then the `cell`
//! backend with each, at each list length, on random samples of the volume against brute
//! force (agreement and µs per query). The samples have no previous sample on a ray, so the
//! agreement is below a rendered frame's.
//! `cargo run --release --no-default-features --example cell_seed_probe -- --cache DIR
//! --levels 3,2,1 [--samples N] [--beams 8,16] DATA...` with `preprocess`'s data arguments.
use clap::Parser;
use hsne_volume::cli::DataArgs;
use hsne_volume::dr::NoProgress;
use hsne_volume::mapping::{
    interpolate, seeded_search, CellBackend, CellContext, CellParams, LandmarkGraph, LandmarkSet,
    LevelMaps, NearestLandmark, SampleGrid,
};
use hsne_volume::pipeline::hierarchy::load_cached_in;
use hsne_volume::pipeline::load_or_build_maps;
use hsne_volume::volume::Volume;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    #[command(flatten)]
    data: DataArgs,
    /// The cache folder with the hierarchy and the levels' full maps.
    #[arg(long)]
    cache: PathBuf,
    /// Levels, e.g. 3,2,1.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    levels: Vec<usize>,
    /// Random samples checked against brute force.
    #[arg(long, default_value_t = 20_000)]
    samples: usize,
    /// The cell backend's list lengths.
    #[arg(long, value_delimiter = ',', default_value = "8,16")]
    beams: Vec<usize>,
    /// Only the maps as stored (with or without cell centres), no other variants.
    #[arg(long)]
    stored_only: bool,
}

/// The context of grid voxel `v`'s cell centre (as the maps build it).
fn centre(grid: &SampleGrid, v: usize) -> Option<CellContext> {
    let [x, y, _] = grid.cells.dims();
    let p = [(v % x) as f32, ((v / x) % y) as f32, (v / (x * y)) as f32];
    grid.cell_centre(grid.cells.context(p.map(|c| c + 0.5)))
}

/// Per cell: the corners' answer when all agree, else `answer(interpolated centre, corners)`.
fn cell_map(
    volume: &Volume,
    landmarks: &LandmarkSet,
    voxel_nearest: &[u32],
    answer: impl Fn(&[f32], [u32; 8]) -> u32 + Sync,
) -> Vec<u32> {
    let grid = SampleGrid::of(volume);
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    let x = volume.dims()[0];
    let mut out = vec![0u32; volume.grid_voxel_count()];
    out.par_chunks_mut(x).enumerate().for_each_init(
        || vec![0.0f32; landmarks.stride()],
        |q, (row, answers)| {
            for (i, a) in answers.iter_mut().enumerate() {
                let Some(ctx) = centre(&grid, row * x + i) else {
                    continue;
                };
                let corners = ctx.corners.map(|c| voxel_nearest[c as usize]);
                if corners.iter().all(|&c| c == corners[0]) {
                    *a = corners[0];
                    continue;
                }
                interpolate(attrs, d, &ctx, q);
                *a = answer(q, corners);
            }
        },
    );
    out
}

fn searched(
    volume: &Volume,
    landmarks: &LandmarkSet,
    graph: &LandmarkGraph,
    voxel_nearest: &[u32],
    beam: usize,
) -> Vec<u32> {
    cell_map(volume, landmarks, voxel_nearest, |q, corners| {
        seeded_search(landmarks, graph, q, corners, beam).unwrap_or(corners[0])
    })
}

fn corners_only(volume: &Volume, landmarks: &LandmarkSet, voxel_nearest: &[u32]) -> Vec<u32> {
    cell_map(volume, landmarks, voxel_nearest, |q, corners| {
        let dist = |l: u32| hsne_volume::mapping::sq_dist(q, landmarks.row(l as usize));
        corners
            .into_iter()
            .min_by(|&a, &b| dist(a).total_cmp(&dist(b)).then(a.cmp(&b)))
            .unwrap_or(0)
    })
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let loaded = load_cached_in(&args.cache)?;
    let volume = args.data.load_for_hierarchy(loaded.hierarchy.knn.k)?;
    println!(
        "{} rows of {} grid voxels × {} channels, {} threads, {} random samples",
        volume.voxel_count(),
        volume.grid_voxel_count(),
        volume.channel_count(),
        rayon::current_num_threads(),
        args.samples
    );
    let grid = SampleGrid::of(&volume);
    let dims = volume.dims();
    // Uniform points in the grid (a fixed LCG), kept where the volume has a sample.
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut points = Vec::new();
    while points.len() < args.samples {
        let p: [f32; 3] = std::array::from_fn(|a| next() * (dims[a].max(2) - 1) as f32);
        if let Some(ctx) = grid.context(p) {
            points.push(ctx);
        }
    }
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    for level in args.levels {
        let clock = Instant::now();
        let maps: LevelMaps = load_or_build_maps(&volume, &loaded, level, &NoProgress)?;
        let lm = &maps.landmarks;
        println!(
            "level {level}: {} landmarks, full maps in {:.1} s",
            lm.len(),
            clock.elapsed().as_secs_f64()
        );
        let stride = lm.stride();
        let mut samples = vec![0.0f32; points.len() * stride];
        for (ctx, s) in points.iter().zip(samples.chunks_exact_mut(stride)) {
            interpolate(attrs, d, ctx, s);
        }
        let clock = Instant::now();
        let exact: Vec<u32> = samples
            .par_chunks_exact(stride)
            .map(|s| lm.nearest(s).0)
            .collect();
        let one_by_one = clock.elapsed().as_secs_f64();
        let clock = Instant::now();
        let batched = lm.nearest_of_many(&samples);
        let batched_s = clock.elapsed().as_secs_f64();
        assert_eq!(batched, exact, "batched brute force gives the same answers");
        println!(
            "  brute force: {one_by_one:.2} s one query at a time, {batched_s:.2} s in batches \
             (the same answers)"
        );
        // The cell centres' own agreement, on every 997th foreground cell.
        let cells: Vec<usize> = (0..volume.grid_voxel_count())
            .step_by(997)
            .filter(|&v| centre(&grid, v).is_some())
            .collect();
        let exact_cells: Vec<u32> = cells
            .par_iter()
            .map(|&v| {
                let mut q = vec![0.0f32; stride];
                interpolate(attrs, d, &centre(&grid, v).unwrap(), &mut q);
                lm.nearest(&q).0
            })
            .collect();
        let stored = maps.has_cell_centres().then(|| maps.cell_nearest.clone());
        let mut variants: Vec<(String, Option<Vec<u32>>, f64)> =
            vec![("stored (full build)".into(), stored, f64::NAN)];
        if !args.stored_only {
            other_variants(&volume, &maps, &mut variants);
        }
        report(
            &variants,
            &args.beams,
            &maps,
            &samples,
            &points,
            &exact,
            &cells,
            &exact_cells,
        )?;
    }
    Ok(())
}

/// Cell centres other than the stored ones, each with its build time: none, the nearest
/// corner answer, and short searches on either graph.
fn other_variants(
    volume: &Volume,
    maps: &LevelMaps,
    variants: &mut Vec<(String, Option<Vec<u32>>, f64)>,
) {
    let lm = &maps.landmarks;
    variants.push(("none".into(), None, 0.0));
    let clock = Instant::now();
    let c = corners_only(volume, lm, &maps.nearest);
    variants.push((
        "nearest corner answer".into(),
        Some(c),
        clock.elapsed().as_secs_f64(),
    ));
    for (name, graph, beams) in [
        ("search graph", &maps.search_graph, &[1, 2, 4, 16][..]),
        ("graph", &maps.graph, &[1, 2, 4][..]),
    ] {
        for &beam in beams {
            let clock = Instant::now();
            let c = searched(volume, lm, graph, &maps.nearest, beam);
            variants.push((
                format!("list {beam} on the {name} ({})", graph.k()),
                Some(c),
                clock.elapsed().as_secs_f64(),
            ));
        }
    }
}

/// One line per variant: its build time, its centres' agreement and the `cell` backend's
/// agreement and µs per query at each list length.
#[allow(clippy::too_many_arguments)]
fn report(
    variants: &[(String, Option<Vec<u32>>, f64)],
    beams: &[usize],
    maps: &LevelMaps,
    samples: &[f32],
    points: &[CellContext],
    exact: &[u32],
    cells: &[usize],
    exact_cells: &[u32],
) -> anyhow::Result<()> {
    let (lm, stride) = (&maps.landmarks, maps.landmarks.stride());
    for (name, cell_nearest, build_s) in variants {
        let centres = cell_nearest.as_ref().map(|c| {
            cells
                .iter()
                .zip(exact_cells)
                .filter(|(&v, &e)| c[v] == e)
                .count() as f64
                / cells.len() as f64
        });
        let mut line = format!("  {name}: build {build_s:.1} s, centres agree {centres:.4?};");
        for &beam in beams {
            let params = CellParams {
                beam,
                ..CellParams::default()
            };
            let backend = CellBackend::new(
                lm,
                &maps.nearest,
                cell_nearest.as_deref(),
                &maps.search_graph,
                params,
            )?;
            let clock = Instant::now();
            let got: Vec<u32> = samples
                .par_chunks_exact(stride)
                .zip(points)
                .map(|(s, ctx)| backend.nearest(s, ctx))
                .collect();
            let us = clock.elapsed().as_secs_f64() * 1e6 / points.len() as f64;
            let agree =
                got.iter().zip(exact).filter(|(a, b)| a == b).count() as f64 / got.len() as f64;
            line += &format!(" list {beam}: {agree:.4} ({us:.2} µs)");
        }
        println!("{line}");
    }
    Ok(())
}
