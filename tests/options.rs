//! Options that used to be changed silently or to hang: each is refused with a clear message
//! and a non-zero exit, before any long work, and the bounds themselves still render.

use hsne_volume::mapping::{every_nth_voxel, LevelMaps, MapSearch};
use hsne_volume::render::cpu::{check_step, corrected, sample_t, MAX_SAMPLES_PER_RAY, MIN_STEP};
use hsne_volume::render::{render, Camera, Mode, RenderSettings};
use hsne_volume::tf::labels::{LabelTf, DENSE_LABELS};
use hsne_volume::volume::phantom::{generate, PhantomParams};

mod common;

fn view(extra: &[&str]) -> std::process::Output {
    let mut args = vec!["view", "phantom", "--dims", "8,8,8"];
    args.extend_from_slice(extra);
    common::run(&args)
}

#[test]
fn view_refuses_options_it_used_to_change_or_ignore() {
    for (args, needle) in [
        (&["--step", "1e-9"][..], "--step"),
        (&["--step", "0"][..], "--step"),
        (&["--early-termination", "0"][..], "--early-termination"),
        (&["--early-termination", "1.5"][..], "--early-termination"),
        (&["--background", "0,2,0"][..], "--background"),
        (&["--frames", "0"][..], "--frames"),
    ] {
        common::assert_clean_failure(&view(args), needle);
    }
}

#[test]
fn render_refuses_a_zero_search_beam_and_a_vanishing_step() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let out = dir.path().join("f.png").to_string_lossy().to_string();
    let render = |extra: &[&str]| {
        let mut args = vec![
            "render",
            "phantom",
            "--dims",
            "10,10,10",
            "--levels",
            "1",
            "--cache",
            &cache,
            "--size",
            "8x8",
            "--tsne-iterations",
            "50",
            "--exaggeration-iterations",
            "20",
            "--out",
            &out,
        ];
        args.extend_from_slice(extra);
        common::run(&args)
    };
    common::assert_clean_failure(&render(&["--nn", "hnsw", "--ef", "0"]), "ef");
    common::assert_clean_failure(&render(&["--step", "1e-9"]), "step");
}

#[test]
fn steps_are_bounded_and_the_bound_itself_renders() {
    assert!(check_step(1e-9, [8, 8, 8]).is_err());
    assert!(check_step(f32::NAN, [8, 8, 8]).is_err());
    assert!(check_step(MIN_STEP, [8, 8, 8]).is_ok());
    // A long thin volume: its diagonal at the smallest step would pass 2^24 samples a ray.
    let e = check_step(MIN_STEP, [20_000, 1, 1]).unwrap_err();
    assert!(e.contains("samples per ray"), "{e}");
    // At the bound a frame finishes, with the samples the step implies.
    let volume = generate(&PhantomParams {
        dims: [6, 6, 6],
        channels: 3,
        seed: 2,
    })
    .unwrap();
    let landmarks = every_nth_voxel(volume.voxel_count(), 5);
    let maps = LevelMaps::build_with(
        &volume,
        &landmarks,
        None,
        4,
        MapSearch::Exact,
        &hsne_volume::dr::NoProgress,
    )
    .unwrap();
    let exact = maps.exact();
    let colours = vec![[0.0f32; 4]; landmarks.len()];
    let settings = |step| RenderSettings {
        width: 2,
        height: 2,
        step,
        early_termination: 1.0,
        background: [0.0; 3],
        record_samples: false,
        clip: None,
    };
    let camera = Camera::orbit([6.0; 3], 35.0, 25.0, 35.0, 0.9);
    let mode = Mode::Full {
        backend: &exact,
        colours: &colours,
    };
    let coarse = render(&volume, &camera, &mode, &settings(10.0 * MIN_STEP)).unwrap();
    let fine = render(&volume, &camera, &mode, &settings(MIN_STEP)).unwrap();
    let ratio = fine.stats.samples as f64 / coarse.stats.samples as f64;
    assert!((ratio - 10.0).abs() < 0.05, "samples ratio {ratio}");
    assert!(render(&volume, &camera, &mode, &settings(MIN_STEP / 2.0)).is_err());
    assert!(fine.stats.samples / (fine.stats.rays_hit.max(1)) < MAX_SAMPLES_PER_RAY);
}

#[test]
fn sample_positions_keep_advancing_past_two_to_the_twenty_four() {
    let k = 1u64 << 24;
    // In f32, k and k + 1 are the same number; the ray parameter must still advance.
    assert_eq!(k as f32, (k + 1) as f32);
    let (a, b) = (sample_t(0.0, k, 1.0), sample_t(0.0, k + 2, 1.0));
    assert!(b > a, "{a} {b}");
    assert_eq!(sample_t(-0.5, 3, 0.5), 1.25);
}

#[test]
fn opacity_correction_keeps_tiny_opacities_at_tiny_steps() {
    // 1 − (1 − α)^Δs ≈ α·Δs for tiny α: 1e-8 · 1e-3.
    let a = corrected([1.0, 1.0, 1.0, 1e-8], 1e-3)[3];
    assert!(
        (a as f64 - 1e-11).abs() < 1e-14,
        "corrected opacity {a:e}, expected 1e-11"
    );
    assert_eq!(corrected([1.0, 1.0, 1.0, 1.0], 0.5)[3], 1.0);
    assert_eq!(corrected([1.0, 1.0, 1.0, 0.0], 0.5)[3], 0.0);
    let half = corrected([1.0, 1.0, 1.0, 0.75], 0.5)[3];
    assert!((half - 0.5).abs() < 1e-6, "{half}");
}

