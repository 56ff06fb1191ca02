//! Phantom → NIfTI → load gives identical attributes and labels; raw and npy round trips.

mod common;

use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::{load_sources, nifti_io, DataSource, LoadOptions, Normalisation};

#[test]
fn phantom_nifti_round_trip_is_identical() {
    let dir = common::tempdir();
    let out = common::run(&[
        "phantom",
        "--out",
        dir.path().to_str().unwrap(),
        "--dims",
        "23,17,11",
        "--channels",
        "7",
        "--seed",
        "5",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let original = generate(&PhantomParams {
        dims: [23, 17, 11],
        channels: 7,
        seed: 5,
    })
    .unwrap();
    let attributes = dir.path().join("phantom_attributes.nii.gz");
    let labels = dir.path().join("phantom_labels.nii.gz");
    let loaded = nifti_io::read_volume(&attributes, false).unwrap();
    assert_eq!(loaded.dims(), original.dims());
    assert_eq!(loaded.attributes(), original.attributes());
    let (_, loaded_labels) = nifti_io::read_labels(&labels).unwrap();
    assert_eq!(loaded_labels, original.labels().unwrap());
    // Through the DATA path too, with --label-file semantics.
    let joined = load_sources(
        &[DataSource::parse(attributes.to_str().unwrap())],
        &LoadOptions {
            labels: Some(labels),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(joined.labels(), original.labels());
}

#[test]
fn single_channel_volume_round_trips_as_3d() {
    let dir = common::tempdir();
    let v = generate(&PhantomParams {
        dims: [6, 5, 4],
        channels: 1,
        seed: 2,
    })
    .unwrap();
    let p = dir.path().join("one.nii");
    nifti_io::write_attributes(&v, &p).unwrap();
    let info = nifti_io::read_info(&p).unwrap();
    assert_eq!((info.dims, info.channels), ([6, 5, 4], 1));
    assert_eq!(
        nifti_io::read_volume(&p, false).unwrap().attributes(),
        v.attributes()
    );
}

#[test]
fn raw_with_sidecar_reads_both_layouts() {
    let dir = common::tempdir();
    let v = generate(&PhantomParams {
        dims: [5, 4, 3],
        channels: 3,
        seed: 9,
    })
    .unwrap();
    let n = v.voxel_count();
    let inter: Vec<u8> = v
        .attributes_slice()
        .iter()
        .flat_map(|x| x.to_le_bytes())
        .collect();
    std::fs::write(dir.path().join("a.raw"), &inter).unwrap();
    std::fs::write(
        dir.path().join("a.json"),
        r#"{"dims": [5, 4, 3], "dtype": "float32", "channels": 3, "spacing": [1, 1, 2.5],
            "spacing_unit": "mm", "channel_names": ["x", "y", "z"]}"#,
    )
    .unwrap();
    let mut planar = Vec::new();
    for c in 0..3 {
        for i in 0..n {
            planar.extend_from_slice(&v.attributes()[[i, c]].to_le_bytes());
        }
    }
    std::fs::write(dir.path().join("b.dat"), &planar).unwrap();
    std::fs::write(
        dir.path().join("b.json"),
        r#"{"dims": [5, 4, 3], "dtype": "float32", "channels": 3, "layout": "planar", "file": "b.dat"}"#,
    )
    .unwrap();
    for name in ["a.raw", "a.json", "b.json"] {
        let path = dir.path().join(name);
        let loaded = load_sources(
            &[DataSource::parse(path.to_str().unwrap())],
            &LoadOptions::default(),
        )
        .unwrap();
        assert_eq!(loaded.attributes(), v.attributes(), "{name}");
    }
    let a = load_sources(
        &[DataSource::parse(
            dir.path().join("a.json").to_str().unwrap(),
        )],
        &LoadOptions::default(),
    )
    .unwrap();
    assert_eq!(a.spacing(), [1.0, 1.0, 2.5]);
    assert_eq!(a.channel_names(), ["x", "y", "z"]);
}

#[test]
fn npy_export_holds_the_normalised_attributes() {
    let dir = common::tempdir();
    let npy = dir.path().join("a.npy");
    let labels = dir.path().join("l.npy");
    let out = common::run(&[
        "export",
        "phantom",
        "--dims",
        "9,8,7",
        "--channels",
        "4",
        "--npy",
        npy.to_str().unwrap(),
        "--labels",
        labels.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&npy).unwrap();
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = String::from_utf8_lossy(&bytes[10..10 + header_len]);
    assert!(
        header.contains("'descr': '<f4'") && header.contains("(504, 4)"),
        "{header}"
    );
    let values: Vec<f32> = bytes[10 + header_len..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let mut v = generate(&PhantomParams {
        dims: [9, 8, 7],
        channels: 4,
        seed: 1,
    })
    .unwrap();
    v.normalise(Normalisation::MinMax);
    assert_eq!(values, v.attributes_slice());
    let lbytes = std::fs::read(&labels).unwrap();
    let lh = u16::from_le_bytes([lbytes[8], lbytes[9]]) as usize;
    let got: Vec<i32> = lbytes[10 + lh..]
        .chunks_exact(4)
        .map(|c| i32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    let want: Vec<i32> = v.labels().unwrap().iter().map(|&l| l as i32).collect();
    assert_eq!(got, want);
}

#[test]
fn the_affine_survives_a_round_trip_and_follows_crop_and_downsampling() {
    use hsne_volume::volume::region::{parse_crop, prepare_grid};
    use hsne_volume::volume::{Affine, GridOptions, MaskSource};
    let dir = common::tempdir();
    let oblique = Affine {
        rows: [
            [-0.9, 0.1, 0.0, 90.5],
            [0.1, 0.9, 0.2, -126.25],
            [0.0, -0.2, 1.1, -72.0],
        ],
    };
    let volume = generate(&PhantomParams {
        dims: [12, 10, 8],
        channels: 3,
        seed: 1,
    })
    .unwrap()
    .with_affine(Some(oblique));
    let path = dir.path().join("oblique.nii.gz");
    nifti_io::write_attributes(&volume, &path).unwrap();
    let close = |a: Affine, b: Affine| {
        a.rows
            .iter()
            .flatten()
            .zip(b.rows.iter().flatten())
            .all(|(x, y)| (x - y).abs() <= 1e-5 * y.abs().max(1.0))
    };
    let loaded = nifti_io::read_volume(&path, false).unwrap();
    assert!(close(loaded.affine(), oblique), "{:?}", loaded.affine());
    // Voxel (0, 0, 0) of a crop from (2, 1, 0), downsampled by 2, sits at the centre of the
    // source voxels (2..4, 1..3, 0..2).
    let options = GridOptions {
        crop: Some(parse_crop("2:12,1:9,0:8").unwrap()),
        downsample: 2,
        mask: MaskSource::None,
    };
    let (coarse, _) = prepare_grid(loaded, &options).unwrap();
    assert_eq!(coarse.dims(), [5, 4, 4]);
    let at = coarse.affine().apply([0.0, 0.0, 0.0]);
    let want = oblique.apply([2.5, 1.5, 0.5]);
    assert!(
        at.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-4),
        "{at:?} vs {want:?}"
    );
    let step = coarse.affine().apply([1.0, 0.0, 0.0]);
    let want_step = oblique.apply([4.5, 1.5, 0.5]);
    assert!(step
        .iter()
        .zip(want_step)
        .all(|(a, b)| (a - b).abs() < 1e-4));
    // And it is written with the segmentation's grid: a label file of the coarse grid.
    let labels = dir.path().join("labels.nii.gz");
    nifti_io::write_labels(&coarse, &vec![1; coarse.voxel_count()], &labels).unwrap();
    let (info, _) = nifti_io::read_labels(&labels).unwrap();
    assert!(close(info.affine.unwrap(), coarse.affine()));
}
