//! The CPU reference renderer: hand-computed pixels, extremes, backend agreement, determinism,
//! metrics and bad input.

mod common;

use hsne_volume::dr::NoProgress;
use hsne_volume::mapping::{
    every_nth_voxel, CellContext, CellParams, ExactBackend, HnswBackend, HnswParams, LevelMaps,
    NearestLandmark, UsearchBackend,
};
use hsne_volume::render::metrics::{
    differing_pixel_share, ground_truth, psnr, sample_agreement, save_png,
};
use hsne_volume::render::{render, Camera, Frame, Mode, Projection, RenderError, RenderSettings};
use hsne_volume::tf::labels::LabelTf;
use hsne_volume::tf::{Bounds, RasterFilter, Rgba, Shape, TfRaster, TransferFunction, Widget};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::{SpacingUnit, Volume};
use ndarray::Array2;

const RED: [f32; 3] = [1.0, 0.0, 0.0];
const BLUE: [f32; 3] = [0.0, 0.0, 1.0];

/// X×Y×Z voxels, two channels: voxels with x < X/2 are class A = (1, 0), the rest class B =
/// (0, 1). Labels 0 and 1.
fn two_class(dims: [usize; 3], spacing: [f32; 3]) -> Volume {
    let n = dims[0] * dims[1] * dims[2];
    let mut a = Array2::zeros((n, 2));
    let mut labels = vec![0u32; n];
    for v in 0..n {
        let b = (v % dims[0]) >= dims[0] / 2;
        a[[v, b as usize]] = 1.0;
        labels[v] = b as u32;
    }
    Volume::new(
        dims,
        spacing,
        SpacingUnit::Unitless,
        vec!["a".into(), "b".into()],
        a,
        Some(labels),
    )
    .unwrap()
}

/// Parallel rays along +x through the middle of the box, one per voxel column for an
/// `ny`×`nz`-voxel cross-section at unit spacing.
fn along_x(volume: &Volume, eye_x: f32) -> Camera {
    let d = volume.dims();
    let s = volume.spacing();
    let (cy, cz) = (d[1] as f32 * s[1] / 2.0, d[2] as f32 * s[2] / 2.0);
    Camera {
        eye: [eye_x, cy, cz],
        target: [eye_x + 1.0, cy, cz],
        up: [0.0, 0.0, 1.0],
        projection: Projection::Orthographic {
            height: d[2] as f32 * s[2],
        },
    }
}

/// A full-mode frame that must render.
fn full(
    volume: &Volume,
    camera: &Camera,
    backend: &dyn NearestLandmark,
    colours: &[Rgba],
    s: &RenderSettings,
) -> Frame {
    render(volume, camera, &Mode::Full { backend, colours }, s).unwrap()
}

fn settings(width: u32, height: u32) -> RenderSettings {
    RenderSettings {
        width,
        height,
        ..Default::default()
    }
}

fn rgba(c: [f32; 3], a: f32) -> Rgba {
    [c[0], c[1], c[2], a]
}

/// The two-class level: landmark 0 = voxel 0 (class A), landmark 1 = last voxel (class B).
fn two_class_maps(volume: &Volume) -> LevelMaps {
    let last = volume.voxel_count() as u32 - 1;
    LevelMaps::build(volume, &[0, last], None, 4).unwrap()
}

/// Expected 8-bit colour of a ray through `na` samples of colour `ca`/opacity `aa`, then `nb`
/// of `cb`/`ab`, at step `step`, over background `bg`.
fn expected(runs: &[(usize, [f32; 3], f32)], step: f64, bg: [f32; 3]) -> [u8; 3] {
    let mut c = [0.0f64; 3];
    let mut a = 0.0f64;
    for &(n, col, op) in runs {
        let ai = 1.0 - (1.0 - op as f64).powf(step);
        for _ in 0..n {
            for k in 0..3 {
                c[k] += (1.0 - a) * ai * col[k] as f64;
            }
            a += (1.0 - a) * ai;
        }
    }
    std::array::from_fn(|k| {
        ((c[k] + (1.0 - a) * bg[k] as f64).clamp(0.0, 1.0) * 255.0).round() as u8
    })
}

fn assert_close(px: [u8; 3], want: [u8; 3]) {
    for k in 0..3 {
        assert!(
            px[k].abs_diff(want[k]) <= 1,
            "pixel {px:?}, expected {want:?}"
        );
    }
}

