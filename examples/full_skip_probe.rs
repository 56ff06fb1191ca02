//! What full-data empty-space skipping saves with the cell-exact backend: the same frame
//! rendered twice with one backend (the first frame builds the candidate sets its rays reach,
//! the second reuses them), with skipping and without, beside the exact backend's frame, on
//! the phantom with a synthetic level of every `nth` voxel and a TF that shows `SHOWN` of its
//! classes (opaque colours; every other landmark transparent). Every frame is checked to be
//! the exact backend's, byte for byte.
//!
//! `cargo run --release --no-default-features --example full_skip_probe -- X Y Z [nth]
//! [SHOWN] [W] [H]`

use hsne_volume::dr::NoProgress;
use hsne_volume::mapping::{
    every_nth_voxel, CellExactBackend, CellExactSets, LevelMaps, MapSearch, SampleGrid,
};
use hsne_volume::render::{render, Camera, Mode, RenderSettings};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use std::time::Instant;

fn main() {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().expect("numbers"))
        .collect();
    let get = |i: usize, d: usize| a.get(i).copied().unwrap_or(d);
    let dims = [get(0, 32), get(1, 32), get(2, 32)];
    let (nth, shown, w, h) = (get(3, 7), get(4, 2), get(5, 64), get(6, 48));
    let volume = generate(&PhantomParams {
        dims,
        channels: 26,
        seed: 1,
    })
    .expect("phantom");
    let landmarks = every_nth_voxel(volume.voxel_count(), nth);
    let maps = LevelMaps::build_with(&volume, &landmarks, None, 8, MapSearch::Exact, &NoProgress)
        .expect("maps");
    let labels = volume.labels().expect("the phantom is labelled");
    let mut classes: Vec<u32> = labels.to_vec();
    classes.sort_unstable();
    classes.dedup();
    // The background (the lowest label) is never shown.
    let shown: Vec<u32> = classes.iter().skip(1).take(shown).copied().collect();
    let colours: Vec<[f32; 4]> = landmarks
        .iter()
        .map(
            |&v| match shown.iter().position(|&c| c == labels[v as usize]) {
                Some(i) => [
                    0.3 + 0.3 * (i % 3) as f32,
                    0.5,
                    0.9 - 0.2 * (i % 4) as f32,
                    0.6,
                ],
                None => [0.0; 4],
            },
        )
        .collect();
    let visible = colours.iter().filter(|c| c[3] > 0.0).count();
    println!(
        "{} voxels, {} landmarks ({visible} visible: classes {shown:?} of {}), {w}×{h}, {} threads",
        volume.voxel_count(),
        landmarks.len(),
        classes.len(),
        rayon::current_num_threads()
    );
    let size = dims.map(|d| d as f32);
    let camera = Camera::orbit(size, 35.0, 25.0, 40.0, 0.9);
    let settings = RenderSettings {
        width: w as u32,
        height: h as u32,
        early_termination: 1.0,
        ..Default::default()
    };
    let exact = maps.exact();
    let clock = Instant::now();
    let want = render(
        &volume,
        &camera,
        &Mode::Full {
            backend: &exact,
            colours: &colours,
        },
        &settings,
    )
    .expect("exact frame");
    println!(
        "exact: {:.3} s, {} samples",
        clock.elapsed().as_secs_f64(),
        want.stats.samples
    );
    for skip in [true, false] {
        let sets = CellExactSets::new(volume.grid_voxel_count());
        let backend = CellExactBackend::new(
            &maps.landmarks,
            volume.attributes_slice(),
            SampleGrid::of(&volume),
            &maps.nearest,
            &maps.cell_nearest,
            &sets,
        )
        .expect("backend")
        .with_skipping(skip);
        for frame in 1..=2 {
            let clock = Instant::now();
            let f = render(
                &volume,
                &camera,
                &Mode::Full {
                    backend: &backend,
                    colours: &colours,
                },
                &settings,
            )
            .expect("frame");
            let seconds = clock.elapsed().as_secs_f64();
            assert_eq!(f.image, want.image, "a cell-exact frame differs from exact");
            let lengths = sets.length_stats();
            println!(
                "cell-exact, skipping {skip}, frame {frame}: {seconds:.3} s, {} of {} samples \
                 searched, sets built {} (mean {:.1}, p99 {})",
                f.stats.interpolated, f.stats.samples, lengths.built, lengths.mean, lengths.p99
            );
        }
    }
}
