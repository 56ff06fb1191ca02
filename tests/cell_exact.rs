//! `render --nn cell-exact|tree --reference`: the backends that are exact by construction
//! give the exact backend's answer for every sample, at every level of the phantom and on a
//! masked volume.

mod common;

use common::json_stdout as json;

/// `render` of `data` in full mode with the cell-exact backend against exact, at `level`.
fn cell_exact(data: &[&str], cache: &str, level: &str, out: &str, tf: &str) -> serde_json::Value {
    json(&common::run(&cell_exact_args(
        data, cache, level, out, tf, "0/48/0",
    )))
}

/// The arguments of [`cell_exact`], with the set builder's effort.
fn cell_exact_args<'a>(
    data: &[&'a str],
    cache: &'a str,
    level: &'a str,
    out: &'a str,
    tf: &'a str,
    effort: &'a str,
) -> Vec<&'a str> {
    let mut args = exact_args("cell-exact", data, (cache, level, out, tf));
    args.extend_from_slice(&["--cell-exact", effort]);
    args
}

/// `render` of `data` in full mode with the `nn` backend against exact, at `level`.
fn exact_args<'a>(
    nn: &'a str,
    data: &[&'a str],
    (cache, level, out, tf): (&'a str, &'a str, &'a str, &'a str),
) -> Vec<&'a str> {
    let mut args = vec!["render"];
    args.extend_from_slice(data);
    args.extend_from_slice(&[
        "--cache",
        cache,
        "--level",
        level,
        "--nn",
        nn,
        "--tf",
        tf,
        "--reference",
        "--json",
        "--size",
        "32x24",
        "--tsne-iterations",
        "100",
        "--exaggeration-iterations",
        "50",
        "--out",
        out,
    ]);
    args
}

/// A frame of backend `nn` with every sample and pixel the exact backend's.
fn assert_agrees(r: &serde_json::Value, nn: &str, what: &str) {
    assert_eq!(r["nn"], nn, "{what}");
    assert!(r["samples"].as_u64().unwrap() > 1000, "{what}: {r}");
    assert_eq!(r["sample_agreement"].as_f64(), Some(1.0), "{what}: {r}");
    assert_eq!(
        r["differing_pixel_share_vs_exact"].as_f64(),
        Some(0.0),
        "{what}: {r}"
    );
}

fn assert_exact(r: &serde_json::Value, what: &str) {
    assert_agrees(r, "cell-exact", what);
    let sets = &r["cell_exact_sets"];
    assert!(sets["built"].as_u64().unwrap() > 0, "{what}: {sets}");
    let mean = sets["mean"].as_f64().unwrap();
    assert!(mean >= 1.0, "{what}: {sets}");
    assert!(
        sets["p99"].as_u64().unwrap() <= sets["max"].as_u64().unwrap(),
        "{what}: {sets}"
    );
    eprintln!("{what}: sets {sets}");
}

/// The tree backend's frame against exact, and its scan counts.
fn assert_tree_exact(r: &serde_json::Value, what: &str) {
    assert_agrees(r, "tree", what);
    let scan = &r["tree_scan"];
    // Every interpolated sample was searched (a ray's last chunk is interpolated past its
    // early termination), in the timed frame, which settles cells, and in the recorded one
    // that gave the agreement.
    let recorded = r["agreement_frame"]["interpolated_samples"]
        .as_u64()
        .unwrap();
    assert_eq!(
        scan["searches"].as_u64(),
        Some(r["interpolated_samples"].as_u64().unwrap() + recorded),
        "{what}: {scan}"
    );
    // Settled samples are neither interpolated nor searched; the recorded frame settles
    // none and searches each (the timed one at most as many).
    assert!(
        r["interpolated_samples"].as_u64().unwrap() <= recorded,
        "{what}: {r}"
    );
    // At least one lane a search, at most every leaf with its padding (leaves of 64 to 128
    // landmarks, or one of fewer, padded to blocks of eight).
    let landmarks = r["landmarks"].as_f64().unwrap();
    let share = scan["share_of_level"].as_f64().unwrap();
    assert!(share * landmarks >= 1.0, "{what}: {scan}");
    assert!(share <= 1.125 + 8.0 / landmarks, "{what}: {scan}");
    eprintln!("{what}: {scan}");
}