#[test]
fn sharp_boundary_matches_hand_computed_colours_in_every_mode() {
    let volume = two_class([8, 3, 3], [1.0; 3]);
    let maps = two_class_maps(&volume);
    let colours = [rgba(RED, 0.3), rgba(BLUE, 0.6)];
    let embedding = [[0.0, 0.0], [1.0, 1.0]];
    // Step 0.5: 16 samples at x = -0.25, 0.25, …, 7.25. Up to x = 3.25 the trilinear sample
    // is nearer class A, from 3.75 on nearer B: 8 red samples, then 8 blue.
    let want = expected(&[(8, RED, 0.3), (8, BLUE, 0.6)], 0.5, [0.0; 3]);
    let camera = along_x(&volume, -2.0);
    let mut s = settings(3, 3);
    s.early_termination = 1.0;
    s.record_samples = true;
    let exact = maps.exact();
    let cell = maps.cell(CellParams::default()).unwrap();
    let hnsw = HnswBackend::build(&maps.landmarks, HnswParams::default()).unwrap();
    let usearch = UsearchBackend::build(&maps.landmarks, HnswParams::default()).unwrap();
    let backends: [&dyn NearestLandmark; 4] = [&exact, &cell, &hnsw, &usearch];
    for backend in backends {
        let f = full(&volume, &camera, backend, &colours, &s);
        assert_eq!(f.stats.rays_hit, 9);
        assert_eq!(f.stats.samples, 9 * 16, "{}", backend.name());
        for px in f.image.pixels() {
            assert_close(px.0, want);
        }
        let ids = f.samples.unwrap();
        let mut ray = vec![0u32; 8];
        ray.extend([1u32; 8]);
        assert_eq!(ids.pixel(4), &ray[..], "{}", backend.name());
    }
    // Position mode with a raster red on the A half, blue on the B half of the embedding.
    let tf = TransferFunction::new(vec![
        Widget::new(
            Shape::Rectangle {
                min: [0.0, 0.0],
                max: [0.5, 0.5],
            },
            RED,
            0.3,
        ),
        Widget::new(
            Shape::Rectangle {
                min: [0.5, 0.5],
                max: [1.0, 1.0],
            },
            BLUE,
            0.6,
        ),
    ]);
    let raster = TfRaster::from_tf(&tf, Bounds::of_points(&embedding).unwrap(), 64, 64).unwrap();
    let positions = maps.positions(&embedding, Default::default()).unwrap();
    let mode = Mode::Position {
        positions: &positions,
        raster: &raster,
        filter: RasterFilter::Nearest,
        skip: None,
    };
    let f = render(&volume, &camera, &mode, &s).unwrap();
    for px in f.image.pixels() {
        assert_close(px.0, want);
    }
    // Ground truth: nearest voxel x = round(sample): -0.25..3.25 → voxels 0..3 (A).
    let label_tf = LabelTf {
        colours: colours.to_vec(),
        sparse: Default::default(),
    };
    let f = ground_truth(&volume, &camera, &label_tf, &s).unwrap();
    for px in f.image.pixels() {
        assert_close(px.0, want);
    }
    // A white background shows through what the volume leaves.
    s.background = [1.0; 3];
    let f = full(&volume, &camera, &exact, &colours, &s);
    assert_close(
        f.image.get_pixel(1, 1).0,
        expected(&[(8, RED, 0.3), (8, BLUE, 0.6)], 0.5, [1.0; 3]),
    );
}

#[test]
fn tiny_and_huge_steps() {
    let volume = two_class([8, 1, 1], [1.0; 3]);
    let maps = LevelMaps::build(&volume, &[0], None, 4).unwrap();
    let colours = [rgba(RED, 0.2)];
    let exact = maps.exact();
    let mode = Mode::Full {
        backend: &exact,
        colours: &colours,
    };
    let camera = along_x(&volume, -1.0);
    // Opacity correction makes the result independent of the step: 8 voxels of α = 0.2.
    let want = expected(&[(1, RED, 0.2)], 8.0, [0.0; 3]);
    for step in [0.5, 1e-3] {
        let mut s = settings(1, 1);
        s.step = step;
        s.early_termination = 1.0;
        let f = render(&volume, &camera, &mode, &s).unwrap();
        assert_eq!(f.stats.samples, (8.0 / step).round() as u64);
        assert_close(f.image.get_pixel(0, 0).0, want);
    }
    // A step longer than twice the path takes no sample; between once and twice, one.
    for (step, samples) in [(100.0, 0), (10.0, 1)] {
        let mut s = settings(2, 2);
        s.step = step;
        let f = render(&volume, &camera, &mode, &s).unwrap();
        assert_eq!(f.stats.samples, samples * f.stats.rays_hit);
    }
}

#[test]
fn opacity_zero_one_and_empty_or_full_tf() {
    let volume = two_class([8, 3, 3], [1.0; 3]);
    let maps = two_class_maps(&volume);
    let exact = maps.exact();
    let camera = along_x(&volume, -2.0);
    let s = settings(3, 3);
    let run = |colours: &[Rgba], s: &RenderSettings| full(&volume, &camera, &exact, colours, s);
    // Opacity 0 (and the empty TF): the background, every sample visited.
    let empty = TransferFunction::default().landmark_colours(&[[0.0, 0.0], [1.0, 1.0]]);
    for colours in [vec![rgba(RED, 0.0), rgba(BLUE, 0.0)], empty] {
        let mut s = s;
        s.background = [0.2, 0.4, 0.6];
        let f = run(&colours, &s);
        assert_eq!(f.stats.samples, 9 * 16);
        assert_eq!(f.stats.terminated_early, 0);
        assert!(f.image.pixels().all(|p| p.0 == [51, 102, 153]));
    }
    // Opacity 1: the first sample decides, and the ray stops there.
    let f = run(&[rgba(RED, 1.0), rgba(BLUE, 1.0)], &s);
    assert!(f.image.pixels().all(|p| p.0 == [255, 0, 0]));
    assert_eq!(f.stats.samples, 9);
    assert_eq!(f.stats.terminated_early, 9);
    // Early termination 1.0 disables stopping even at full opacity.
    let mut no_stop = s;
    no_stop.early_termination = 1.0;
    let f = run(&[rgba(RED, 1.0), rgba(BLUE, 1.0)], &no_stop);
    assert_eq!(f.stats.samples, 9 * 16);
    assert!(f.image.pixels().all(|p| p.0 == [255, 0, 0]));
    // A TF covering the whole embedding colours every landmark.
    let all = TransferFunction::new(vec![Widget::new(
        Shape::Rectangle {
            min: [-1.0, -1.0],
            max: [2.0, 2.0],
        },
        [0.0, 1.0, 0.0],
        0.5,
    )]);
    let f = run(&all.landmark_colours(&[[0.0, 0.0], [1.0, 1.0]]), &s);
    assert_close(
        f.image.get_pixel(0, 0).0,
        expected(&[(16, [0.0, 1.0, 0.0], 0.5)], 0.5, [0.0; 3]),
    );
}

