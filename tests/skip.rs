//! Empty-space skipping in 2D-position mode changes no pixel, skips what it can, and never
//! drops a cell that a sample could colour.

use hsne_volume::dr::walk::WalkRng;
use hsne_volume::mapping::SampleGrid;
use hsne_volume::render::skip::{Occupancy, PositionFootprints};
use hsne_volume::render::{render, Camera, Frame, Mode, RenderSettings};
use hsne_volume::tf::{Bounds, RasterFilter, Shape, TfRaster, TransferFunction, Widget};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Volume;

/// A deterministic value in [0, 1) per index and salt.
fn hash(i: usize, salt: u64) -> f32 {
    WalkRng::new(salt, 0, 0, i as u64, 0).next_f64() as f32
}

/// Per attribute row a 2D position: smooth in space with a few scattered outliers, scaled by
/// `scale` and shifted by `offset`.
fn positions(volume: &Volume, scale: f32, offset: f32) -> Vec<[f32; 2]> {
    let [nx, ny, _] = volume.dims();
    let rows: Vec<usize> = match volume.foreground() {
        Some(f) => f.voxels().iter().map(|&v| v as usize).collect(),
        None => (0..volume.voxel_count()).collect(),
    };
    rows.iter()
        .map(|&v| {
            let (x, y, z) = (v % nx, (v / nx) % ny, v / (nx * ny));
            let mut p = [
                (x as f32 * 0.7 + (y as f32 * 0.3).sin() * 3.0) / nx as f32,
                (y as f32 + z as f32 * 0.5) / ny as f32,
            ];
            if hash(v, 1) < 0.003 {
                p = [hash(v, 2), hash(v, 3)];
            }
            p.map(|c| c * scale + offset)
        })
        .collect()
}

/// A raster painted with two small widgets (most of the embedding transparent), or nothing.
fn raster(points: &[[f32; 2]], painted: bool) -> TfRaster {
    let bounds = Bounds::of_points(points).unwrap();
    let at = |fx: f32, fy: f32| {
        [
            bounds.min[0] + fx * (bounds.max[0] - bounds.min[0]),
            bounds.min[1] + fy * (bounds.max[1] - bounds.min[1]),
        ]
    };
    let widgets = if painted {
        vec![
            Widget::new(
                Shape::Rectangle {
                    min: at(0.2, 0.3),
                    max: at(0.35, 0.45),
                },
                [1.0, 0.2, 0.1],
                0.6,
            ),
            Widget::new(
                Shape::Ellipse {
                    centre: at(0.7, 0.6),
                    radii: [
                        0.08 * (bounds.max[0] - bounds.min[0]),
                        0.05 * (bounds.max[1] - bounds.min[1]),
                    ],
                    rotation_degrees: 30.0,
                },
                [0.1, 0.4, 1.0],
                0.9,
            ),
        ]
    } else {
        Vec::new()
    };
    TfRaster::from_tf(&TransferFunction::new(widgets), bounds, 128, 96).unwrap()
}

fn frame(
    volume: &Volume,
    camera: &Camera,
    positions: &[[f32; 2]],
    raster: &TfRaster,
    filter: RasterFilter,
    skip: Option<&Occupancy>,
    settings: &RenderSettings,
) -> Frame {
    render(
        volume,
        camera,
        &Mode::Position {
            positions,
            raster,
            filter,
            skip,
        },
        settings,
    )
    .unwrap()
}

fn world(volume: &Volume) -> [f32; 3] {
    let (d, s) = (volume.dims(), volume.spacing());
    [0, 1, 2].map(|a| d[a] as f32 * s[a])
}

