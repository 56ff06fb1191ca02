//! Bad input gives a clear message and exit code 1, never a panic, and writes nothing.

mod common;

use std::path::Path;

/// Runs `export DATA... --npy OUT` and checks it fails cleanly without creating OUT.
fn export_fails(data: &[&Path], needle: &str) {
    let dir = common::tempdir();
    let out_path = dir.path().join("out.npy");
    let mut args = vec!["export".to_string()];
    args.extend(data.iter().map(|p| p.to_str().unwrap().to_string()));
    args.extend(["--npy".into(), out_path.to_str().unwrap().into()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = common::run(&args);
    common::assert_clean_failure(&out, needle);
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "something was written: {left:?}");
}

/// A copy of a fixture's bytes, changed by `edit`, written to a temp file.
fn edited(
    name: &str,
    new_name: &str,
    edit: impl FnOnce(&mut Vec<u8>),
) -> (common::TempDir, std::path::PathBuf) {
    let mut bytes = std::fs::read(common::data(name)).unwrap();
    edit(&mut bytes);
    let dir = common::tempdir();
    let path = dir.path().join(new_name);
    std::fs::write(&path, bytes).unwrap();
    (dir, path)
}

/// Sets NIfTI header dims (little-endian file): dim[0..8] live at byte 40.
fn set_dims(bytes: &mut [u8], dims: &[i16]) {
    for (i, d) in dims.iter().enumerate() {
        bytes[40 + 2 * i..42 + 2 * i].copy_from_slice(&d.to_le_bytes());
    }
}

#[test]
fn missing_file() {
    export_fails(&[Path::new("/nonexistent/volume.nii.gz")], "cannot open");
}

#[test]
fn not_a_nifti() {
    let (_d, p) = edited("uint8_slope.nii", "notes.nii", |b| {
        *b = b"this is a text file, not a volume\n".repeat(20);
    });
    export_fails(&[&p], "not a valid NIfTI");
}

#[test]
fn truncated_nii() {
    let (_d, p) = edited("float64_aniso.nii", "cut.nii", |b| {
        b.truncate(b.len() - 100)
    });
    export_fails(&[&p], "truncated");
}

#[test]
fn truncated_gzip() {
    let (_d, p) = edited("int16_4d_64ch.nii.gz", "cut.nii.gz", |b| {
        b.truncate(b.len() / 2)
    });
    export_fails(&[&p], "gzip");
}

#[test]
fn corrupt_gzip() {
    let (_d, p) = edited("int16_4d_64ch.nii.gz", "corrupt.nii.gz", |b| {
        let n = b.len();
        for x in &mut b[n / 3..n / 3 + 64] {
            *x ^= 0x5a;
        }
    });
    export_fails(&[&p], "cannot read");
}

#[test]
fn absurd_header_dims_are_refused_before_allocating() {
    let (_d, p) = edited("float64_aniso.nii", "huge.nii", |b| {
        set_dims(b, &[4, 30000, 30000, 30000, 64, 1, 1, 1]);
    });
    export_fails(&[&p], "would need");
    // The message says how much.
    let out = common::run(&["info", p.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("PiB") || stderr.contains("EiB") || stderr.contains("TiB"),
        "{stderr}"
    );
}

#[test]
fn zero_sized_dims() {
    let (_d, p) = edited("float64_aniso.nii", "zero.nii", |b| {
        set_dims(b, &[3, 5, 0, 3, 1, 1, 1, 1])
    });
    export_fails(&[&p], "zero-sized");
    let out = common::run(&["info", "phantom", "--dims", "4,0,4"]);
    common::assert_clean_failure(&out, "zero-sized");
}

#[test]
fn channel_grids_that_do_not_match() {
    export_fails(
        &[
            &common::data("int32_3d.nii.gz"),
            &common::data("uint16_3d.nii.gz"),
        ],
        "grids do not match",
    );
}

#[test]
fn nan_and_inf_voxels_are_counted_and_can_be_replaced() {
    export_fails(&[&common::data("nonfinite.nii.gz")], "3 voxel value(s)");
    let dir = common::tempdir();
    let out_path = dir.path().join("fixed.npy");
    let out = common::run(&[
        "export",
        common::data("nonfinite.nii.gz").to_str().unwrap(),
        "--replace-non-finite",
        "--npy",
        out_path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&out_path).unwrap();
    let values: Vec<f32> = bytes[128..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(values.len(), 64);
    assert!(values.iter().all(|v| v.is_finite()));
}

#[test]
fn bad_raw_sidecars() {
    let dir = common::tempdir();
    let json = dir.path().join("v.json");
    std::fs::write(
        &json,
        r#"{"dims": [4, 4, 4], "dtype": "uint16", "channels": 2}"#,
    )
    .unwrap();
    std::fs::write(dir.path().join("v.raw"), vec![0u8; 4 * 4 * 4 * 2 * 2 - 6]).unwrap();
    export_fails(&[&json], "truncated");
    std::fs::write(&json, r#"{"dims": [4, 4], "dtype": "uint16"}"#).unwrap();
    export_fails(&[&json], "sidecar");
    std::fs::write(
        &json,
        r#"{"dims": [100000, 100000, 100000], "dtype": "float32", "channels": 50}"#,
    )
    .unwrap();
    export_fails(&[&json], "would need");
}

#[test]
fn phantom_refuses_bad_sizes_and_writes_nothing() {
    let dir = common::tempdir();
    let out_dir = dir.path().join("ph");
    for dims in ["0,4,4", "100000,100000,100000"] {
        let out = common::run(&[
            "phantom",
            "--out",
            out_dir.to_str().unwrap(),
            "--dims",
            dims,
        ]);
        common::assert_clean_failure(
            &out,
            if dims.starts_with('0') {
                "zero-sized"
            } else {
                "would need"
            },
        );
        assert!(!out_dir.exists(), "{dims}: output folder was created");
    }
    let out = common::run(&[
        "phantom",
        "--out",
        out_dir.to_str().unwrap(),
        "--channels",
        "0",
    ]);
    common::assert_clean_failure(&out, "at least one channel");
}

#[test]
fn export_without_an_output_or_labels_says_so() {
    let out = common::run(&["export", "phantom", "--dims", "4,4,4"]);
    common::assert_clean_failure(&out, "nothing to export");
    let dir = common::tempdir();
    let p = dir.path().join("l.npy");
    let out = common::run(&[
        "export",
        common::data("uint16_3d.nii.gz").to_str().unwrap(),
        "--labels",
        p.to_str().unwrap(),
    ]);
    common::assert_clean_failure(&out, "needs labelled data");
    assert!(!p.exists());
}

/// Sets NIfTI header pixdim[i] (little-endian file): pixdim[0..8] live at byte 76.
fn set_pixdim(bytes: &mut [u8], i: usize, value: f32) {
    bytes[76 + 4 * i..80 + 4 * i].copy_from_slice(&value.to_le_bytes());
}

#[test]
fn nifti_spacing_that_is_not_positive_and_finite_is_refused_naming_the_axis() {
    for (i, axis, value) in [
        (1, "x", 0.0),
        (2, "y", -0.75),
        (3, "z", f32::NAN),
        (2, "y", f32::INFINITY),
        (1, "x", -0.0),
    ] {
        let (_d, p) = edited("float64_aniso.nii", "spacing.nii", |b| {
            set_pixdim(b, i, value)
        });
        let needle = format!("pixdim[{i}]");
        export_fails(&[&p], &needle);
        let out = common::run(&["info", p.to_str().unwrap()]);
        common::assert_clean_failure(&out, &needle);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("spacing.nii") && stderr.contains(&format!("the {axis} spacing")),
            "pixdim[{i}] = {value}: {stderr}"
        );
    }
}

#[test]
fn nifti_spacing_of_an_axis_the_file_does_not_have_is_one() {
    // A 2D file (dim[0] = 2): pixdim[3] does not describe the file, so 0 there is no error and
    // the z spacing is 1, as for the missing dims.
    let (_d, p) = edited("float64_aniso.nii", "flat.nii", |b| {
        set_dims(b, &[2, 5, 12, 1, 1, 1, 1, 1]);
        set_pixdim(b, 3, 0.0);
    });
    let out = common::run(&["info", "--json", p.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["dims"], serde_json::json!([5, 12, 1]));
    assert_eq!(got["spacing"], serde_json::json!([0.5, 0.75, 1.0]));
}

#[test]
fn raw_sidecar_spacing_that_is_not_positive_is_refused_naming_the_file_and_axis() {
    let dir = common::tempdir();
    let json = dir.path().join("v.json");
    std::fs::write(dir.path().join("v.raw"), vec![0u8; 8]).unwrap();
    for (spacing, axis) in [
        ("[1, 0, 1]", "y"),
        ("[-1, 1, 1]", "x"),
        ("[1, 1, 1e39]", "z"),
    ] {
        std::fs::write(
            &json,
            format!(r#"{{"dims": [2, 2, 2], "dtype": "uint8", "spacing": {spacing}}}"#),
        )
        .unwrap();
        export_fails(&[&json], &format!("the {axis} spacing"));
        let out = common::run(&["info", json.to_str().unwrap()]);
        common::assert_clean_failure(&out, "v.json");
    }
}

#[test]
fn negative_too_large_and_fractional_labels_are_refused() {
    let dir = common::tempdir();
    let out = dir.path().join("labels.npy");
    let mut ints = vec![0i32; 125];
    ints[7] = -1;
    let p = dir.path().join("negative.nii.gz");
    common::write_nifti(&p, [5, 5, 5], &ints);
    let got = common::export_labels(&p, &out);
    common::assert_clean_failure(&got, "negative");
    common::assert_clean_failure(&got, "negative.nii.gz");
    let mut wide = vec![0u32; 125];
    wide[3] = 1 << 31;
    let p = dir.path().join("wide.nii");
    common::write_nifti(&p, [5, 5, 5], &wide);
    common::assert_clean_failure(&common::export_labels(&p, &out), "2147483647");
    let mut wide = vec![0i64; 125];
    wide[124] = i64::MAX;
    let p = dir.path().join("wide64.nii");
    common::write_nifti(&p, [5, 5, 5], &wide);
    common::assert_clean_failure(&common::export_labels(&p, &out), "2147483647");
    let mut floats = vec![0f32; 125];
    floats[1] = 2.5;
    let p = dir.path().join("fraction.nii");
    common::write_nifti(&p, [5, 5, 5], &floats);
    common::assert_clean_failure(&common::export_labels(&p, &out), "not a whole number");
    // Above 2^24 float32 cannot tell neighbouring integers apart: refused, not rounded.
    floats[1] = 16_777_218.0;
    common::write_nifti(&p, [5, 5, 5], &floats);
    common::assert_clean_failure(&common::export_labels(&p, &out), "float32");
    assert!(!out.exists());
}

#[test]
fn phantom_sides_whose_product_overflows_are_refused() {
    // 2^63 · 2^63 · 4 = 2^128 wraps to 0 in unchecked u128 arithmetic.
    let out = common::run(&[
        "info",
        "phantom",
        "--dims",
        "9223372036854775808,9223372036854775808,4",
    ]);
    common::assert_clean_failure(&out, "would need");
}

#[test]
fn header_bitpix_that_contradicts_the_datatype_is_not_trusted() {
    // float64 data with bitpix 8: the datatype decides how many bytes the voxels take.
    let (_d, p) = edited("float64_aniso.nii", "bitpix.nii", |b| {
        b[72..74].copy_from_slice(&8i16.to_le_bytes())
    });
    let out = common::run(&["info", "--json", p.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let want = common::run(&[
        "info",
        "--json",
        common::data("float64_aniso.nii").to_str().unwrap(),
    ]);
    let (got, want): (serde_json::Value, serde_json::Value) = (
        serde_json::from_slice(&out.stdout).unwrap(),
        serde_json::from_slice(&want.stdout).unwrap(),
    );
    assert_eq!(got["ranges"], want["ranges"]);
}

#[test]
fn header_vox_offset_that_is_not_a_byte_position_is_refused() {
    for value in [f32::NAN, -352.0, 400.5] {
        let (_d, p) = edited("float64_aniso.nii", "offset.nii", |b| {
            b[108..112].copy_from_slice(&value.to_le_bytes())
        });
        export_fails(&[&p], "vox_offset");
    }
    // Past the end of the file: truncated.
    let (_d, p) = edited("float64_aniso.nii", "offset.nii", |b| {
        b[108..112].copy_from_slice(&1e9f32.to_le_bytes())
    });
    export_fails(&[&p], "truncated");
}

#[test]
fn raw_sidecar_dims_whose_product_overflows_are_refused() {
    // 2^63 · 2^63 · 4 = 2^128 wrapped to 0 voxels, which an empty data file then matched.
    let dir = common::tempdir();
    let json = dir.path().join("v.json");
    std::fs::write(
        &json,
        r#"{"dims": [9223372036854775808, 9223372036854775808, 4], "dtype": "uint8"}"#,
    )
    .unwrap();
    std::fs::write(dir.path().join("v.raw"), []).unwrap();
    export_fails(&[&json], "would need");
}