#[test]
fn camera_inside_the_volume_and_looking_away() {
    let volume = two_class([8, 3, 3], [1.0; 3]);
    let maps = two_class_maps(&volume);
    let exact = maps.exact();
    let colours = [rgba(RED, 0.3), rgba(BLUE, 0.6)];
    let mode = Mode::Full {
        backend: &exact,
        colours: &colours,
    };
    let mut s = settings(3, 3);
    s.early_termination = 1.0;
    // Eye at world x = 4 (voxel coordinate 3.5): rays start there, through the B half only:
    // samples at 3.75 … 7.25, eight of them, all blue.
    let f = render(&volume, &along_x(&volume, 4.0), &mode, &s).unwrap();
    assert_eq!(f.stats.samples, 9 * 8);
    assert_close(
        f.image.get_pixel(1, 1).0,
        expected(&[(8, BLUE, 0.6)], 0.5, [0.0; 3]),
    );
    // A perspective camera inside sees the volume all around.
    let inside = Camera::perspective([4.0, 1.5, 1.5], [8.0, 1.5, 1.5], [0.0, 0.0, 1.0], 90.0);
    let f = render(&volume, &inside, &mode, &settings(9, 9)).unwrap();
    assert_eq!(f.stats.rays_hit, 81);
    // Looking away: nothing is hit.
    let away = Camera::perspective([-5.0, 1.5, 1.5], [-10.0, 1.5, 1.5], [0.0, 0.0, 1.0], 40.0);
    let f = render(&volume, &away, &mode, &settings(9, 9)).unwrap();
    assert_eq!(f.stats.rays_hit, 0);
    assert!(f.image.pixels().all(|p| p.0 == [0, 0, 0]));
}

#[test]
fn one_voxel_thin_volumes_and_one_landmark() {
    for dims in [[1, 1, 1], [1, 5, 4], [6, 1, 3]] {
        let volume = two_class(dims, [1.0; 3]);
        let maps = LevelMaps::build(&volume, &[0], None, 8).unwrap();
        assert_eq!(maps.graph.k(), 0);
        let cell = maps.cell(CellParams::default()).unwrap();
        let colours = [rgba(RED, 0.5)];
        let size = [dims[0] as f32, dims[1] as f32, dims[2] as f32];
        let mut s = settings(8, 8);
        s.record_samples = true;
        for (az, el) in [(0.0, 0.0), (90.0, 0.0), (30.0, 60.0), (0.0, 90.0)] {
            let camera = Camera::orbit(size, az, el, 40.0, 0.9);
            let f = full(&volume, &camera, &cell, &colours, &s);
            assert!(f.stats.rays_hit > 0, "{dims:?} {az} {el}");
            let c = f.image.get_pixel(4, 4).0;
            assert!(
                c[0] > 0 && c[1] == 0 && c[2] == 0,
                "{dims:?} {az} {el}: {c:?}"
            );
            assert!(f.samples.unwrap().ids.iter().all(|&l| l == 0));
        }
        // Along the thin axis a ray crosses exactly one voxel: 2 samples at step 0.5.
        if dims[0] == 1 {
            let mut s1 = settings(1, 1);
            s1.early_termination = 1.0;
            let f = full(&volume, &along_x(&volume, -1.0), &cell, &colours, &s1);
            assert_eq!(f.stats.samples, 2);
            assert_close(
                f.image.get_pixel(0, 0).0,
                expected(&[(2, RED, 0.5)], 0.5, [0.0; 3]),
            );
        }
    }
}

#[test]
fn anisotropic_spacing_stretches_the_box() {
    for (sz, rows) in [(1.0, 4), (2.0, 8)] {
        let volume = two_class([4, 4, 4], [1.0, 1.0, sz]);
        let maps = LevelMaps::build(&volume, &[0], None, 1).unwrap();
        let exact = maps.exact();
        let colours = [rgba(RED, 0.5)];
        let camera = Camera {
            eye: [-1.0, 2.0, 2.0 * sz],
            target: [0.0, 2.0, 2.0 * sz],
            up: [0.0, 0.0, 1.0],
            projection: Projection::Orthographic { height: 8.0 },
        };
        let mut s = settings(8, 8);
        s.early_termination = 1.0;
        let f = full(&volume, &camera, &exact, &colours, &s);
        // 4 columns (y spans 4 of 8 world units) × `rows` rows hit; each ray crosses 4 voxels.
        assert_eq!(f.stats.rays_hit, 4 * rows);
        assert_eq!(f.stats.samples, 4 * rows * 8);
    }
}