#[test]
fn every_sample_is_exact_at_every_level_of_the_phantom() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let out = dir.path().join("f.png").to_string_lossy().to_string();
    let data = ["phantom", "--dims", "24,24,24", "--levels", "3"];
    for level in ["1", "2", "3"] {
        let r = cell_exact(&data, &cache, level, &out, "labels");
        assert_exact(&r, &format!("level {level}"));
        let tree = json(&common::run(&exact_args(
            "tree",
            &data,
            (&cache, level, &out, "random"),
        )));
        assert_tree_exact(&tree, &format!("tree, level {level}"));
        // The labels TF paints few colours: most cells are settled, and the frame is still
        // the exact backend's, sample for sample and pixel for pixel.
        let tree = json(&common::run(&exact_args(
            "tree",
            &data,
            (&cache, level, &out, "labels"),
        )));
        assert_tree_exact(&tree, &format!("tree, labels TF, level {level}"));
        let (settled, samples) = (
            tree["settled_samples"].as_u64().unwrap(),
            tree["samples"].as_u64().unwrap(),
        );
        assert!(settled * 2 > samples, "level {level}: {tree}");
    }
    // The labels TF hides wrong answers of the same class; every landmark its own colour
    // does not.
    let r = cell_exact(&data, &cache, "1", &out, "random");
    assert_exact(&r, "level 1, random TF");
}

#[test]
fn every_sample_is_exact_on_a_masked_volume() {
    let dir = common::tempdir();
    let data = dir.path().join("padded.nii.gz");
    hsne_volume::volume::nifti_io::write_attributes(&common::padded_phantom(), &data).unwrap();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let out = dir.path().join("f.png").to_string_lossy().to_string();
    let args = [data.to_str().unwrap(), "--mask", "auto"];
    let r = cell_exact(&args, &cache, "1", &out, "random");
    assert_exact(&r, "masked, level 1");
    let tree = json(&common::run(&exact_args(
        "tree",
        &args,
        (&cache, "1", &out, "random"),
    )));
    assert_tree_exact(&tree, "tree, masked, level 1");
    // A preset of one widget over half the embedding: two colours, transparent and red.
    let preset = dir.path().join("half.json");
    std::fs::write(
        &preset,
        r#"{"version": 1, "widgets": [{"kind": "rectangle", "min": [-1e6, -1e6],
            "max": [0.0, 1e6], "colour": [1.0, 0.2, 0.2], "opacity": 0.6}]}"#,
    )
    .unwrap();
    let preset = preset.to_string_lossy().to_string();
    let tree = json(&common::run(&exact_args(
        "tree",
        &args,
        (&cache, "1", &out, &preset),
    )));
    assert_tree_exact(&tree, "tree, masked, level 1, half painted");
    assert!(tree["settled_samples"].as_u64().unwrap() > 0, "{tree}");
}

#[test]
fn more_effort_changes_the_sets_not_the_answers() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let out = dir.path().join("f.png").to_string_lossy().to_string();
    let data = ["phantom", "--dims", "16,16,16", "--levels", "2"];
    let mut means = Vec::new();
    for effort in ["0/48/0", "2/32/64"] {
        let args = cell_exact_args(&data, &cache, "2", &out, "random", effort);
        let r = json(&common::run(&args));
        assert_exact(&r, &format!("effort {effort}"));
        means.push(r["cell_exact_sets"]["mean"].as_f64().unwrap());
        let echoed = &r["cell_exact_effort"];
        assert_eq!(
            format!(
                "{}/{}/{}",
                echoed["refine_rounds"], echoed["max_references"], echoed["certificate_iterations"]
            ),
            effort
        );
    }
    // Refinement and the certificate only ever drop landmarks the single-reference pass kept.
    assert!(means[1] <= means[0], "sets {means:?}");
    for bad in ["0/0/0", "1/2", "a/b/c"] {
        let args = cell_exact_args(&data, &cache, "2", &out, "random", bad);
        // A value clap refuses: its usage error, exit code 2.
        let out = common::run(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad}: {stderr}");
        assert!(
            stderr.contains("ROUNDS/REFERENCES/PIVOTS"),
            "{bad}: {stderr}"
        );
    }
}

