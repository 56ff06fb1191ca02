//! Foreground masks: only the inside voxels are modelled, the outside is empty space in every
//! renderer, and masks on the wrong grid, empty masks and all-inside masks each get a clear
//! outcome.

mod common;

use hsne_volume::dr::influence::DEFAULT_THRESHOLD;
use hsne_volume::dr::{build_hierarchy, HierarchyParams, NoProgress};
use hsne_volume::mapping::{ExactBackend, LandmarkSet, LevelMaps, PositionRule, DEFAULT_GRAPH_K};
use hsne_volume::pipeline::hierarchy::hierarchy_key;
use hsne_volume::render::{render, Camera, Mode, RenderSettings};
use hsne_volume::tf::{Bounds, RasterFilter, Rgba, TfRaster};
use hsne_volume::volume::region::{prepare_grid, GridOptions};
use hsne_volume::volume::{AutoMask, MaskSource, Volume};

use common::{padded_phantom, INNER, OUTER, PAD};

fn masked(volume: &Volume) -> Volume {
    let options = GridOptions {
        mask: MaskSource::Auto(AutoMask::Minimum),
        downsample: 1,
        ..Default::default()
    };
    let (v, summary) = prepare_grid(volume.clone(), &options).unwrap();
    let summary = summary.unwrap();
    assert_eq!((summary.inside, summary.grid), (INNER.pow(3), OUTER.pow(3)));
    v
}

fn cameras(volume: &Volume) -> Vec<Camera> {
    let [x, y, z] = volume.dims();
    let s = volume.spacing();
    let world = [x as f32 * s[0], y as f32 * s[1], z as f32 * s[2]];
    let mut cams = vec![
        Camera::orbit(world, 35.0, 25.0, 40.0, 0.9),
        Camera::orbit(world, 200.0, -50.0, 40.0, 0.9),
    ];
    // From inside the volume, in the background, looking at the foreground.
    cams.push(Camera::perspective(
        [1.0, 1.0, 2.0],
        [world[0] / 2.0, world[1] / 2.0, world[2] / 2.0],
        [0.0, 0.0, 1.0],
        60.0,
    ));
    cams
}

fn settings() -> RenderSettings {
    RenderSettings {
        width: 48,
        height: 40,
        step: 0.7,
        ..Default::default()
    }
}

const OPAQUE: Rgba = [0.9, 0.8, 0.2, 1.0];

#[test]
fn a_mask_keeps_the_foreground_rows_in_voxel_order() {
    let full = padded_phantom();
    let v = masked(&full);
    assert_eq!(v.voxel_count(), INNER.pow(3));
    assert_eq!(v.grid_voxel_count(), OUTER.pow(3));
    assert_eq!(v.dims(), full.dims());
    let fg = v.foreground().unwrap();
    for (r, &voxel) in fg.voxels().iter().enumerate() {
        assert_eq!(v.voxel(r), full.voxel(voxel as usize));
        assert_eq!(
            v.labels().unwrap()[r],
            full.labels().unwrap()[voxel as usize]
        );
        assert_eq!(fg.row(voxel as usize), Some(r));
    }
    assert_eq!(
        fg.bounding_box(v.dims()),
        [
            [PAD, PAD + INNER - 1],
            [PAD - 2, PAD - 3 + INNER],
            [PAD + 1, PAD + INNER]
        ]
    );
    // Writers lay the rows back on the whole grid, zero outside.
    assert_eq!(v.scatter(v.labels().unwrap(), 0), full.labels().unwrap());
}