#[test]
fn one_pixel_and_4096_square_images() {
    let volume = two_class([2, 2, 2], [1.0; 3]);
    let maps = two_class_maps(&volume);
    let cell = maps.cell(CellParams::default()).unwrap();
    let colours = [rgba(RED, 0.5), rgba(BLUE, 0.5)];
    let mode = Mode::Full {
        backend: &cell,
        colours: &colours,
    };
    let f = render(
        &volume,
        &Camera::orbit([2.0; 3], 20.0, 30.0, 30.0, 0.9),
        &mode,
        &settings(1, 1),
    )
    .unwrap();
    assert_eq!(f.image.dimensions(), (1, 1));
    assert_ne!(f.image.get_pixel(0, 0).0, [0, 0, 0]);
    // Far away, the volume covers a small part of a 4096² image.
    let far = Camera::orbit([2.0; 3], 20.0, 30.0, 30.0, 0.05);
    let f = render(&volume, &far, &mode, &settings(4096, 4096)).unwrap();
    assert_eq!(f.image.dimensions(), (4096, 4096));
    assert_eq!(f.stats.rays, 4096 * 4096);
    assert!(f.stats.rays_hit > 1000 && f.stats.rays_hit < 4096 * 4096 / 50);
    assert_ne!(f.image.get_pixel(2048, 2048).0, [0, 0, 0]);
    assert_eq!(f.image.get_pixel(0, 0).0, [0, 0, 0]);
}

/// The phantom at 16³ with a synthetic level of every 7th voxel (no hierarchy needed to test
/// the searches).
fn phantom_level() -> (Volume, LevelMaps) {
    let volume = generate(&PhantomParams {
        dims: [16, 16, 16],
        channels: 26,
        seed: 1,
    })
    .unwrap();
    let maps =
        LevelMaps::build(&volume, &every_nth_voxel(volume.voxel_count(), 7), None, 12).unwrap();
    (volume, maps)
}

#[test]
fn cell_is_exact_at_voxel_centres() {
    let (volume, maps) = phantom_level();
    let exact = maps.exact();
    let stride = maps.landmarks.stride();
    let d = volume.channel_count();
    let mut q = vec![0.0; stride];
    for params in [
        CellParams::default(),
        CellParams {
            uniform_shortcut: false,
            ray_candidate: false,
            beam: 1,
        },
    ] {
        let cell = maps.cell(params).unwrap();
        for v in 0..volume.voxel_count() {
            // The cell of a voxel centre: weight 1 on the voxel, its neighbours around it.
            let mut ctx = CellContext::default();
            for c in 0..8 {
                ctx.corners[c] = ((v + c * 37) % volume.voxel_count()) as u32;
            }
            ctx.corners[0] = v as u32;
            ctx.weights[0] = 1.0;
            q[..d].copy_from_slice(&volume.attributes_slice()[v * d..(v + 1) * d]);
            let e = exact.nearest(&q, &ctx);
            assert_eq!(e, maps.nearest[v]);
            assert_eq!(cell.nearest(&q, &ctx), e, "voxel {v} {params:?}");
        }
    }
}

/// The counted search answers as the plain one does, and its counts add up.
#[test]
fn cell_search_cost_counts_the_same_search() {
    let (volume, maps) = phantom_level();
    let cell = maps.cell(CellParams::default()).unwrap();
    let grid = hsne_volume::mapping::VoxelGrid::new(volume.dims());
    let (stride, d) = (maps.landmarks.stride(), volume.channel_count());
    // One ray through the middle, 0.5 voxels per sample.
    let dims = volume.dims().map(|x| x as f32 - 1.0);
    let (mut samples, mut ctxs) = (Vec::new(), Vec::new());
    for k in 0..40 {
        let t = k as f32 / 39.0;
        let p = [dims[0] * t, dims[1] * 0.5 + 0.3, dims[2] * (1.0 - t) + 0.2];
        let ctx = grid.context(p);
        let mut q = vec![0.0; stride];
        hsne_volume::mapping::interpolate(volume.attributes_slice(), d, &ctx, &mut q);
        samples.extend(q);
        ctxs.push(ctx);
    }
    let (ids, cost) = cell.search_cost(&samples, &ctxs);
    let mut plain = vec![0u32; ctxs.len()];
    cell.nearest_batch(&samples, &ctxs, &mut plain, None);
    assert_eq!(ids, plain);
    assert_eq!(cost.searches, 40);
    assert!(cost.shortcut <= cost.searches);
    let searched = cost.searches - cost.shortcut;
    // Each searched sample measures at least one candidate and expands at least one entry.
    assert!(
        cost.distances >= searched && cost.expansions >= searched,
        "{cost:?}"
    );
}

fn phantom_frame(
    volume: &Volume,
    backend: &dyn NearestLandmark,
    colours: &[Rgba],
    size: u32,
) -> Frame {
    let d = volume.dims();
    let camera = Camera::orbit(
        [d[0] as f32, d[1] as f32, d[2] as f32],
        35.0,
        25.0,
        35.0,
        0.9,
    );
    let mut s = settings(size, size);
    s.early_termination = 1.0;
    s.record_samples = true;
    render(volume, &camera, &Mode::Full { backend, colours }, &s).unwrap()
}