/// Full-data empty-space skipping: with a TF that shows two of the phantom's classes, rays
/// skip the cells whose candidate set holds no visible landmark, and the image is the exact
/// backend's, byte for byte; without skipping every sample is searched.
#[test]
fn skipping_cells_whose_sets_show_nothing_changes_no_pixel() {
    use hsne_volume::dr::NoProgress;
    use hsne_volume::mapping::{every_nth_voxel, CellExactBackend, CellExactSets, LevelMaps};
    use hsne_volume::mapping::{MapSearch, SampleGrid};
    use hsne_volume::render::{render, Camera, Mode, RenderSettings};
    use hsne_volume::volume::phantom::{generate, PhantomParams};
    let volume = generate(&PhantomParams {
        dims: [20, 18, 16],
        channels: 5,
        seed: 3,
    })
    .unwrap();
    let landmarks = every_nth_voxel(volume.voxel_count(), 5);
    let maps =
        LevelMaps::build_with(&volume, &landmarks, None, 8, MapSearch::Exact, &NoProgress).unwrap();
    let labels = volume.labels().expect("the phantom is labelled");
    // Opaque colours for the landmarks of two classes; every other landmark transparent.
    let shown: Vec<u32> = {
        let mut l: Vec<u32> = labels.to_vec();
        l.sort_unstable();
        l.dedup();
        l.into_iter().rev().take(2).collect()
    };
    let colours: Vec<[f32; 4]> = landmarks
        .iter()
        .map(|&v| {
            let class = labels[v as usize];
            match shown.iter().position(|&c| c == class) {
                Some(0) => [0.9, 0.2, 0.1, 0.4],
                Some(_) => [0.1, 0.3, 0.9, 0.7],
                None => [0.0; 4],
            }
        })
        .collect();
    let camera = Camera::orbit([20.0, 18.0, 16.0], 35.0, 25.0, 40.0, 0.9);
    let settings = RenderSettings {
        width: 40,
        height: 30,
        early_termination: 1.0,
        ..Default::default()
    };
    let exact = maps.exact();
    let want = render(
        &volume,
        &camera,
        &Mode::Full {
            backend: &exact,
            colours: &colours,
        },
        &settings,
    )
    .unwrap();
    let sets = CellExactSets::new(volume.grid_voxel_count());
    let cell_exact = |skip: bool| {
        CellExactBackend::new(
            &maps.landmarks,
            volume.attributes_slice(),
            SampleGrid::of(&volume),
            &maps.nearest,
            &maps.cell_nearest,
            &sets,
        )
        .unwrap()
        .with_skipping(skip)
    };
    let frame = |skip: bool| {
        let backend = cell_exact(skip);
        render(
            &volume,
            &camera,
            &Mode::Full {
                backend: &backend,
                colours: &colours,
            },
            &settings,
        )
        .unwrap()
    };
    let (skipping, searching) = (frame(true), frame(false));
    assert_eq!(skipping.image, want.image, "skipping changed a pixel");
    assert_eq!(searching.image, want.image);
    let (s, n) = (skipping.stats, searching.stats);
    eprintln!(
        "samples {} / {}; interpolated with skipping {}, without {}",
        s.samples, n.samples, s.interpolated, n.interpolated
    );
    assert_eq!(s.samples, n.samples);
    // Cells with one candidate skip interpolation either way; skipping passes over more.
    assert!(s.interpolated < n.interpolated / 2, "{s:?} vs {n:?}");
    // A TF that shows nothing skips every sample; one that shows everything none.
    let none = vec![[0.0f32; 4]; landmarks.len()];
    let backend = cell_exact(true);
    let blank = render(
        &volume,
        &camera,
        &Mode::Full {
            backend: &backend,
            colours: &none,
        },
        &settings,
    )
    .unwrap();
    assert_eq!(blank.stats.interpolated, 0);
    let all = vec![[0.5f32, 0.5, 0.5, 0.02]; landmarks.len()];
    let full = render(
        &volume,
        &camera,
        &Mode::Full {
            backend: &backend,
            colours: &all,
        },
        &settings,
    )
    .unwrap();
    assert_eq!(full.stats.interpolated, n.interpolated);
}

