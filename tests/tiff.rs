//! TIFF, BigTIFF, OME-TIFF and ImageJ files written by tifffile (tests/data, made by
//! scripts/make_tiff_fixtures.py): `info --json` and the loaded volume report what tifffile
//! reads from them, voxel for voxel; damaged files are refused with a clear message.

mod common;

use hsne_volume::volume::tiff_io::{self, TiffLayout};
use hsne_volume::volume::VolumeError;
use serde_json::Value;
use std::path::Path;

fn expected() -> serde_json::Map<String, Value> {
    let text = std::fs::read_to_string(common::data("tiff_expected.json")).unwrap();
    serde_json::from_str::<Value>(&text)
        .unwrap()
        .as_object()
        .unwrap()
        .clone()
}

/// `a` and `b` as float32, equal.
fn same_f32(a: &Value, b: &Value) -> bool {
    a.as_f64().unwrap() as f32 == b.as_f64().unwrap() as f32
}

/// The names a file without channel names gets: its stem, indexed when there are several.
fn default_names(name: &str, channels: u64) -> Vec<String> {
    let stem = name
        .trim_end_matches(".tif")
        .trim_end_matches(".ome")
        .to_string();
    if channels == 1 {
        vec![stem]
    } else {
        (0..channels).map(|c| format!("{stem}[{c}]")).collect()
    }
}

fn check_info(name: &str, want: &Value, got: &Value) {
    for key in ["dims", "voxels", "channels", "spacing_unit"] {
        assert_eq!(got[key], want[key], "{name}: {key}");
    }
    for (g, w) in got["spacing"]
        .as_array()
        .unwrap()
        .iter()
        .zip(want["spacing"].as_array().unwrap())
    {
        assert!(same_f32(g, w), "{name}: spacing {g} vs tifffile {w}");
    }
    let names: Vec<String> = match want["channel_names"].as_array() {
        Some(n) => n.iter().map(|v| v.as_str().unwrap().to_string()).collect(),
        None => default_names(name, want["channels"].as_u64().unwrap()),
    };
    assert_eq!(got["channel_names"], serde_json::json!(names), "{name}");
    let (gr, wr) = (
        got["ranges"].as_array().unwrap(),
        want["ranges"].as_array().unwrap(),
    );
    assert_eq!(gr.len(), wr.len(), "{name}: range count");
    for (c, (g, w)) in gr.iter().zip(wr).enumerate() {
        for k in 0..2 {
            assert!(
                same_f32(&g[k], &w[k]),
                "{name} channel {c}: {} vs tifffile {}",
                g[k],
                w[k]
            );
        }
    }
}