#[test]
fn backends_agree_on_the_phantom() {
    let (volume, maps) = phantom_level();
    let colours = LabelTf::phantom()
        .landmark_colours(volume.labels().unwrap(), maps.landmarks.original_voxel())
        .unwrap();
    let exact = maps.exact();
    let reference = phantom_frame(&volume, &exact, &colours, 48);
    let ref_ids = reference.samples.as_ref().unwrap();
    let hnsw = HnswBackend::build(&maps.landmarks, HnswParams::default()).unwrap();
    let mut shares = Vec::new();
    for params in [
        CellParams::default(),
        CellParams {
            beam: 16,
            ..Default::default()
        },
        CellParams {
            uniform_shortcut: false,
            ray_candidate: false,
            beam: 1,
        },
    ] {
        let cell = maps.cell(params).unwrap();
        let f = phantom_frame(&volume, &cell, &colours, 48);
        let agree = sample_agreement(ref_ids, f.samples.as_ref().unwrap()).unwrap();
        let p = psnr(&reference.image, &f.image).unwrap();
        eprintln!(
            "cell {params:?}: agreement {:.4}, PSNR {p:.1} dB",
            agree.share()
        );
        assert!(agree.compared > 10_000);
        assert!(p > 30.0, "{params:?}: {p} dB");
        shares.push(agree.share());
    }
    // The default reaches 99 % (the target), a longer list more; plain greedy
    // descent stalls in the phantom's noise.
    assert!(shares[0] >= 0.99, "{shares:?}");
    assert!(
        shares[1] >= shares[0] && shares[0] > shares[2],
        "{shares:?}"
    );
    let f = phantom_frame(&volume, &hnsw, &colours, 48);
    let agree = sample_agreement(ref_ids, f.samples.as_ref().unwrap()).unwrap();
    eprintln!("hnsw_rs: agreement {:.4}", agree.share());
    assert!(agree.share() >= 0.9, "{agree:?}");
    // `--nn hnsw`'s index: a serial build is the same index each time, so the same frame.
    let usearch = UsearchBackend::build(&maps.landmarks, HnswParams::default()).unwrap();
    let f = phantom_frame(&volume, &usearch, &colours, 48);
    let again = UsearchBackend::build(&maps.landmarks, HnswParams::default()).unwrap();
    let g = phantom_frame(&volume, &again, &colours, 48);
    assert_eq!(
        f.samples, g.samples,
        "a serial USearch build is reproducible"
    );
    let agree = sample_agreement(ref_ids, f.samples.as_ref().unwrap()).unwrap();
    eprintln!("usearch: agreement {:.4}", agree.share());
    assert!(agree.share() >= 0.9, "{agree:?}");
    // Against the ground truth the landmark level is close but not identical.
    let d = volume.dims();
    let camera = Camera::orbit(
        [d[0] as f32, d[1] as f32, d[2] as f32],
        35.0,
        25.0,
        35.0,
        0.9,
    );
    let mut s = settings(48, 48);
    s.early_termination = 1.0;
    let gt = ground_truth(&volume, &camera, &LabelTf::phantom(), &s).unwrap();
    let p = psnr(&gt.image, &reference.image).unwrap();
    eprintln!("exact vs ground truth: PSNR {p:.1} dB");
    assert!(p > 15.0 && p.is_finite());
}

#[test]
fn same_image_on_one_and_two_threads() {
    let (volume, maps) = phantom_level();
    let colours = LabelTf::phantom()
        .landmark_colours(volume.labels().unwrap(), maps.landmarks.original_voxel())
        .unwrap();
    let cell = maps.cell(CellParams::default()).unwrap();
    let frames: Vec<Frame> = [1, 2]
        .iter()
        .map(|&t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| phantom_frame(&volume, &cell, &colours, 40))
        })
        .collect();
    assert_eq!(frames[0].stats.threads, 1);
    assert_eq!(frames[1].stats.threads, 2);
    assert_eq!(frames[0].image, frames[1].image);
    assert_eq!(frames[0].samples, frames[1].samples);
    assert_eq!(frames[0].stats.samples, frames[1].stats.samples);
}

#[test]
fn position_mode_differs_from_full_mode_where_classes_meet() {
    let (volume, maps) = phantom_level();
    let labels = volume.labels().unwrap();
    let tf = LabelTf::phantom();
    let colours = tf
        .landmark_colours(labels, maps.landmarks.original_voxel())
        .unwrap();
    // A synthetic embedding: each landmark on a circle by label, jittered by index.
    let embedding: Vec<[f32; 2]> = maps
        .landmarks
        .original_voxel()
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            let a = labels[v as usize] as f32;
            [a.cos() * 10.0 + (i % 5) as f32 * 0.1, a.sin() * 10.0]
        })
        .collect();
    let bounds = Bounds::of_points(&embedding).unwrap();
    let raster =
        TfRaster::from_landmark_colours(&embedding, &colours, bounds, 512, 512, 6.0).unwrap();
    let positions = maps.positions(&embedding, Default::default()).unwrap();
    let d = volume.dims();
    let camera = Camera::orbit(
        [d[0] as f32, d[1] as f32, d[2] as f32],
        35.0,
        25.0,
        35.0,
        0.9,
    );
    let s = settings(48, 48);
    let exact = maps.exact();
    let full_frame = full(&volume, &camera, &exact, &colours, &s);
    let mut shares = Vec::new();
    for filter in [RasterFilter::Nearest, RasterFilter::Bilinear] {
        let pos = render(
            &volume,
            &camera,
            &Mode::Position {
                positions: &positions,
                raster: &raster,
                filter,
                skip: None,
            },
            &s,
        )
        .unwrap();
        let share = differing_pixel_share(&full_frame.image, &pos.image, 2).unwrap();
        eprintln!(
            "position ({filter:?}) vs full: {:.3} of pixels differ",
            share
        );
        shares.push(share);
        assert!(pos.samples.is_none());
    }
    // Interpolating across classes passes through unrelated TF regions: the artefact shows.
    assert!(shares[0] > 0.0 && shares[0] < 1.0);
}