/// `render --skip-empty` in full-data mode with cell-exact: the same PNG bytes either way,
/// fewer samples searched with it.
#[test]
fn render_skips_empty_cells_in_full_mode_without_changing_the_image() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let frame = |skip: &str| {
        let out = dir.path().join(format!("f-{skip}.png"));
        let out_s = out.to_string_lossy().to_string();
        let r = json(&common::run(&[
            "render",
            "phantom",
            "--dims",
            "16,16,16",
            "--levels",
            "2",
            "--level",
            "1",
            "--mode",
            "full",
            "--nn",
            "cell-exact",
            "--tf",
            "labels",
            "--size",
            "48x36",
            "--tsne-iterations",
            "100",
            "--exaggeration-iterations",
            "50",
            "--cache",
            &cache,
            "--skip-empty",
            skip,
            "--out",
            &out_s,
            "--json",
        ]));
        (r, std::fs::read(&out).unwrap())
    };
    let ((on, on_png), (off, off_png)) = (frame("true"), frame("false"));
    assert_eq!(on_png, off_png, "skipping changed the image");
    assert_eq!(on["samples"], off["samples"]);
    let (searched, without) = (
        on["interpolated_samples"].as_u64().unwrap(),
        off["interpolated_samples"].as_u64().unwrap(),
    );
    assert!(searched < without, "nothing skipped: {on} vs {off}");
}

/// The one cell-exact sets file in `cache`.
fn sets_file(cache: &std::path::Path) -> std::path::PathBuf {
    let files: Vec<_> = std::fs::read_dir(cache)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("cellsets-"))
        })
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

#[test]
fn a_later_render_starts_from_the_stored_sets_and_a_damaged_file_is_rebuilt() {
    let dir = common::tempdir();
    let cache_dir = dir.path().join("cache");
    let cache = cache_dir.to_string_lossy().to_string();
    let out = dir.path().join("f.png").to_string_lossy().to_string();
    let data = ["phantom", "--dims", "16,16,16", "--levels", "2"];
    let render = |extra: &[&str]| {
        let mut args = cell_exact_args(&data, &cache, "1", &out, "random", "0/48/0");
        args.extend_from_slice(extra);
        let o = common::run(&args);
        let stderr = String::from_utf8_lossy(&o.stderr).to_string();
        let r = json(&o);
        assert_exact(&r, &format!("{extra:?}"));
        (r, std::fs::read(&out).unwrap(), stderr)
    };
    let stats = |r: &serde_json::Value| {
        (
            r["cell_exact_sets"]["built"].as_u64().unwrap(),
            r["cell_exact_sets_loaded"].as_u64().unwrap(),
            r["cell_exact_sets"]["build_cpu_seconds"].as_f64().unwrap(),
        )
    };
    let (first, image, _) = render(&[]);
    let (built, loaded, cpu) = stats(&first);
    assert_eq!(loaded, 0, "{first}");
    assert!(built > 0 && cpu > 0.0, "{first}");
    let file = sets_file(&cache_dir);

    // The same view again: every set it needs is loaded, none built, the same pixels.
    let (second, again, _) = render(&[]);
    assert_eq!(stats(&second), (built, built, 0.0), "{second}");
    assert_eq!(image, again);

    // Another camera reaches other cells too: it builds those, and stores them all.
    let (third, _, _) = render(&["--orbit", "200,-40"]);
    let (all, loaded, _) = stats(&third);
    assert_eq!(loaded, built, "{third}");
    assert!(all > built, "{third}");
    let (fourth, _, _) = render(&["--orbit", "200,-40"]);
    assert_eq!(stats(&fourth), (all, all, 0.0), "{fourth}");

    // One flipped byte: noted, passed over, every set rebuilt (still exact) and stored again.
    let mut bytes = std::fs::read(&file).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 0x10;
    std::fs::write(&file, &bytes).unwrap();
    let (fifth, _, stderr) = render(&[]);
    assert!(
        stderr.contains("corrupt") && stderr.contains("rebuilding"),
        "{stderr}"
    );
    assert_eq!(stats(&fifth).1, 0, "{fifth}");
    assert_eq!(stats(&render(&[]).0).1, built, "rewritten");

    // Truncated: the same.
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() - 5]).unwrap();
    assert_eq!(stats(&render(&[]).0).1, 0);

    // Other builder parameters have their own key, so their own file: nothing loaded.
    let args = cell_exact_args(&data, &cache, "1", &out, "random", "1/48/0");
    let r = json(&common::run(&args));
    assert_eq!(r["cell_exact_sets_loaded"], 0, "{r}");
}