#[test]
fn info_matches_tifffile_on_every_fixture() {
    let expected = expected();
    let mut checked = 0;
    for (name, want) in &expected {
        if want["nonfinite"].as_u64().unwrap() > 0 {
            continue;
        }
        let out = common::run(&["info", "--json", common::data(name).to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        check_info(name, want, &serde_json::from_slice(&out.stdout).unwrap());
        checked += 1;
    }
    assert!(checked >= 10, "only {checked} fixtures checked");
    // The cases are all among them.
    let has = |key: &str, value: Value| expected.values().any(|w| w[key] == value);
    assert!(has("bigtiff", Value::Bool(true)) && has("byteorder", ">".into()));
    assert!(has("planarconfig", "separate".into()) && has("tiled", Value::Bool(true)));
    for c in ["none", "lzw", "adobe_deflate", "packbits"] {
        assert!(has("compression", c.into()), "{c}");
    }
    for t in [
        "uint8", "uint16", "uint32", "int8", "int16", "int32", "float32", "float64",
    ] {
        assert!(has("dtype", t.into()), "{t}");
    }
}

#[test]
fn volumes_match_tifffile_voxel_by_voxel() {
    for (name, want) in &expected() {
        let v = tiff_io::read_volume(&common::data(name), true).unwrap();
        let d = v.channel_count();
        for pick in want["voxels_xyzc"].as_array().unwrap() {
            let p: Vec<usize> = (0..4).map(|k| pick[k].as_u64().unwrap() as usize).collect();
            let got = v.voxel(v.index(p[0], p[1], p[2]))[p[3]];
            // null: a non-finite value, replaced by 0.
            let want = pick[4].as_f64().unwrap_or(0.0) as f32;
            assert_eq!(got, want, "{name}: voxel (x, y, z, c) = {p:?}");
        }
        let sum: f64 = v.attributes_slice().iter().map(|&a| a as f64).sum();
        let want_sum = want["sum"].as_f64().unwrap();
        assert!(
            (sum - want_sum).abs() <= 1e-9 * want_sum.abs().max(1.0),
            "{name}: sum {sum} vs tifffile {want_sum}"
        );
        assert_eq!(d as u64, want["channels"].as_u64().unwrap());
    }
}

#[test]
fn layouts_are_recognised() {
    let info = |name: &str| tiff_io::read_info(&common::data(name)).unwrap();
    assert_eq!(
        info("ome_zcyx_f32.ome.tif").layout,
        TiffLayout::Ome {
            dimension_order: "XYCZT".into()
        }
    );
    assert_eq!(
        info("ome_czyx_i32_lzw_tiled.ome.tif").layout,
        TiffLayout::Ome {
            dimension_order: "XYZCT".into()
        }
    );
    assert_eq!(info("imagej_hyperstack.tif").layout, TiffLayout::ImageJ);
    let plain = info("zstack_u16.tif");
    assert_eq!(plain.layout, TiffLayout::Plain);
    assert_eq!((plain.pages, plain.sample_type), (6, "uint16"));
}

#[test]
fn orientation_is_column_row_page() {
    // zstack_u16.tif holds (k · 997) mod 2^16 at numpy index [z, y, x], k = x + 9·(y + 7·z).
    let v = tiff_io::read_volume(&common::data("zstack_u16.tif"), false).unwrap();
    assert_eq!(v.dims(), [9, 7, 6]);
    for (x, y, z) in [(1, 0, 0), (0, 1, 0), (0, 0, 1), (8, 6, 5), (3, 2, 4)] {
        let k = x + 9 * (y + 7 * z);
        assert_eq!(v.voxel(v.index(x, y, z))[0], ((k * 997) % 65536) as f32);
    }
}

#[test]
fn non_finite_samples_are_refused_or_replaced() {
    let path = common::data("nonfinite_f32.tif");
    let out = common::run(&["info", path.to_str().unwrap()]);
    common::assert_clean_failure(&out, "3 voxel value(s)");
    common::assert_clean_failure(&out, "--replace-non-finite");
    let out = common::run(&[
        "info",
        "--json",
        "--replace-non-finite",
        path.to_str().unwrap(),
    ]);
    assert!(out.status.success());
}

#[test]
fn info_prints_the_unit_symbol() {
    let out = common::run(&[
        "info",
        common::data("ome_zcyx_f32.ome.tif").to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("spacing   0.65 × 0.5 × 2.5 µm\n"), "{text}");
    assert!(text.contains("DAPI") && text.contains("CD20"), "{text}");
    let out = common::run(&["info", common::data("zstack_u16.tif").to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("spacing   1 × 1 × 1\n"), "{text}");
}

#[test]
fn tiff_files_join_as_channels_and_grids_must_match() {
    let a = common::data("zstack_u16.tif");
    let out = common::run(&["info", "--json", a.to_str().unwrap(), a.to_str().unwrap()]);
    assert!(out.status.success());
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["channels"], 2);
    let b = common::data("planar_u8.tif");
    let out = common::run(&["info", a.to_str().unwrap(), b.to_str().unwrap()]);
    common::assert_clean_failure(&out, "channel grids do not match");
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn truncated_files_are_refused_cleanly() {
    let dir = common::tempdir();
    for (name, want) in &expected() {
        let bytes = std::fs::read(common::data(name)).unwrap();
        // Cut inside the header, the first directory, or the last pixel data.
        let data_end = want["data_end"].as_u64().unwrap() as usize;
        for keep in [0, 1, 4, 7, 8, 15, 20, 100, data_end / 2, data_end - 1] {
            let p = write(dir.path(), name, &bytes[..keep]);
            let err = tiff_io::read_volume(&p, true).unwrap_err();
            assert!(
                matches!(err, VolumeError::Read { .. } | VolumeError::Format { .. }),
                "{name} cut at {keep}: {err:?}"
            );
        }
        let p = write(dir.path(), name, &bytes[..data_end - 1]);
        let out = common::run(&["info", p.to_str().unwrap()]);
        common::assert_clean_failure(&out, "truncated");
    }
}

#[test]
fn garbage_is_refused_cleanly() {
    let dir = common::tempdir();
    let noise: Vec<u8> = (0..4000u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    let p = write(dir.path(), "noise.tif", &noise);
    common::assert_clean_failure(
        &common::run(&["info", p.to_str().unwrap()]),
        "is not a valid TIFF file",
    );
    let mut tiffish = b"II*\0".to_vec();
    tiffish.extend(&noise);
    let p = write(dir.path(), "tiffish.tiff", &tiffish);
    let out = common::run(&["info", p.to_str().unwrap()]);
    common::assert_clean_failure(&out, &p.display().to_string());
    let p = write(dir.path(), "empty.tif", b"");
    common::assert_clean_failure(&common::run(&["info", p.to_str().unwrap()]), "is empty");
}

/// The first directory's entry for `tag` in a little-endian classic TIFF: where its value
/// field is.
fn value_field(bytes: &[u8], tag: u16) -> usize {
    assert_eq!(&bytes[..4], b"II*\0");
    let ifd = u32::from_le_bytes(bytes[4..8].try_into().unwrap()) as usize;
    let n = u16::from_le_bytes(bytes[ifd..ifd + 2].try_into().unwrap()) as usize;
    (0..n)
        .map(|k| ifd + 2 + 12 * k)
        .find(|&e| u16::from_le_bytes(bytes[e..e + 2].try_into().unwrap()) == tag)
        .map(|e| e + 8)
        .expect("the tag is there")
}

#[test]
fn a_page_claiming_more_than_the_file_holds_is_refused_before_allocating() {
    let dir = common::tempdir();
    for name in ["zstack_u16.tif", "deflate_u32.tif"] {
        let mut bytes = std::fs::read(common::data(name)).unwrap();
        // ImageWidth (a SHORT or LONG, inline); more rows would contradict the strip count.
        let at = value_field(&bytes, 256);
        bytes[at..at + 2].copy_from_slice(&60000u16.to_le_bytes());
        let p = write(dir.path(), name, &bytes);
        let err = tiff_io::read_volume(&p, false).unwrap_err().to_string();
        assert!(
            err.contains("needs 840000 bytes") || err.contains("more than its"),
            "{name}: {err}"
        );
    }
}

/// The OME fixture with `from` replaced by `to` (same length) in its OME-XML.
fn edited_ome(dir: &Path, edits: &[(&str, &str)]) -> std::path::PathBuf {
    let mut bytes = std::fs::read(common::data("ome_zcyx_f32.ome.tif")).unwrap();
    for (from, to) in edits {
        assert_eq!(from.len(), to.len());
        let at = bytes
            .windows(from.len())
            .position(|w| w == from.as_bytes())
            .unwrap_or_else(|| panic!("{from} is in the OME-XML"));
        bytes[at..at + to.len()].copy_from_slice(to.as_bytes());
    }
    write(dir, "edited.ome.tif", &bytes)
}

#[test]
fn ome_xml_that_disagrees_with_the_pages_is_refused() {
    let dir = common::tempdir();
    let cases: [(&[(&str, &str)], &str); 8] = [
        (&[("SizeZ=\"4\"", "SizeZ=\"5\"")], "needs 15 pages"),
        (&[("SizeX=\"5\"", "SizeX=\"6\"")], "SizeX × SizeY = 6 × 6"),
        (
            &[
                ("SizeZ=\"4\"", "SizeZ=\"2\""),
                ("SizeT=\"1\"", "SizeT=\"2\""),
            ],
            "SizeT = 2: a time series is not supported",
        ),
        (
            &[("Type=\"float\"", "Type=\"int32\"")],
            "but its pages hold float32",
        ),
        (&[("<Pixels ", "<Pixelz ")], "does not parse"),
        (
            &[("PlaneCount=\"12\"", "PlaneCount=\"99\"")],
            "runs past the 12 planes",
        ),
        (
            &[("IFD=\"0\"", "IFD=\"9\"")],
            "plane 3 is page 12 but the file has 12",
        ),
        (
            &[("PhysicalSizeZ=\"2.5\"", "PhysicalSizeZ=\"-25\"")],
            "z spacing is -25",
        ),
    ];
    for (edits, needle) in cases {
        let p = edited_ome(dir.path(), edits);
        common::assert_clean_failure(&common::run(&["info", p.to_str().unwrap()]), needle);
    }
    // A plane order that is consistent with the pages loads, differently arranged.
    let p = edited_ome(dir.path(), &[("XYCZT", "XYZCT")]);
    let v = tiff_io::read_volume(&p, false).unwrap();
    assert_eq!(v.dims(), [5, 6, 4]);
}

#[test]
fn pages_of_different_sizes_are_refused() {
    use tiff::encoder::{colortype, TiffEncoder};
    let dir = common::tempdir();
    let p = dir.path().join("ragged.tif");
    let mut encoder = TiffEncoder::new(std::fs::File::create(&p).unwrap()).unwrap();
    encoder
        .write_image::<colortype::Gray16>(4, 3, &[7u16; 12])
        .unwrap();
    encoder
        .write_image::<colortype::Gray16>(5, 3, &[9u16; 15])
        .unwrap();
    drop(encoder);
    let out = common::run(&["info", p.to_str().unwrap()]);
    common::assert_clean_failure(
        &out,
        "page 1 is 5×3 with 1 sample(s) of uint16 but page 0 is 4×3",
    );
}