#[test]
fn metrics_on_known_images() {
    let a = image::RgbImage::from_pixel(4, 4, image::Rgb([10, 20, 30]));
    let mut b = a.clone();
    assert_eq!(psnr(&a, &b).unwrap(), f64::INFINITY);
    for p in b.pixels_mut() {
        p.0[0] += 1;
    }
    // MSE = 1/3 over the three channels.
    let want = 10.0 * (255.0f64 * 255.0 * 3.0).log10();
    assert!((psnr(&a, &b).unwrap() - want).abs() < 1e-9);
    assert_eq!(differing_pixel_share(&a, &b, 0).unwrap(), 1.0);
    assert_eq!(differing_pixel_share(&a, &b, 1).unwrap(), 0.0);
    assert!(psnr(&a, &image::RgbImage::new(2, 2)).is_err());
    let dir = common::tempdir();
    let path = dir.path().join("a.png");
    save_png(&a, &path).unwrap();
    assert_eq!(image::open(&path).unwrap().to_rgb8(), a);
    assert!(save_png(&a, &dir.path().join("missing/a.png")).is_err());
}

#[test]
fn bad_input_is_refused_without_panicking() {
    let volume = two_class([4, 4, 4], [1.0; 3]);
    let maps = two_class_maps(&volume);
    let exact = maps.exact();
    let colours = [rgba(RED, 0.5), rgba(BLUE, 0.5)];
    let good = Mode::Full {
        backend: &exact,
        colours: &colours,
    };
    let camera = Camera::orbit([4.0; 3], 0.0, 0.0, 40.0, 0.9);
    let s = settings(4, 4);
    let err = |r: Result<Frame, RenderError>| r.err().map(|e| e.to_string()).unwrap_or_default();
    assert!(err(render(
        &volume,
        &camera,
        &Mode::Full {
            backend: &exact,
            colours: &colours[..1]
        },
        &s
    ))
    .contains("landmark colours"));
    for bad in [
        RenderSettings { step: 0.0, ..s },
        RenderSettings {
            step: f32::NAN,
            ..s
        },
        RenderSettings { width: 0, ..s },
        RenderSettings {
            early_termination: 0.0,
            ..s
        },
        RenderSettings {
            background: [f32::INFINITY, 0.0, 0.0],
            ..s
        },
    ] {
        assert!(matches!(
            render(&volume, &camera, &good, &bad),
            Err(RenderError::BadSettings(_))
        ));
    }
    for cam in [
        Camera::perspective([1.0; 3], [1.0; 3], [0.0, 0.0, 1.0], 40.0),
        Camera::perspective([9.0; 3], [1.0; 3], [0.0, 0.0, 1.0], 180.0),
        Camera::perspective([f32::NAN; 3], [1.0; 3], [0.0, 0.0, 1.0], 40.0),
    ] {
        assert!(matches!(
            render(&volume, &cam, &good, &s),
            Err(RenderError::BadCamera(_))
        ));
    }
    // Up parallel to the view direction still gives a camera.
    let straight_down =
        Camera::perspective([2.0, 2.0, 20.0], [2.0, 2.0, 2.0], [0.0, 0.0, 1.0], 40.0);
    assert!(
        render(&volume, &straight_down, &good, &s)
            .unwrap()
            .stats
            .rays_hit
            > 0
    );
    // Maps of another volume.
    let other = two_class([5, 4, 4], [1.0; 3]);
    let cell = maps.cell(CellParams::default()).unwrap();
    assert!(matches!(
        render(
            &other,
            &camera,
            &Mode::Full {
                backend: &cell,
                colours: &colours
            },
            &s
        ),
        Err(RenderError::Mismatch { .. })
    ));
    let raster = TfRaster::from_tf(
        &TransferFunction::default(),
        Bounds::of_points(&[[0.0, 0.0]]).unwrap(),
        4,
        4,
    )
    .unwrap();
    assert!(render(
        &volume,
        &camera,
        &Mode::Position {
            positions: &[[0.0, 0.0]; 3],
            raster: &raster,
            filter: RasterFilter::Nearest,
            skip: None,
        },
        &s
    )
    .is_err());
    assert!(render(
        &volume,
        &camera,
        &Mode::NearestVoxel {
            labels: &[0; 2],
            colours: &colours
        },
        &s
    )
    .is_err());
    // Out-of-range labels are transparent, not a panic.
    let labels = vec![99u32; volume.voxel_count()];
    let f = render(
        &volume,
        &camera,
        &Mode::NearestVoxel {
            labels: &labels,
            colours: &colours,
        },
        &s,
    )
    .unwrap();
    assert!(f.image.pixels().all(|p| p.0 == [0, 0, 0]));
    let unlabelled = Volume::new(
        [2, 1, 1],
        [1.0; 3],
        SpacingUnit::Unitless,
        vec!["a".into()],
        Array2::zeros((2, 1)),
        None,
    )
    .unwrap();
    assert!(matches!(
        ground_truth(&unlabelled, &camera, &LabelTf::phantom(), &s),
        Err(RenderError::NoLabels)
    ));
    // Exact backend with the wrong channel count.
    let lm = hsne_volume::mapping::LandmarkSet::new(&[0.0; 6], 3, &[0]).unwrap();
    let wrong = ExactBackend::new(&lm);
    assert!(render(
        &volume,
        &camera,
        &Mode::Full {
            backend: &wrong,
            colours: &colours[..1]
        },
        &s
    )
    .is_err());
    assert!(HnswBackend::build(
        &maps.landmarks,
        HnswParams {
            m: 0,
            ..Default::default()
        }
    )
    .is_err());
    for bad in [
        HnswParams {
            m: 1,
            ..Default::default()
        },
        HnswParams {
            ef: 0,
            ..Default::default()
        },
        HnswParams {
            ef_construction: 0,
            ..Default::default()
        },
    ] {
        assert!(
            UsearchBackend::build(&maps.landmarks, bad).is_err(),
            "{bad:?}"
        );
    }
}

