//! `info --json` on NIfTI files written by nibabel (tests/data, made by
//! scripts/make_nifti_fixtures.py) reports what nibabel reads from them.

mod common;

use serde_json::Value;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-5 * b.abs().max(1.0)
}

#[test]
fn info_matches_nibabel_on_every_fixture() {
    let expected: Value = serde_json::from_str(
        &std::fs::read_to_string(common::data("nibabel_expected.json")).unwrap(),
    )
    .unwrap();
    let mut checked = 0;
    for (name, want) in expected.as_object().unwrap() {
        if want["nonfinite"].as_u64().unwrap() > 0 {
            continue;
        }
        let path = common::data(name);
        let out = common::run(&["info", "--json", path.to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let got: Value = serde_json::from_slice(&out.stdout).unwrap();
        for key in ["dims", "voxels", "channels"] {
            assert_eq!(got[key], want[key], "{name}: {key}");
        }
        for (g, w) in got["spacing"]
            .as_array()
            .unwrap()
            .iter()
            .zip(want["spacing"].as_array().unwrap())
        {
            assert!(
                close(g.as_f64().unwrap(), w.as_f64().unwrap()),
                "{name}: spacing {g} vs {w}"
            );
        }
        let (gr, wr) = (
            got["ranges"].as_array().unwrap(),
            want["ranges"].as_array().unwrap(),
        );
        assert_eq!(gr.len(), wr.len(), "{name}: range count");
        for (c, (g, w)) in gr.iter().zip(wr).enumerate() {
            for k in 0..2 {
                let (g, w) = (g[k].as_f64().unwrap(), w[k].as_f64().unwrap());
                assert!(close(g, w), "{name} channel {c}: {g} vs nibabel {w}");
            }
        }
        assert_eq!(
            got["channel_names"].as_array().unwrap().len() as u64,
            want["channels"].as_u64().unwrap()
        );
        checked += 1;
    }
    // The required cases must all be among them.
    assert!(checked >= 9, "only {checked} fixtures checked");
    let want = &expected["int16_4d_64ch.nii.gz"];
    assert!(want["channels"].as_u64().unwrap() > 60 && want["datatype"] == "int16");
    assert!(
        expected["scaled_int16.nii.gz"]["scl_slope"]
            .as_f64()
            .unwrap()
            != 1.0
    );
    assert_eq!(
        expected["float64_aniso.nii"]["spacing"],
        serde_json::json!([0.5, 0.75, 2.0])
    );
}

#[test]
fn info_reports_spacing_unit_and_human_table() {
    let out = common::run(&[
        "info",
        "--json",
        common::data("float64_aniso.nii").to_str().unwrap(),
    ]);
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["spacing_unit"], "um");
    let out = common::run(&[
        "info",
        common::data("int16_4d_64ch.nii.gz").to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    assert!(
        text.contains("channels  64") && text.contains("int16_4d_64ch[63]"),
        "{text}"
    );
}

#[test]
fn several_files_are_channels_of_one_volume() {
    let a = common::data("int32_3d.nii.gz");
    let b = common::data("float32_4d.nii.gz");
    let c = common::data("float32_5x5x5.nii.gz");
    let out = common::run(&[
        "info",
        "--json",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        c.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["channels"], 4);
    assert_eq!(got["dims"], serde_json::json!([5, 5, 5]));
}

#[test]
fn phantom_word_works_as_data() {
    let out = common::run(&[
        "info",
        "--json",
        "phantom",
        "--dims",
        "8,7,6",
        "--channels",
        "5",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["dims"], serde_json::json!([8, 7, 6]));
    assert_eq!(got["voxels"], 336);
    assert_eq!(got["channels"], 5);
    assert_eq!(got["labelled"], true);
}

#[test]
fn integer_labels_above_2_pow_24_stay_distinct() {
    let dir = common::tempdir();
    let mut labels = vec![3i32; 125];
    labels[0] = 16_777_216;
    labels[1] = 16_777_217;
    labels[2] = i32::MAX;
    let p = dir.path().join("big_labels.nii.gz");
    common::write_nifti(&p, [5, 5, 5], &labels);
    let (_, read) = hsne_volume::volume::nifti_io::read_labels(&p).unwrap();
    let want: Vec<u32> = labels.iter().map(|&l| l as u32).collect();
    assert_eq!(read, want);
    // End to end: exported as int32 .npy, still distinct.
    let out = dir.path().join("labels.npy");
    let run = common::export_labels(&p, &out);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let exported: Vec<i32> = common::npy_values_4byte(&out)
        .into_iter()
        .map(i32::from_le_bytes)
        .collect();
    assert_eq!(exported, labels);
}

#[test]
fn labels_of_every_integer_datatype_and_exact_floats_read_exactly() {
    use hsne_volume::volume::nifti_io::read_labels;
    let dir = common::tempdir();
    let want: Vec<u32> = (0..60).map(|i| i * 2).collect();
    let p = dir.path().join("l.nii");
    macro_rules! check {
        ($ty:ty) => {{
            let values: Vec<$ty> = want.iter().map(|&l| l as $ty).collect();
            common::write_nifti(&p, [5, 4, 3], &values);
            let (info, got) = read_labels(&p).unwrap();
            assert_eq!(got, want, "{}", stringify!($ty));
            assert_eq!(info.dims, [5, 4, 3]);
        }};
    }
    check!(u8);
    check!(i8);
    check!(u16);
    check!(i16);
    check!(u32);
    check!(i32);
    check!(u64);
    check!(i64);
    check!(f32);
    check!(f64);
    // float64 holds every label up to 2^31 - 1 exactly.
    let mut wide = vec![0f64; 60];
    wide[5] = 2_147_483_647.0;
    wide[6] = 16_777_217.0;
    common::write_nifti(&p, [5, 4, 3], &wide);
    let (_, got) = read_labels(&p).unwrap();
    assert_eq!((got[5], got[6]), (2_147_483_647, 16_777_217));
}

#[test]
fn a_hdr_img_pair_reads_like_a_single_file() {
    use hsne_volume::volume::nifti_io::read_volume;
    let dir = common::tempdir();
    let values: Vec<f32> = (0..60).map(|i| i as f32 * 0.5 - 7.0).collect();
    let single = dir.path().join("one.nii");
    let pair = dir.path().join("two.hdr");
    common::write_nifti(&single, [5, 4, 3], &values);
    common::write_nifti(&pair, [5, 4, 3], &values);
    assert!(dir.path().join("two.img").is_file());
    let (a, b) = (
        read_volume(&single, false).unwrap(),
        read_volume(&pair, false).unwrap(),
    );
    assert_eq!(a.attributes(), b.attributes());
    assert_eq!(a.attributes_slice(), &values[..]);
    std::fs::remove_file(dir.path().join("two.img")).unwrap();
    let err = read_volume(&pair, false).unwrap_err().to_string();
    assert!(err.contains("two.img"), "{err}");
}
