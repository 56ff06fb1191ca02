//! Intensities, channel names and label descriptions through the command line: percentile
//! clipping and arcsinh as `export` writes them, `--channel-names`, `--label-names` and
//! `--background-label` as `info` reports them, and the labels TF they colour.

use hsne_volume::pipeline::DefaultColours;
use hsne_volume::tf::labels::LabelTf;
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::{ClipPercentiles, Cofactor, LabelInfo, LabelTable, Normalisation};
use std::path::Path;

mod common;

const DIMS: [usize; 3] = [6, 5, 4];

fn phantom() -> hsne_volume::volume::Volume {
    generate(&PhantomParams {
        dims: DIMS,
        channels: 3,
        seed: 1,
    })
    .unwrap()
}

/// `export phantom --dims 6,5,4 --channels 3 EXTRA --npy OUT`: the exported attributes.
fn exported(dir: &Path, extra: &[&str]) -> Vec<f32> {
    let out = dir.join("a.npy");
    let mut args = vec!["export", "phantom", "--dims", "6,5,4", "--channels", "3"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--npy", out.to_str().unwrap()]);
    let run = common::run(&args);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    common::npy_values_4byte(&out)
        .into_iter()
        .map(f32::from_le_bytes)
        .collect()
}

/// Asserts that clap refuses the value: exit code 2, the option and `needle` named.
fn assert_refused(args: &[&str], option: &str, needle: &str) {
    let out = common::run(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        stderr.contains(option) && stderr.contains(needle),
        "{args:?}: stderr lacks {option:?} or {needle:?}: {stderr}"
    );
}

fn info_json(args: &[&str]) -> serde_json::Value {
    let mut all = vec!["info"];
    all.extend_from_slice(args);
    all.push("--json");
    let out = common::run(&all);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn export_clips_before_it_normalises() {
    let dir = common::tempdir();
    // Clipping alone, then the default min–max after it: exactly the library's steps.
    let clip = ClipPercentiles::new(5.0, 95.0).unwrap();
    let mut want = phantom();
    want.clip_percentiles(&clip);
    let clipped = exported(
        dir.path(),
        &["--clip-percentile", "5,95", "--normalise", "none"],
    );
    assert_eq!(clipped, want.attributes_slice());
    want.normalise(Normalisation::MinMax);
    let normalised = exported(dir.path(), &["--clip-percentile", "5,95"]);
    assert_eq!(normalised, want.attributes_slice());
    // 0,100 changes nothing; the clipped channels differ from the raw ones.
    let raw = exported(dir.path(), &["--normalise", "none"]);
    let identity = exported(
        dir.path(),
        &["--clip-percentile", "0,100", "--normalise", "none"],
    );
    assert_eq!(identity, raw);
    assert_eq!(raw, phantom().attributes_slice());
    assert_ne!(clipped, raw);
}

#[test]
fn export_applies_arcsinh_then_min_max() {
    let dir = common::tempdir();
    let got = exported(dir.path(), &["--normalise", "asinh:5"]);
    let mut want = phantom();
    want.asinh(Cofactor::new(5.0).unwrap());
    want.normalise(Normalisation::MinMax);
    assert_eq!(got, want.attributes_slice());
    assert!(got.iter().all(|v| (0.0..=1.0).contains(v)));
    // With clipping first, in that order.
    let both = exported(
        dir.path(),
        &["--clip-percentile", "0.5,99.5", "--normalise", "asinh:0.25"],
    );
    let mut want = phantom();
    want.clip_percentiles(&ClipPercentiles::new(0.5, 99.5).unwrap());
    want.asinh(Cofactor::new(0.25).unwrap());
    want.normalise(Normalisation::MinMax);
    assert_eq!(both, want.attributes_slice());
}

#[test]
fn bad_percentiles_and_normalisations_are_refused_by_name() {
    // As two arguments (a value may start with a hyphen) and as `--option=value`.
    let check = |option: &str, value: &str, needle: &str| {
        let joined = format!("{option}={value}");
        for tail in [vec![option, value], vec![joined.as_str()]] {
            let mut args = vec!["info", "phantom", "--dims", "4,4,4"];
            args.extend(tail);
            assert_refused(&args, option, needle);
        }
    };
    for (value, needle) in [
        ("99,1", "below"),
        ("5,5", "below"),
        ("-1,50", "[0, 100]"),
        ("0,100.5", "[0, 100]"),
        ("nan,50", "[0, 100]"),
        ("50", "LO,HI"),
        ("1,2,3", "LO,HI"),
        ("a,5", "not a number"),
    ] {
        check("--clip-percentile", value, needle);
    }
    for (value, needle) in [
        ("asinh:0", "positive and finite"),
        ("asinh:-1", "positive and finite"),
        ("asinh:inf", "positive and finite"),
        ("asinh:nan", "positive and finite"),
        ("asinh:", "not a number"),
        ("asinh:five", "not a number"),
        ("asinh", "needs a cofactor"),
        ("log", "not a normalisation"),
    ] {
        check("--normalise", value, needle);
    }
}

#[test]
fn channel_names_replace_the_loaded_ones() {
    let base = ["phantom", "--dims", "4,4,4", "--channels", "3"];
    let with = |names: &'static str| {
        let mut a = base.to_vec();
        a.extend(["--channel-names", names]);
        a
    };
    let got = info_json(&with("CD3, CD20,DNA 1"));
    assert_eq!(
        got["channel_names"],
        serde_json::json!(["CD3", "CD20", "DNA 1"])
    );
    let mut args = vec!["info"];
    args.extend(with("a,b"));
    common::assert_clean_failure(&common::run(&args), "gives 2 name(s) but the data has 3");
    let mut args = vec!["info"];
    args.extend(with("a,,c"));
    assert_refused(&args, "--channel-names", "empty");
    let mut args = vec!["info"];
    args.extend(with("a,b,a"));
    assert_refused(&args, "--channel-names", "twice");
    // The text output shows them too.
    let mut args = vec!["info"];
    args.extend(with("CD3,CD20,DNA1"));
    let out = common::run(&args);
    assert!(String::from_utf8_lossy(&out.stdout).contains("CD20"));
}

/// A 5×5×5 label volume of 0 (most voxels), 3, 7 and a huge label, beside the 5×5×5 fixture.
fn write_labels(dir: &Path) -> String {
    let mut labels = vec![0i32; 125];
    labels[..10].fill(3);
    labels[10..12].fill(7);
    labels[124] = 2_000_000_000;
    let p = dir.join("labels.nii.gz");
    common::write_nifti(&p, [5, 5, 5], &labels);
    p.to_string_lossy().into_owned()
}

#[test]
fn info_lists_the_labels_present_with_counts_and_names() {
    let dir = common::tempdir();
    let labels = write_labels(dir.path());
    let data = common::data("int32_3d.nii.gz");
    let data = data.to_str().unwrap();
    let names = dir.path().join("names.txt");
    std::fs::write(
        &names,
        "# ITK-SnAP Label Description File\n\
         0 0 0 0 0 0 0 \"Clear Label\"\n\
         3 255 128 0 1 1 1 \"grey matter\"\n\
         9 1 2 3 1 1 1 \"absent\"\n",
    )
    .unwrap();
    let names = names.to_str().unwrap();
    let got = info_json(&[data, "--label-file", &labels, "--label-names", names]);
    assert_eq!(got["background_label"], 0);
    assert_eq!(
        got["labels"],
        serde_json::json!([
            {"label": 0, "voxels": 112, "name": "Clear Label"},
            {"label": 3, "voxels": 10, "name": "grey matter"},
            {"label": 7, "voxels": 2, "name": null},
            {"label": 2_000_000_000u32, "voxels": 1, "name": null},
        ])
    );
    // JSON names, another background, or none.
    let json = dir.path().join("names.json");
    std::fs::write(&json, r#"{"7": "vessel", "2000000000": "huge"}"#).unwrap();
    let json = json.to_str().unwrap();
    let got = info_json(&[
        data,
        "--label-file",
        &labels,
        "--label-names",
        json,
        "--background-label",
        "7",
    ]);
    assert_eq!(got["background_label"], 7);
    assert_eq!(got["labels"][2]["name"], "vessel");
    assert_eq!(got["labels"][3]["name"], "huge");
    let got = info_json(&[data, "--label-file", &labels, "--background-label", "none"]);
    assert!(got["background_label"].is_null());
    // The text output lists them, the background marked.
    let out = common::run(&[
        "info",
        data,
        "--label-file",
        &labels,
        "--label-names",
        names,
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("4 present, background 0") && text.contains("grey matter"),
        "{text}"
    );
    assert!(text.contains("0*"), "the background is marked: {text}");
    // Many labels: the text lists the first 64, the JSON all.
    let many = dir.path().join("many.nii.gz");
    common::write_nifti(&many, [5, 5, 5], &(0..125).collect::<Vec<i32>>());
    let many = many.to_str().unwrap();
    let out = common::run(&["info", data, "--label-file", many]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("… and 61 more labels"), "{text}");
    let got = info_json(&[data, "--label-file", many]);
    assert_eq!(got["labels"].as_array().unwrap().len(), 125);
}

#[test]
fn the_phantom_names_its_classes() {
    let got = info_json(&["phantom", "--dims", "12,12,12"]);
    let names: Vec<&str> = got["labels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    assert_eq!(names[..2], ["background", "tissue_a"]);
    // A label file on the phantom's grid replaces its labels and so its names.
    let dir = common::tempdir();
    let labels = write_labels(dir.path());
    let got = info_json(&["phantom", "--dims", "5,5,5", "--label-file", &labels]);
    assert!(got["labels"][0]["name"].is_null());
}

#[test]
fn bad_label_options_are_refused_clearly() {
    let dir = common::tempdir();
    let labels = write_labels(dir.path());
    let data = common::data("int32_3d.nii.gz");
    let data = data.to_str().unwrap();
    let bad = dir.path().join("bad.txt");
    std::fs::write(&bad, "1 0 0 0 1 1 1 \"a\"\n\n2 0 300 0 1 1 1 \"b\"\n").unwrap();
    let bad = bad.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["info", data];
        args.extend_from_slice(extra);
        common::run(&args)
    };
    common::assert_clean_failure(
        &run(&["--label-file", &labels, "--label-names", bad]),
        "line 3: -G- \"300\"",
    );
    common::assert_clean_failure(
        &run(&[
            "--label-file",
            &labels,
            "--label-names",
            "/no/such/names.json",
        ]),
        "--label-names",
    );
    common::assert_clean_failure(&run(&["--label-names", bad]), "need labelled data");
    common::assert_clean_failure(&run(&["--background-label", "0"]), "need labelled data");
    common::assert_clean_failure(
        &run(&["--label-file", &labels, "--background-label", "9"]),
        "no voxel has label 9",
    );
    for value in ["-1", "2147483648", "1.5", "None"] {
        assert_refused(
            &["info", data, "--background-label", value],
            "--background-label",
            "nor `none`",
        );
    }
    // A label volume on another grid.
    let small = dir.path().join("small.nii.gz");
    common::write_nifti(&small, [4, 5, 5], &vec![1i32; 100]);
    common::assert_clean_failure(
        &run(&["--label-file", small.to_str().unwrap()]),
        "have grid",
    );
}

#[test]
fn the_labels_tf_takes_the_file_s_colours_and_background() {
    let volume = generate(&PhantomParams {
        dims: [8, 8, 8],
        channels: 2,
        seed: 3,
    })
    .unwrap();
    let labels = volume.labels().unwrap().to_vec();
    // The phantom's names change none of its colours.
    assert_eq!(
        LabelTf::of_volume(&volume).unwrap(),
        LabelTf::for_labels(&labels)
    );
    let mut entries = std::collections::BTreeMap::new();
    entries.insert(
        1,
        LabelInfo {
            name: "tissue".into(),
            rgb: Some([255, 0, 51]),
        },
    );
    let table = LabelTable::default().with_entries(entries);
    let tf = LabelTf::for_table(&labels, &table);
    assert_eq!(tf.colour(1), [1.0, 0.0, 0.2, LabelTf::PHANTOM_OPACITY]);
    assert_eq!(tf.colour(2), LabelTf::for_labels(&labels).colour(2));
    assert_eq!(tf.colour(0)[3], 0.0);
    // Another background; none at all.
    let tf = LabelTf::for_table(&labels, &table.clone().with_background(Some(2)));
    assert_eq!(
        (tf.colour(0)[3], tf.colour(2)[3]),
        (LabelTf::PHANTOM_OPACITY, 0.0)
    );
    let tf = LabelTf::for_table(&labels, &table.clone().with_background(None));
    assert!(labels
        .iter()
        .all(|&l| tf.colour(l)[3] == LabelTf::PHANTOM_OPACITY));
    // Sparse labels take the file's colours and the background too.
    let sparse = [0u32, 2_000_000_000, 5];
    let mut entries = std::collections::BTreeMap::new();
    entries.insert(
        2_000_000_000,
        LabelInfo {
            name: "huge".into(),
            rgb: Some([0, 255, 0]),
        },
    );
    let table = LabelTable::default().with_entries(entries);
    let tf = LabelTf::for_table(&sparse, &table);
    assert_eq!(
        tf.colour(2_000_000_000),
        [0.0, 1.0, 0.0, LabelTf::PHANTOM_OPACITY]
    );
    let tf = LabelTf::for_table(&sparse, &table.with_background(Some(2_000_000_000)));
    assert_eq!(tf.colour(2_000_000_000)[3], 0.0);
    assert_eq!(tf.colour(0)[3], LabelTf::PHANTOM_OPACITY);
    // The levels' default colours follow the volume's table.
    let volume = volume.with_label_table(LabelTable::default().with_background(None));
    let DefaultColours::Labels(tf) = DefaultColours::of(&volume) else {
        panic!("labelled data opens with the labels TF");
    };
    assert_eq!(tf.colour(0)[3], LabelTf::PHANTOM_OPACITY);
}