#[test]
fn maps_of_a_real_hierarchy_level() {
    use hsne_volume::dr::{build_hierarchy, NoProgress};
    use hsne_volume::mapping::{MappingError, PositionRule};
    let dims = [10, 10, 10];
    let volume = generate(&PhantomParams {
        dims,
        channels: 6,
        seed: 2,
    })
    .unwrap();
    let (h, _) = build_hierarchy(
        volume.attributes_slice(),
        volume.channel_count(),
        Some(dims),
        &Default::default(),
        &NoProgress,
    )
    .unwrap();
    assert!(!h.levels.is_empty());
    let top = h.levels.len();
    for bad in [0, top + 1] {
        assert!(matches!(
            LevelMaps::for_level(&volume, &h.levels, bad, 0.05, 8),
            Err(MappingError::NoSuchLevel { .. })
        ));
    }
    let maps = LevelMaps::for_level(&volume, &h.levels, 1, 0.05, 8).unwrap();
    let l = maps.landmarks.len();
    assert_eq!(l, h.levels[0].len());
    assert!(maps.max_influence.iter().all(|&m| (m as usize) < l));
    let embedding: Vec<[f32; 2]> = (0..l).map(|i| [i as f32, (i * i % 7) as f32]).collect();
    let bounds = Bounds::of_points(&embedding).unwrap();
    for rule in [PositionRule::MaxInfluence, PositionRule::WeightedAverage] {
        let positions = maps.positions(&embedding, rule).unwrap();
        assert_eq!(positions.len(), volume.voxel_count());
        // Both rules stay inside the embedding's box (a weighted average is a convex
        // combination of landmark positions).
        assert!(positions
            .iter()
            .all(|p| bounds.contains(*p) || (p[0] - bounds.max[0]).abs() < 1e-3));
    }
    assert!(maps
        .positions(&embedding[1..], PositionRule::MaxInfluence)
        .is_err());

    // Without the kept influence map (the benchmark's memory-light path) every level gets the
    // same max-influence landmarks, fallbacks and nearest landmarks; the chained levels (2 and
    // up) are where the streamed argmax could differ from the stored rows' one.
    use hsne_volume::dr::influence::{influence_map, max_influence_landmarks};
    assert!(top >= 2, "the test needs a chained level; got {top} levels");
    for level in 1..=top {
        let kept = LevelMaps::for_level(&volume, &h.levels, level, 0.05, 8).unwrap();
        let light =
            LevelMaps::for_level_with(&volume, &h.levels, None, level, 0.05, 8, false, &NoProgress)
                .unwrap();
        assert!(kept.influence.is_some() && light.influence.is_none());
        assert_eq!(light.max_influence, kept.max_influence, "level {level}");
        assert_eq!(light.fallback_voxels, kept.fallback_voxels);
        assert_eq!(light.nearest, kept.nearest);
        assert_eq!(
            max_influence_landmarks(&h.levels, level, 0.05),
            influence_map(&h.levels, level, 0.05).max_influence()
        );
        // The weighted rule without the map is the max-influence rule, not an error.
        let e = embedding_of(light.landmarks.len());
        assert_eq!(
            light.positions(&e, PositionRule::WeightedAverage).unwrap(),
            light.positions(&e, PositionRule::MaxInfluence).unwrap()
        );
    }
}

fn embedding_of(landmarks: usize) -> Vec<[f32; 2]> {
    (0..landmarks).map(|i| [i as f32, (i % 5) as f32]).collect()
}

/// The per-cell candidate lists of `maps`, their lattice points answered by the default cell
/// search.
fn cell_lists_of(volume: &Volume, maps: &LevelMaps) -> hsne_volume::mapping::CellLists {
    let search = maps.cell(CellParams::default()).unwrap();
    hsne_volume::mapping::CellLists::build(
        volume.attributes_slice(),
        volume.channel_count(),
        hsne_volume::mapping::SampleGrid::of(volume),
        &maps.nearest,
        &search,
        &NoProgress,
    )
    .unwrap()
}

