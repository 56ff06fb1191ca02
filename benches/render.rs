//! Frame time of the CPU renderer on the 64³ × 26 phantom: full-data mode with each NN backend
//! and 2D-position mode. `cargo bench --no-default-features --bench render`
//!
//! The level is SYNTHETIC: every 64th voxel is a landmark (4,096 landmarks, 1.6 % of the
//! voxels, between the sizes of the thesis's levels 2 and 3), with a random 2D embedding. NN
//! query cost depends on the landmarks' number and attributes, not on how they were chosen,
//! and building a real 64³ hierarchy would take minutes. Frames use the thesis's timing
//! setting: empty TF, no early termination, step 0.5; 128×128 pixels (64×64 for the exact
//! backend, whose frames take seconds). Before timing, the setup prints sample agreement of
//! cell and hnsw with exact on the same 64×64 rays, and each backend's stage breakdown.

use criterion::{criterion_group, criterion_main, Criterion};
use hsne_volume::mapping::{every_nth_voxel, CellParams, HnswBackend, HnswParams, LevelMaps};
use hsne_volume::mapping::{NearestLandmark, DEFAULT_GRAPH_K};
use hsne_volume::render::metrics::sample_agreement;
use hsne_volume::render::{render, Camera, Frame, Mode, RenderSettings};
use hsne_volume::tf::{Bounds, RasterFilter, TfRaster, TransferFunction};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Volume;
use rand::{Rng, SeedableRng};
use std::hint::black_box;

fn settings(size: u32, record: bool) -> RenderSettings {
    RenderSettings {
        width: size,
        height: size,
        early_termination: 1.0,
        record_samples: record,
        clip: None,
        ..Default::default()
    }
}

fn camera(volume: &Volume) -> Camera {
    let d = volume.dims().map(|d| d as f32);
    Camera::orbit(d, 35.0, 25.0, 35.0, 0.9)
}

fn full(volume: &Volume, backend: &dyn NearestLandmark, s: &RenderSettings) -> Frame {
    let colours = vec![[0.0f32; 4]; backend.landmark_count()];
    let mode = Mode::Full {
        backend,
        colours: &colours,
    };
    render(volume, &camera(volume), &mode, s).unwrap()
}

fn report(name: &str, f: &Frame) {
    let st = &f.stats;
    let per = |ns: u64| ns as f64 / st.samples.max(1) as f64;
    eprintln!(
        "{name}: {:.3} s wall, {} samples, {:.1} ns/sample CPU (setup {:.1}, interpolation \
         {:.1}, classify {:.1}, compositing {:.1}), {:.0} % interpolated, {} threads",
        st.wall_seconds,
        st.samples,
        st.ns_per_sample(),
        per(st.ray_setup_ns),
        per(st.interpolation_ns),
        per(st.classify_ns),
        per(st.compositing_ns),
        100.0 * st.interpolated as f64 / st.samples.max(1) as f64,
        st.threads,
    );
}

fn frames(c: &mut Criterion) {
    let volume = generate(&PhantomParams {
        dims: [64, 64, 64],
        ..Default::default()
    })
    .unwrap();
    let clock = std::time::Instant::now();
    let maps = LevelMaps::build(
        &volume,
        &every_nth_voxel(volume.voxel_count(), 64),
        None,
        DEFAULT_GRAPH_K,
    )
    .unwrap();
    eprintln!(
        "synthetic level: {} landmarks, maps built in {:.1} s ({:?})",
        maps.landmarks.len(),
        clock.elapsed().as_secs_f64(),
        maps.seconds
    );
    let exact = maps.exact();
    let cell = maps.cell(CellParams::default()).unwrap();
    let clock = std::time::Instant::now();
    let hnsw = HnswBackend::build(&maps.landmarks, HnswParams::default()).unwrap();
    eprintln!("hnsw index: {:.2} s", clock.elapsed().as_secs_f64());

    // Accuracy on the same rays, before timing.
    let reference = full(&volume, &exact, &settings(64, true));
    report("exact 64²", &reference);
    for (name, backend) in [("cell", &cell as &dyn NearestLandmark), ("hnsw", &hnsw)] {
        let f = full(&volume, backend, &settings(64, true));
        let a = sample_agreement(
            reference.samples.as_ref().unwrap(),
            f.samples.as_ref().unwrap(),
        )
        .unwrap();
        report(&format!("{name} 64²"), &f);
        eprintln!("{name}: sample agreement with exact {:.4}", a.share());
    }

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let embedding: Vec<[f32; 2]> = (0..maps.landmarks.len())
        .map(|_| [rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0)])
        .collect();
    let positions = maps.positions(&embedding, Default::default()).unwrap();
    let raster = TfRaster::from_tf(
        &TransferFunction::default(),
        Bounds::of_points(&embedding).unwrap(),
        512,
        512,
    )
    .unwrap();
    let position = Mode::Position {
        positions: &positions,
        raster: &raster,
        filter: RasterFilter::Nearest,
        skip: None,
    };
    let s128 = settings(128, false);
    report("cell 128²", &full(&volume, &cell, &s128));
    report("hnsw 128²", &full(&volume, &hnsw, &s128));
    report(
        "position 128²",
        &render(&volume, &camera(&volume), &position, &s128).unwrap(),
    );

    let mut group = c.benchmark_group("render_64cubed");
    group.sample_size(10);
    group.bench_function("full_exact_64x64", |b| {
        b.iter(|| black_box(full(&volume, &exact, &settings(64, false))))
    });
    group.bench_function("full_cell_128x128", |b| {
        b.iter(|| black_box(full(&volume, &cell, &s128)))
    });
    group.bench_function("full_hnsw_128x128", |b| {
        b.iter(|| black_box(full(&volume, &hnsw, &s128)))
    });
    group.bench_function("position_128x128", |b| {
        b.iter(|| black_box(render(&volume, &camera(&volume), &position, &s128).unwrap()))
    });
    group.finish();
}

criterion_group!(benches, frames);
criterion_main!(benches);