/// Ground-truth renders: masked with the outside empty, and unmasked with the outside's label
/// 0 transparent, must be the same image: the empty-space rule (a sample whose nearest voxel
/// is outside is empty) and the rays' skipping of the outside lose nothing.
#[test]
fn the_outside_renders_as_empty_space_and_rays_skip_it_losslessly() {
    let full = padded_phantom();
    let v = masked(&full);
    let max = *full.labels().unwrap().iter().max().unwrap() as usize;
    let mut colours = vec![OPAQUE; max + 1];
    colours[0] = [0.0; 4];
    for (i, c) in colours.iter_mut().enumerate().skip(1) {
        *c = [i as f32 / max as f32, 0.3, 1.0 - i as f32 / max as f32, 0.4];
    }
    for cam in cameras(&full) {
        let a = render(
            &full,
            &cam,
            &Mode::NearestVoxel {
                labels: full.labels().unwrap(),
                colours: &colours,
            },
            &settings(),
        )
        .unwrap();
        let b = render(
            &v,
            &cam,
            &Mode::NearestVoxel {
                labels: v.labels().unwrap(),
                colours: &colours,
            },
            &settings(),
        )
        .unwrap();
        assert_eq!(a.image, b.image, "camera {cam:?}");
        assert!(b.stats.samples < a.stats.samples, "rays skip the outside");
        let lit = b.image.pixels().filter(|p| p.0 != [0, 0, 0]).count();
        assert!(lit > 100, "{lit} pixels drawn");
    }
}

/// A pixel is drawn iff one of its samples is inside: with every colour opaque, full and
/// position modes cover exactly the pixels the opaque ground truth covers.
#[test]
fn full_and_position_modes_draw_nothing_outside_the_mask() {
    let v = masked(&padded_phantom());
    let mut params = HierarchyParams::default();
    params.hsne.scales = 2;
    let (h, _) = build_hierarchy(
        v.attributes_slice(),
        v.channel_count(),
        Some(v.dims()),
        &params,
        &NoProgress,
    )
    .unwrap();
    assert_eq!(h.points(0), INNER.pow(3), "the hierarchy models the rows");
    let maps = LevelMaps::for_level(&v, &h.levels, 1, DEFAULT_THRESHOLD, DEFAULT_GRAPH_K).unwrap();
    assert_eq!(maps.nearest.len(), v.voxel_count());
    assert_eq!(maps.cell_nearest.len(), v.grid_voxel_count());
    let landmarks = LandmarkSet::from_volume(&v, &h.levels[0].original_voxel).unwrap();
    let exact = ExactBackend::new(&landmarks);
    let opaque = vec![OPAQUE; landmarks.len()];
    let embedding: Vec<[f32; 2]> = (0..landmarks.len())
        .map(|l| [(l % 7) as f32, (l / 7) as f32])
        .collect();
    let positions = maps
        .positions(&embedding, PositionRule::MaxInfluence)
        .unwrap();
    let raster = TfRaster {
        width: 4,
        height: 4,
        bounds: Bounds::of_points(&embedding).unwrap(),
        texels: vec![OPAQUE; 16],
    };
    let truth_colours = vec![OPAQUE; *v.labels().unwrap().iter().max().unwrap() as usize + 1];
    let drawn =
        |img: &image::RgbImage| -> Vec<bool> { img.pixels().map(|p| p.0 != [0, 0, 0]).collect() };
    for cam in cameras(&v) {
        let truth = render(
            &v,
            &cam,
            &Mode::NearestVoxel {
                labels: v.labels().unwrap(),
                colours: &truth_colours,
            },
            &settings(),
        )
        .unwrap();
        let full = render(
            &v,
            &cam,
            &Mode::Full {
                backend: &exact,
                colours: &opaque,
            },
            &settings(),
        )
        .unwrap();
        let position = render(
            &v,
            &cam,
            &Mode::Position {
                positions: &positions,
                raster: &raster,
                filter: RasterFilter::Nearest,
                skip: None,
            },
            &settings(),
        )
        .unwrap();
        assert_eq!(drawn(&full.image), drawn(&truth.image));
        assert_eq!(drawn(&position.image), drawn(&truth.image));
        assert_eq!(full.image, truth.image, "opaque colours: the same pixels");
    }
}

#[test]
fn the_cache_key_covers_the_mask() {
    let full = padded_phantom();
    let v = masked(&full);
    let p = HierarchyParams::default();
    assert_ne!(hierarchy_key(&full, &p), hierarchy_key(&v, &p));
    assert_eq!(hierarchy_key(&v, &p), hierarchy_key(&masked(&full), &p));
    // Another foreground of the same size and values is another key.
    let mut inside = vec![false; full.grid_voxel_count()];
    inside[..INNER.pow(3)].fill(true);
    let other = full.clone().with_mask(&inside).unwrap();
    assert_ne!(hierarchy_key(&other, &p), hierarchy_key(&v, &p));
}