#[test]
fn the_labels_tf_colours_every_label_of_a_real_label_volume() {
    // Sparse labels as label volumes have them: 0 background, a few small ids, one huge one.
    let labels = [0u32, 3, 9, 255, 65_535, 2_000_000_000, 9];
    let tf = LabelTf::for_labels(&labels);
    assert_eq!(tf.colour(0)[3], 0.0, "label 0 is background");
    let seen: Vec<[u32; 3]> = [3u32, 9, 255, 65_535, 2_000_000_000]
        .iter()
        .map(|&l| {
            let c = tf.colour(l);
            assert!(c[3] > 0.0, "label {l} is transparent");
            [c[0].to_bits(), c[1].to_bits(), c[2].to_bits()]
        })
        .collect();
    let mut distinct = seen.clone();
    distinct.sort();
    distinct.dedup();
    assert_eq!(
        distinct.len(),
        seen.len(),
        "labels share a colour: {seen:?}"
    );
    // Memory follows the labels present, not their values.
    assert!(tf.colours.len() <= DENSE_LABELS as usize);
    assert_eq!(
        tf.sparse.len(),
        1,
        "only 2,000,000,000 is past the dense table"
    );
    // The phantom's labels keep the phantom's colours.
    let phantom: Vec<u32> = (0..7).collect();
    assert_eq!(
        LabelTf::for_labels(&phantom).colours,
        LabelTf::phantom().colours
    );
}

#[test]
fn a_huge_label_renders_its_ground_truth_without_a_label_sized_table() {
    // A label near 2^31 used to size the ground-truth colour table: 32 GB and an abort.
    let volume = generate(&PhantomParams {
        dims: [5, 5, 5],
        channels: 2,
        seed: 4,
    })
    .unwrap();
    let n = volume.voxel_count();
    let labels: Vec<u32> = (0..n as u32)
        .map(|v| if v % 2 == 0 { 0 } else { 2_000_000_000 })
        .collect();
    let volume = volume.with_labels(labels.clone()).unwrap();
    let tf = LabelTf::for_labels(&labels);
    let camera = Camera::orbit([5.0; 3], 35.0, 25.0, 35.0, 0.9);
    let settings = RenderSettings {
        width: 8,
        height: 8,
        step: 0.5,
        early_termination: 1.0,
        background: [0.0; 3],
        record_samples: false,
        clip: None,
    };
    let frame = hsne_volume::render::metrics::ground_truth(&volume, &camera, &tf, &settings)
        .expect("renders");
    // The huge label is visible: some pixel is not the black background.
    assert!(frame.image.pixels().any(|p| p.0 != [0, 0, 0]));
}

#[test]
fn label_purity_does_not_grow_with_label_values() {
    use hsne_volume::cli::preprocess::label_purity;
    let volume = generate(&PhantomParams {
        dims: [12, 12, 10],
        channels: 6,
        seed: 9,
    })
    .unwrap();
    let mut params = hsne_volume::dr::HierarchyParams::default();
    params.knn.k = 10;
    params.hsne.scales = 3;
    let (h, _) = hsne_volume::dr::build_hierarchy(
        volume.attributes_slice(),
        volume.channel_count(),
        Some(volume.dims()),
        &params,
        &hsne_volume::dr::NoProgress,
    )
    .unwrap();
    let labels = volume.labels().unwrap();
    // The same classes under huge, sparse ids: a dense per-label table would need
    // landmarks × 1.8·10⁹ entries.
    let huge: Vec<u32> = labels.iter().map(|&l| l * 300_000_000 + 7).collect();
    let (a, b) = (label_purity(&h, 1, labels), label_purity(&h, 1, &huge));
    assert!(a > 0.0 && a <= 1.0, "{a}");
    assert_eq!(a, b, "purity depends only on which voxels share a label");
}

#[test]
fn the_knn_classifier_does_not_grow_with_label_values() {
    use hsne_volume::dr::embedding::knn_classifier_accuracy;
    // Two clusters on a line, labelled by side, with a few mislabelled points.
    let points: Vec<f32> = (0..400)
        .map(|i| (i / 200) as f32 * 10.0 + (i % 200) as f32 * 0.01)
        .collect();
    let small: Vec<u32> = (0..400u32)
        .map(|i| u32::from(i >= 200) + u32::from(i % 37 == 0))
        .collect();
    let huge: Vec<u32> = small.iter().map(|&l| l * 1_000_000_000 + 5).collect();
    let (a, b) = (
        knn_classifier_accuracy(&points, 1, &small, 10),
        knn_classifier_accuracy(&points, 1, &huge, 10),
    );
    assert!(a > 0.9 && a < 1.0, "{a}");
    assert_eq!(a, b, "accuracy depends only on which points share a label");
}

/// A build without the viewer has no GPU renderer: `view` and `gpu-bench` say so and fail.
#[cfg(not(feature = "viewer"))]
#[test]
fn a_build_without_the_viewer_says_it_has_no_gpu_renderer() {
    let out = common::run(&["gpu-bench", "phantom", "--dims", "8,8,8"]);
    common::assert_clean_failure(&out, "no GPU renderer");
    let out = common::run(&["view", "phantom", "--dims", "8,8,8"]);
    common::assert_clean_failure(&out, "no viewer");
}