/// Renders `volume` with and without skipping at several cameras, steps and filters, and
/// checks that the images are the same bytes and that the skipped and composited samples
/// add up to the unskipped frame's. Returns the shares of samples passed over in empty
/// bricks and of samples not interpolated.
fn same_pictures(volume: &Volume, positions: &[[f32; 2]], raster: &TfRaster) -> (f64, f64) {
    let w = world(volume);
    let centre = w.map(|c| c * 0.5);
    let cameras = [
        Camera::orbit(w, 35.0, 25.0, 40.0, 0.9),
        Camera::orbit(w, 125.0, -20.0, 40.0, 0.9),
        Camera::orbit(w, 250.0, 60.0, 40.0, 0.9),
        // Axis-aligned rays (direction components exactly 0), and a camera inside.
        Camera::perspective(
            [-3.0 * w[0], centre[1], centre[2]],
            centre,
            [0.0, 0.0, 1.0],
            30.0,
        ),
        Camera::perspective(
            centre,
            [w[0], w[1] * 0.8, w[2] * 0.6],
            [0.0, 0.0, 1.0],
            80.0,
        ),
    ];
    let grid = SampleGrid::of(volume);
    let footprints = PositionFootprints::new(grid, positions, raster).unwrap();
    let (mut skipped, mut total) = (0u64, 0u64);
    let (mut interpolated, mut interpolated_all) = (0u64, 0u64);
    for filter in [RasterFilter::Nearest, RasterFilter::Bilinear] {
        let occupancy = Occupancy::new(&footprints, raster, filter).unwrap();
        for (c, camera) in cameras.iter().enumerate() {
            for (step, tau) in [(0.5, 1.0), (0.13, 0.95), (3.0, 1.0)] {
                let s = RenderSettings {
                    width: 40,
                    height: 30,
                    step,
                    early_termination: tau,
                    ..Default::default()
                };
                let all = frame(volume, camera, positions, raster, filter, None, &s);
                let some = frame(
                    volume,
                    camera,
                    positions,
                    raster,
                    filter,
                    Some(&occupancy),
                    &s,
                );
                assert_eq!(
                    all.image.as_raw(),
                    some.image.as_raw(),
                    "{filter:?}, camera {c}, step {step}: skipping changed the picture"
                );
                assert_eq!(
                    all.stats.samples,
                    some.stats.samples + some.stats.skipped,
                    "{filter:?}, camera {c}, step {step}"
                );
                assert_eq!(all.stats.terminated_early, some.stats.terminated_early);
                skipped += some.stats.skipped;
                interpolated += some.stats.interpolated;
                total += all.stats.samples;
                interpolated_all += all.stats.interpolated;
            }
        }
    }
    (
        skipped as f64 / total.max(1) as f64,
        1.0 - interpolated as f64 / interpolated_all.max(1) as f64,
    )
}

fn phantom(dims: [usize; 3]) -> Volume {
    generate(&PhantomParams {
        dims,
        channels: 4,
        seed: 5,
    })
    .unwrap()
}

#[test]
fn skipping_changes_no_pixel_and_skips_most_samples_of_a_sparse_tf() {
    let volume = phantom([40, 34, 28]);
    let p = positions(&volume, 1.0, 0.0);
    let (bricks, cells) = same_pictures(&volume, &p, &raster(&p, true));
    eprintln!(
        "sparse TF: {:.1} % of samples passed over in empty bricks, {:.1} % not interpolated",
        100.0 * bricks,
        100.0 * cells
    );
    assert!(cells > 0.3, "only {cells} of samples skipped");
    // Nothing painted: every sample is passed over.
    let empty = raster(&p, false);
    let (bricks, cells) = same_pictures(&volume, &p, &empty);
    assert_eq!(
        (bricks, cells),
        (1.0, 1.0),
        "an empty TF left samples to composite"
    );
}

#[test]
fn skipping_on_a_masked_volume_and_at_extreme_magnitudes_changes_no_pixel() {
    let full = phantom([18, 16, 12]);
    let [nx, ny, _] = full.dims();
    let inside: Vec<bool> = (0..full.voxel_count())
        .map(|v| {
            let (x, y) = (v % nx, (v / nx) % ny);
            (x as f32 - 9.0).powi(2) + (y as f32 - 8.0).powi(2) < 36.0
        })
        .collect();
    let masked = full.with_mask(&inside).unwrap();
    let p = positions(&masked, 1.0, 0.0);
    same_pictures(&masked, &p, &raster(&p, true));
    let volume = phantom([9, 8, 7]);
    for (scale, offset) in [(1e30, 0.0), (1e-30, 0.0), (1.0, 3e4), (1e-3, -1e7)] {
        let p = positions(&volume, scale, offset);
        same_pictures(&volume, &p, &raster(&p, true));
    }
}