/// Writes `volume`'s attributes and a mask (nonzero inside) as NIfTI files.
fn write_data(dir: &std::path::Path, volume: &Volume) -> std::path::PathBuf {
    let data = dir.join("data.nii.gz");
    hsne_volume::volume::nifti_io::write_attributes(volume, &data).unwrap();
    data
}

#[test]
fn the_command_line_reports_what_each_mask_keeps() {
    let dir = common::tempdir();
    let full = padded_phantom();
    let data = write_data(dir.path(), &full);
    let data = data.to_str().unwrap();
    let info = |extra: &[&str]| {
        let mut args = vec!["info", data, "--json"];
        args.extend_from_slice(extra);
        common::run(&args)
    };
    let out = info(&["--mask", "auto"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["voxels"], INNER.pow(3));
    assert_eq!(json["grid_voxels"], OUTER.pow(3));
    assert_eq!(json["masked"], true);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("1000 of 5832 voxels inside"), "{stderr}");

    // A mask file, cropped and downsampled with the data.
    let labels = full.labels().unwrap();
    let mask = dir.path().join("mask.nii.gz");
    let flags: Vec<u8> = labels.iter().map(|&l| (l > 0) as u8).collect();
    common::write_nifti(&mask, [OUTER; 3], &flags);
    let out = info(&[
        "--mask",
        mask.to_str().unwrap(),
        "--crop",
        "2:16,,",
        "--downsample",
        "2",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json["dims"], serde_json::json!([7, 9, 9]));
    assert_eq!(json["masked"], true);

    // All inside: modelled whole, and said so.
    let all = dir.path().join("all.nii.gz");
    common::write_nifti(&all, [OUTER; 3], &vec![1u8; OUTER.pow(3)]);
    let out = info(&["--mask", all.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("every voxel is modelled"));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (json["masked"].clone(), json["voxels"].clone()),
        (false.into(), OUTER.pow(3).into())
    );

    // Empty, wrong grid, 4D, missing.
    let empty = dir.path().join("empty.nii.gz");
    common::write_nifti(&empty, [OUTER; 3], &vec![0u8; OUTER.pow(3)]);
    common::assert_clean_failure(
        &info(&["--mask", empty.to_str().unwrap()]),
        "no voxel inside",
    );
    let wrong = dir.path().join("wrong.nii.gz");
    common::write_nifti(&wrong, [OUTER, OUTER, 3], &vec![1u8; OUTER * OUTER * 3]);
    common::assert_clean_failure(
        &info(&["--mask", wrong.to_str().unwrap()]),
        "must be on the data's grid",
    );
    common::assert_clean_failure(&info(&["--mask", "/nonexistent/mask.nii"]), "mask");
    common::assert_clean_failure(&info(&["--crop", "0:99,,"]), "leaves the grid");
    let out = info(&["--downsample", "0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--downsample"));
}

#[test]
fn render_runs_masked_in_both_modes_with_an_empty_outside() {
    let dir = common::tempdir();
    let data = write_data(dir.path(), &padded_phantom());
    let png = dir.path().join("f.png");
    let cache = dir.path().join("cache");
    for (mode, nn) in [
        ("full", "cell"),
        ("full", "cell-list"),
        ("full", "hnsw"),
        ("position", "cell"),
    ] {
        let out = common::run(&[
            "render",
            data.to_str().unwrap(),
            "--mask",
            "auto",
            "--mode",
            mode,
            "--nn",
            nn,
            "--levels",
            "2",
            "--cache",
            cache.to_str().unwrap(),
            "--size",
            "40x32",
            "--tsne-iterations",
            "100",
            "--exaggeration-iterations",
            "50",
            "--out",
            png.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let img = image::open(&png).unwrap().to_rgb8();
        let lit = img.pixels().filter(|p| p.0 != [0, 0, 0]).count();
        assert!(lit > 20, "{mode}: only {lit} pixels drawn");
        // The corners of the picture see only background.
        for (x, y) in [(0, 0), (39, 0), (0, 31), (39, 31)] {
            assert_eq!(img.get_pixel(x, y).0, [0, 0, 0], "{mode} ({x}, {y})");
        }
    }
}