#[test]
fn cell_list_is_exact_at_voxel_centres_and_close_elsewhere() {
    use hsne_volume::mapping::{interpolate, CellListBackend, VoxelGrid};
    let (volume, maps) = phantom_level();
    let d = volume.channel_count();
    let lists = cell_lists_of(&volume, &maps);
    assert!(lists.mean_len() >= 1.0);
    let backend = CellListBackend::new(&maps.landmarks, &lists).unwrap();
    let exact = maps.exact();
    let grid = VoxelGrid::new(volume.dims());
    let [gx, gy, _] = volume.dims();
    let mut q = vec![0.0; maps.landmarks.stride()];
    let (mut same, mut total) = (0, 0);
    for v in 0..volume.voxel_count() {
        let c = [v % gx, (v / gx) % gy, v / (gx * gy)].map(|i| i as f32);
        let ctx = grid.context(c);
        interpolate(volume.attributes_slice(), d, &ctx, &mut q);
        assert_eq!(backend.nearest(&q, &ctx), maps.nearest[v], "voxel {v}");
        // Between voxel centres the list is an approximation: measure, don't demand.
        let ctx = grid.context([c[0] + 0.37, c[1] + 0.61, c[2] + 0.5]);
        interpolate(volume.attributes_slice(), d, &ctx, &mut q);
        same += (backend.nearest(&q, &ctx) == exact.nearest(&q, &ctx)) as usize;
        total += 1;
    }
    assert!(
        same * 3 > total,
        "agreement off voxel centres {same}/{total}"
    );
}

#[test]
fn cell_list_descent_is_exact_at_voxel_centres_and_only_improves_on_the_list() {
    use hsne_volume::mapping::{interpolate, CellListBackend, VoxelGrid};
    let (volume, maps) = phantom_level();
    let d = volume.channel_count();
    let lists = cell_lists_of(&volume, &maps);
    let list = CellListBackend::new(&maps.landmarks, &lists).unwrap();
    let descent = list.with_descent(&maps.search_graph, 1).unwrap();
    let wider = list.with_descent(&maps.search_graph, 8).unwrap();
    let exact = maps.exact();
    let grid = VoxelGrid::new(volume.dims());
    let [gx, gy, _] = volume.dims();
    let mut q = vec![0.0; maps.landmarks.stride()];
    let dist = |q: &[f32], l: u32| hsne_volume::mapping::sq_dist(maps.landmarks.row(l as usize), q);
    let (mut agree, mut agree_wider, mut total) = (0, 0, 0);
    for v in 0..volume.voxel_count() {
        let c = [v % gx, (v / gx) % gy, v / (gx * gy)].map(|i| i as f32);
        let ctx = grid.context(c);
        interpolate(volume.attributes_slice(), d, &ctx, &mut q);
        assert_eq!(descent.nearest(&q, &ctx), maps.nearest[v], "voxel {v}");
        let ctx = grid.context([c[0] + 0.37, c[1] + 0.61, c[2] + 0.5]);
        interpolate(volume.attributes_slice(), d, &ctx, &mut q);
        let (a, b, w) = (
            list.nearest(&q, &ctx),
            descent.nearest(&q, &ctx),
            wider.nearest(&q, &ctx),
        );
        // The search starts from the whole list, so it never ends farther than the list's best.
        assert!(
            dist(&q, b) <= dist(&q, a),
            "voxel {v}: descent worse than its list"
        );
        assert!(
            dist(&q, w) <= dist(&q, a),
            "voxel {v}: list 8 worse than its list"
        );
        let truth = exact.nearest(&q, &ctx);
        agree += (b == truth) as usize;
        agree_wider += (w == truth) as usize;
        total += 1;
    }
    assert!(
        agree_wider >= agree,
        "list 8 {agree_wider} < list 1 {agree} of {total}"
    );
    assert!(agree * 2 > total, "descent agreement {agree}/{total}");
}

#[test]
fn cell_list_descent_refuses_a_graph_of_another_level() {
    use hsne_volume::mapping::{CellListBackend, LandmarkGraph};
    let (volume, maps) = phantom_level();
    let lists = cell_lists_of(&volume, &maps);
    let list = CellListBackend::new(&maps.landmarks, &lists).unwrap();
    let other = LandmarkGraph::nearest_of(&[0, 1, 1, 0], 2, 2);
    let err = list.with_descent(&other, 1).unwrap_err().to_string();
    assert!(err.contains("landmark graph"), "{err}");
}

/// `threads` counts the threads that rendered tiles, so that CPU time per sample is not
/// doubled for a frame that one thread rendered alone.
#[test]
fn frame_stats_count_the_threads_that_ran() {
    let volume = generate(&PhantomParams {
        dims: [16, 14, 12],
        channels: 3,
        seed: 3,
    })
    .unwrap();
    let camera = Camera::orbit([16.0, 14.0, 12.0], 35.0, 25.0, 35.0, 0.9);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let labels = volume.labels().unwrap();
    let frame = |side: u32| {
        let settings = RenderSettings {
            width: side,
            height: side,
            ..Default::default()
        };
        pool.install(|| {
            render(
                &volume,
                &camera,
                &Mode::NearestVoxel {
                    labels,
                    colours: &[[1.0, 0.0, 0.0, 0.1]; 8],
                },
                &settings,
            )
            .unwrap()
        })
    };
    // One 16×16 tile: one thread, whatever the pool's size.
    assert_eq!(frame(16).stats.threads, 1);
    let many = frame(128).stats.threads;
    assert!((1..=2).contains(&many), "{many}");
}