#[test]
fn degenerate_grids_and_duplicate_positions_change_no_pixel() {
    for dims in [[1, 1, 1], [5, 1, 4], [1, 6, 1], [2, 2, 2]] {
        let volume = phantom(dims);
        let mut p = positions(&volume, 1.0, 0.0);
        p.push([0.0, 0.0]);
        p.push([1.0, 1.0]);
        let r = raster(&p, true);
        p.truncate(volume.voxel_count());
        same_pictures(&volume, &p, &r);
    }
    // Every voxel at one point of the embedding.
    let volume = phantom([6, 5, 4]);
    let p = vec![[0.5, 0.5]; volume.voxel_count()];
    let r = raster(&[[0.0, 0.0], [1.0, 1.0]], true);
    same_pictures(&volume, &p, &r);
}

/// Brute force: at random points of random cells, a sample whose texels have any opacity lies
/// in an occupied cell.
#[test]
fn no_sample_that_a_texel_colours_lies_in_an_unoccupied_cell() {
    let volume = phantom([16, 13, 11]);
    let p = positions(&volume, 1.0, 0.0);
    let r = raster(&p, true);
    let grid = SampleGrid::of(&volume);
    let footprints = PositionFootprints::new(grid, &p, &r).unwrap();
    let dims = volume.dims();
    for filter in [RasterFilter::Nearest, RasterFilter::Bilinear] {
        let occupancy = Occupancy::new(&footprints, &r, filter).unwrap();
        let (mut coloured, mut occupied) = (0, 0);
        for i in 0..200_000 {
            // Points a little past the grid too: clamped samples take the edge cells.
            let q = [0, 1, 2].map(|a| hash(i, a as u64 + 10) * (dims[a] as f32 + 1.0) - 1.0);
            let ctx = grid.context(q).unwrap();
            let mut e = [0.0f32; 2];
            for (&c, &w) in ctx.corners.iter().zip(&ctx.weights) {
                e[0] += w * p[c as usize][0];
                e[1] += w * p[c as usize][1];
            }
            let visible = r
                .taps(e, filter)
                .is_some_and(|taps| taps.iter().any(|&(t, _)| r.texels[t][3] > 0.0));
            if visible {
                coloured += 1;
                assert!(
                    occupancy.cell(ctx.cell),
                    "{filter:?}: point {q:?} in cell {}",
                    ctx.cell
                );
            }
            occupied += usize::from(occupancy.cell(ctx.cell));
        }
        eprintln!(
            "{filter:?}: {coloured} of 200000 points coloured, {occupied} in occupied cells; \
             {:.1} % of cells and {:.1} % of bricks occupied",
            100.0 * occupancy.occupied_share(),
            100.0 * occupancy.occupied_brick_share()
        );
        assert!(coloured > 1000, "the test TF colours too little to check");
        assert!(occupancy.occupied_share() < 0.9);
    }
}

#[test]
fn mismatched_inputs_are_refused() {
    let volume = phantom([8, 7, 6]);
    let p = positions(&volume, 1.0, 0.0);
    let r = raster(&p, true);
    let footprints = PositionFootprints::new(SampleGrid::of(&volume), &p, &r).unwrap();
    // Another raster geometry than the footprints were made for.
    let other = TfRaster::from_tf(&TransferFunction::new(Vec::new()), r.bounds, 64, 64).unwrap();
    let e = Occupancy::new(&footprints, &other, RasterFilter::Nearest).unwrap_err();
    assert!(e.to_string().contains("raster"), "{e}");
    // An occupancy of another grid.
    let small = phantom([4, 4, 4]);
    let ps = positions(&small, 1.0, 0.0);
    let fs = PositionFootprints::new(SampleGrid::of(&small), &ps, &r).unwrap();
    let o = Occupancy::new(&fs, &r, RasterFilter::Nearest).unwrap();
    let e = render(
        &volume,
        &Camera::orbit(world(&volume), 10.0, 10.0, 40.0, 0.9),
        &Mode::Position {
            positions: &p,
            raster: &r,
            filter: RasterFilter::Nearest,
            skip: Some(&o),
        },
        &RenderSettings {
            width: 8,
            height: 8,
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("occupancy"), "{e}");
}
