//! What position mode's empty-space skipping costs at a given grid size: the per-level
//! footprints (one pass over the cells) and the per-TF occupancy (what a TF edit recomputes),
//! medians of `RUNS`, on synthetic per-voxel positions (a smooth field with 0.3 % scattered
//! outliers, as a level's max-influence positions are mostly coherent in space) and a raster
//! of the default resolution painted with `WIDGETS` rectangles.
//!
//! `cargo run --release --no-default-features --example skip_probe -- X Y Z [RUNS] [WIDGETS]`
//! (the thesis size is 194 175 175).

use hsne_volume::dr::walk::WalkRng;
use hsne_volume::mapping::SampleGrid;
use hsne_volume::render::skip::{Occupancy, PositionFootprints};
use hsne_volume::tf::raster::DEFAULT_RESOLUTION;
use hsne_volume::tf::{Bounds, RasterFilter, Shape, TfRaster, TransferFunction, Widget};
use hsne_volume::volume::{SpacingUnit, Volume};
use ndarray::Array2;
use std::time::Instant;

/// A deterministic value in [0, 1) per index and salt.
fn hash(i: usize, salt: u64) -> f32 {
    WalkRng::new(salt, 0, 0, i as u64, 0).next_f64() as f32
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs[xs.len() / 2]
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("arguments are numbers"))
        .collect();
    let dims = [args[0], args[1], args[2]];
    let runs = args.get(3).copied().unwrap_or(5).max(1);
    let widgets = args.get(4).copied().unwrap_or(3);
    let n: usize = dims.iter().product();
    // One channel is enough: skipping reads only the grid and the positions.
    let volume = Volume::new(
        dims,
        [1.0; 3],
        SpacingUnit::Unitless,
        vec!["c0".into()],
        Array2::zeros((n, 1)),
        None,
    )
    .expect("a volume");
    let positions: Vec<[f32; 2]> = (0..n)
        .map(|v| {
            let (x, y, z) = (
                v % dims[0],
                (v / dims[0]) % dims[1],
                v / (dims[0] * dims[1]),
            );
            if hash(v, 1) < 0.003 {
                return [hash(v, 2), hash(v, 3)];
            }
            [
                (x as f32 * 0.7 + (y as f32 * 0.1).sin() * 9.0) / dims[0] as f32,
                (y as f32 + z as f32 * 0.5) / dims[1] as f32 / 1.5,
            ]
        })
        .collect();
    let bounds = Bounds::of_points(&positions).expect("positions");
    let span = [bounds.max[0] - bounds.min[0], bounds.max[1] - bounds.min[1]];
    let tf = TransferFunction::new(
        (0..widgets)
            .map(|w| {
                let (fx, fy) = (hash(w, 7) * 0.8, hash(w, 8) * 0.8);
                Widget::new(
                    Shape::Rectangle {
                        min: [bounds.min[0] + fx * span[0], bounds.min[1] + fy * span[1]],
                        max: [
                            bounds.min[0] + (fx + 0.1) * span[0],
                            bounds.min[1] + (fy + 0.1) * span[1],
                        ],
                    },
                    [1.0, 0.5, 0.2],
                    0.7,
                )
            })
            .collect(),
    );
    let raster =
        TfRaster::from_tf(&tf, bounds, DEFAULT_RESOLUTION, DEFAULT_RESOLUTION).expect("raster");
    let grid = SampleGrid::of(&volume);
    let mut footprint_s = Vec::new();
    let mut footprints = None;
    for _ in 0..runs {
        let t = Instant::now();
        footprints = Some(PositionFootprints::new(grid, &positions, &raster).expect("footprints"));
        footprint_s.push(t.elapsed().as_secs_f64());
    }
    let footprints = footprints.expect("at least one run");
    let mut occupancy_s = Vec::new();
    let mut occupancy = None;
    for _ in 0..runs {
        let t = Instant::now();
        occupancy =
            Some(Occupancy::new(&footprints, &raster, RasterFilter::Nearest).expect("occupancy"));
        occupancy_s.push(t.elapsed().as_secs_f64());
    }
    let occupancy = occupancy.expect("at least one run");
    println!(
        "{{\"dims\": {dims:?}, \"cells\": {n}, \"threads\": {}, \"runs\": {runs}, \
         \"raster\": {DEFAULT_RESOLUTION}, \"widgets\": {widgets}, \
         \"footprints_ms_median\": {:.1}, \"occupancy_ms_median\": {:.1}, \
         \"footprints_ms\": {:?}, \"occupancy_ms\": {:?}, \
         \"occupied_cell_share\": {:.4}, \"occupied_brick_share\": {:.4}}}",
        rayon::current_num_threads(),
        1e3 * median(footprint_s.clone()),
        1e3 * median(occupancy_s.clone()),
        footprint_s
            .iter()
            .map(|s| (s * 1e4).round() / 10.0)
            .collect::<Vec<_>>(),
        occupancy_s
            .iter()
            .map(|s| (s * 1e4).round() / 10.0)
            .collect::<Vec<_>>(),
        occupancy.occupied_share(),
        occupancy.occupied_brick_share(),
    );
}
