//! `export --segmentation`: the label volume and its table agree with a brute-force recount
//! (exact nearest landmark of every voxel, the preset's top widget), and bad requests fail
//! clearly.

mod common;

use hsne_volume::tf::preset::Preset;
use std::path::Path;

fn f32s(path: &Path) -> Vec<f32> {
    common::npy_values_4byte(path)
        .into_iter()
        .map(f32::from_le_bytes)
        .collect()
}

/// The values of a little-endian int64 `.npy` file.
fn i64s(path: &Path) -> Vec<i64> {
    let bytes = std::fs::read(path).unwrap();
    let header = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    bytes[10 + header..]
        .chunks_exact(8)
        .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
        .collect()
}

/// Runs `export DATA… EXTRA…`, which must succeed.
fn export(data: &[&str], extra: &[&str]) {
    let mut args = vec!["export"];
    args.extend_from_slice(data);
    args.extend_from_slice(extra);
    let out = common::run(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn arg(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

/// A preset of two widgets on `embedding`: a rectangle over the left half, and an ellipse on
/// top of it around the first landmark, a quarter of the extent wide.
fn two_widgets(embedding: &[[f32; 2]], path: &Path) {
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for p in embedding {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let mid = (lo[0] + hi[0]) / 2.0;
    let radii = [(hi[0] - lo[0]) / 4.0, (hi[1] - lo[1]) / 4.0];
    let text = serde_json::json!({
        "version": 1,
        "name": "test",
        "widgets": [
            { "kind": "rectangle", "min": [lo[0] - 1.0, lo[1] - 1.0], "max": [mid, hi[1] + 1.0],
              "colour": [1.0, 0.0, 0.0], "opacity": 0.5 },
            { "kind": "ellipse", "centre": embedding[0], "radii": radii,
              "colour": [0.0, 1.0, 0.0], "opacity": 1.0 },
        ]
    });
    std::fs::write(path, text.to_string()).unwrap();
}

/// The table's rows: widget → the named columns' values.
fn table(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            header
                .iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}

#[test]
fn the_segmentation_matches_a_brute_force_recount() {
    let dir = common::tempdir();
    let p = |name: &str| dir.path().join(name);
    let cache = arg(&p("cache"));
    // No normalisation: the table's means are then those of the exported attributes.
    let data = [
        "phantom",
        "--dims",
        "16,16,16",
        "--levels",
        "2",
        "--normalise",
        "none",
        "--cache",
        &cache,
        "--tsne-iterations",
        "200",
    ];
    let (npy, emb, lms) = (arg(&p("a.npy")), arg(&p("e.npy")), arg(&p("l.npy")));
    export(
        &data,
        &["--npy", &npy, "--embedding", &emb, "--landmarks", &lms],
    );
    let attributes = f32s(&p("a.npy"));
    let embedding: Vec<[f32; 2]> = f32s(&p("e.npy"))
        .chunks_exact(2)
        .map(|c| [c[0], c[1]])
        .collect();
    let landmarks = i64s(&p("l.npy"));
    assert_eq!(landmarks.len(), embedding.len());
    two_widgets(&embedding, &p("p.json"));

    let tf = Preset::load(&p("p.json")).unwrap().transfer_function();
    let widget_of = |l: usize| {
        tf.widgets
            .iter()
            .rposition(|w| w.shape.contains(embedding[l]))
            .map_or(0, |i| i as u32 + 1)
    };
    let d = 26;
    let n = attributes.len() / d;
    let row = |v: usize| &attributes[v * d..(v + 1) * d];
    // Exact nearest landmark of every voxel, in f64.
    let expected: Vec<u32> = (0..n)
        .map(|v| {
            let dist = |l: usize| -> f64 {
                row(v)
                    .iter()
                    .zip(row(landmarks[l] as usize))
                    .map(|(a, b)| (*a as f64 - *b as f64).powi(2))
                    .sum()
            };
            let best = (0..landmarks.len())
                .min_by(|&a, &b| dist(a).total_cmp(&dist(b)))
                .unwrap();
            widget_of(best)
        })
        .collect();

    let (seg, csv, preset) = (arg(&p("s.nii.gz")), p("s.csv"), arg(&p("p.json")));
    export(
        &data,
        &["--segmentation", &seg, "--tf", &preset, "--tf-level", "1"],
    );
    let (info, labels) = hsne_volume::volume::nifti_io::read_labels(&p("s.nii.gz")).unwrap();
    assert_eq!(info.dims, [16, 16, 16]);
    assert_eq!(labels.len(), n);
    let differing = labels.iter().zip(&expected).filter(|(a, b)| a != b).count();
    assert_eq!(differing, 0, "voxels whose widget differs from the recount");

    let rows = table(&csv);
    assert_eq!(rows.len(), 3, "none and two widgets");
    let mut nonempty = 0;
    for (s, r) in rows.iter().enumerate() {
        let members: Vec<usize> = (0..n).filter(|&v| expected[v] == s as u32).collect();
        assert_eq!(r["widget"], s.to_string());
        assert_eq!(r["voxels"], members.len().to_string(), "segment {s}");
        if members.is_empty() {
            continue;
        }
        nonempty += 1;
        let values: Vec<f64> = members.iter().map(|&v| row(v)[3] as f64).collect();
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let var = values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / values.len() as f64;
        let got_mean: f64 = r["mean_marker_03"].parse().unwrap();
        let got_std: f64 = r["std_marker_03"].parse().unwrap();
        assert!(
            (got_mean - mean).abs() <= 1e-9 * mean.abs().max(1.0),
            "segment {s}"
        );
        assert!(
            (got_std - var.sqrt()).abs() <= 1e-9 * mean.abs().max(1.0),
            "segment {s}"
        );
    }
    assert!(
        nonempty >= 2,
        "the widgets should split the volume: {rows:?}"
    );
    assert_eq!(rows[1]["kind"], "rectangle");
    assert_eq!(rows[2]["colour"], "#00ff00");

    // Position mode follows the max-influence landmarks: the same table shape, every voxel
    // in one segment.
    let seg_p = arg(&p("sp.nii.gz"));
    export(
        &data,
        &[
            "--segmentation",
            &seg_p,
            "--tf",
            &preset,
            "--level",
            "1",
            "--mode",
            "position",
        ],
    );
    let (_, position) = hsne_volume::volume::nifti_io::read_labels(&p("sp.nii.gz")).unwrap();
    let counts: usize = table(&p("sp.csv"))
        .iter()
        .map(|r| r["voxels"].parse::<usize>().unwrap())
        .sum();
    assert_eq!(counts, n);
    assert!(position.iter().all(|&s| s <= 2));
}

#[test]
fn a_masked_volume_is_segmented_on_its_whole_grid() {
    let dir = common::tempdir();
    let p = |name: &str| dir.path().join(name);
    let data = p("padded.nii.gz");
    let volume = common::padded_phantom();
    hsne_volume::volume::nifti_io::write_attributes(&volume, &data).unwrap();
    let (cache, emb) = (arg(&p("cache")), arg(&p("e.npy")));
    let base = [
        arg(&data),
        "--mask".into(),
        "auto".into(),
        "--cache".into(),
        cache,
    ];
    let base: Vec<&str> = base.iter().map(String::as_str).collect();
    export(&base, &["--embedding", &emb]);
    let embedding: Vec<[f32; 2]> = f32s(&p("e.npy"))
        .chunks_exact(2)
        .map(|c| [c[0], c[1]])
        .collect();
    two_widgets(&embedding, &p("p.json"));
    let (seg, preset) = (arg(&p("s.nii.gz")), arg(&p("p.json")));
    export(&base, &["--segmentation", &seg, "--tf", &preset]);
    let (info, labels) = hsne_volume::volume::nifti_io::read_labels(&p("s.nii.gz")).unwrap();
    assert_eq!(info.dims, volume.dims());
    let modelled: usize = table(&p("s.csv"))
        .iter()
        .map(|r| r["voxels"].parse::<usize>().unwrap())
        .sum();
    let grid = labels.len();
    assert!(modelled < grid, "the auto mask leaves the padding out");
    // Outside the mask every voxel is 0; inside, the table counts each voxel once.
    let segmented = labels.iter().filter(|&&l| l > 0).count();
    let none_inside: usize = table(&p("s.csv"))[0]["voxels"].parse().unwrap();
    assert_eq!(segmented + none_inside, modelled);
}

#[test]
fn bad_segmentation_requests_fail_clearly() {
    let dir = common::tempdir();
    let p = |name: &str| dir.path().join(name);
    let (cache, seg) = (arg(&p("cache")), arg(&p("s.nii.gz")));
    let base = ["export", "phantom", "--dims", "8,8,8", "--cache", &cache];
    let with = |extra: &[&str]| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        common::run(&args)
    };
    // Without a preset clap refuses the request (exit code 2).
    let out = with(&["--segmentation", &seg]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--tf"));
    common::assert_clean_failure(
        &with(&["--segmentation", &seg, "--tf", &arg(&p("missing.json"))]),
        "missing.json",
    );
    std::fs::write(p("empty.json"), r#"{"version": 1, "widgets": []}"#).unwrap();
    let empty = arg(&p("empty.json"));
    common::assert_clean_failure(
        &with(&["--segmentation", &seg, "--tf", &empty]),
        "no widgets",
    );
    std::fs::write(
        p("one.json"),
        r#"{"version": 1, "widgets": [{"kind": "rectangle", "min": [0, 0], "max": [1, 1],
            "colour": [1, 0, 0], "opacity": 1}]}"#,
    )
    .unwrap();
    let one = arg(&p("one.json"));
    common::assert_clean_failure(
        &with(&["--segmentation", &seg, "--tf", &one, "--tf-level", "0"]),
        "landmark level",
    );
    assert!(!p("s.nii.gz").exists(), "no file from a refused request");
}
