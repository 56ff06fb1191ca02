//! Transfer functions: presets on disk, typed errors for bad files, rasters, carrying a TF
//! between levels and the phantom's labels TF.

mod common;

use hsne_volume::mapping::{every_nth_voxel, nearest_landmark_map, LandmarkSet};
use hsne_volume::tf::carry::{carry_colours, carry_tf, SourceMap};
use hsne_volume::tf::labels::LabelTf;
use hsne_volume::tf::preset::{Preset, PRESET_VERSION};
use hsne_volume::tf::{Bounds, RasterFilter, Shape, TfError, TfRaster, TransferFunction, Widget};
use hsne_volume::volume::phantom::{generate, PhantomParams};

fn sample_tf() -> TransferFunction {
    TransferFunction::new(vec![
        Widget::new(
            Shape::Rectangle {
                min: [-1.0, -1.0],
                max: [1.0, 1.0],
            },
            [1.0, 0.0, 0.0],
            0.25,
        ),
        Widget::new(
            Shape::Ellipse {
                centre: [0.5, 0.5],
                radii: [0.5, 0.25],
                rotation_degrees: 30.0,
            },
            [0.0, 1.0, 0.0],
            0.75,
        ),
        Widget::new(
            Shape::Lasso {
                points: vec![[-1.0, -1.0], [0.0, -1.0], [-0.5, 0.0]],
            },
            [0.0, 0.0, 1.0],
            1.0,
        ),
    ])
}

#[test]
fn preset_round_trips_through_a_readable_file() {
    let dir = common::tempdir();
    let path = dir.path().join("tf.json");
    let preset = Preset::new("three widgets", &sample_tf());
    preset.save(&path).unwrap();
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"version\": 1"), "{text}");
    assert!(text.contains("\"kind\": \"lasso\""), "{text}");
    assert!(text.lines().count() > 20, "pretty-printed: {text}");
    let back = Preset::load(&path).unwrap();
    assert_eq!(back, preset);
    assert_eq!(back.transfer_function(), sample_tf());
}

#[test]
fn hand_written_preset_with_defaults_loads() {
    let text = r#"{"version": 1, "widgets": [
        {"kind": "ellipse", "centre": [0, 0], "radii": [1, 2], "colour": [0.1, 0.2, 0.3], "opacity": 1}
    ]}"#;
    let p = Preset::from_json(text, "inline").unwrap();
    assert_eq!(p.name, "");
    assert_eq!(
        p.transfer_function().evaluate([0.0, 1.5]),
        [0.1, 0.2, 0.3, 1.0]
    );
}

#[test]
fn bad_presets_give_typed_errors() {
    let w = r#"{"kind": "rectangle", "min": [0, 0], "max": [1, 1], "colour": [1, 1, 1], "opacity": 0.5}"#;
    let case = |text: String| Preset::from_json(&text, "case");
    assert!(matches!(
        case(format!(r#"{{"version": 2, "widgets": [{w}]}}"#)),
        Err(TfError::UnsupportedVersion {
            found: 2,
            supported: PRESET_VERSION,
            ..
        })
    ));
    assert!(matches!(
        case(format!(r#"{{"widgets": [{w}]}}"#)),
        Err(TfError::MissingVersion { .. })
    ));
    assert!(matches!(
        case(r#"{"version": "one", "widgets": []}"#.into()),
        Err(TfError::MissingVersion { .. })
    ));
    assert!(matches!(
        case("{\"version\": 1, ".into()),
        Err(TfError::Malformed { .. })
    ));
    assert!(matches!(
        case(
            r#"{"version": 1, "widgets": [{"kind": "star", "colour": [1,1,1], "opacity": 1}]}"#
                .into()
        ),
        Err(TfError::Malformed { .. })
    ));
    assert!(matches!(
        case(r#"{"version": 1, "widgets": [{"kind": "rectangle", "min": [NaN, 0], "max": [1, 1], "colour": [1,1,1], "opacity": 1}]}"#.into()),
        Err(TfError::Malformed { .. })
    ));
    // 1e39 is valid JSON but overflows f32 to infinity.
    assert!(matches!(
        case(r#"{"version": 1, "widgets": [{"kind": "rectangle", "min": [1e39, 0], "max": [1, 1], "colour": [1,1,1], "opacity": 1}]}"#.into()),
        Err(TfError::NonFinite { widget: 0, field: "coordinates" })
    ));
    assert!(matches!(
        case(
            w.replace("0.5", "1.5")
                .replace("{\"kind", "{\"version\": 1, \"widgets\": [{\"kind")
                + "]}"
        ),
        Err(TfError::OutOfRange {
            field: "opacity",
            ..
        })
    ));
    assert!(matches!(
        case(format!(
            r#"{{"version": 1, "widgets": [{w}, {}]}}"#,
            w.replace("[1, 1, 1]", "[1, -0.1, 1]")
        )),
        Err(TfError::OutOfRange {
            widget: 1,
            field: "colour",
            ..
        })
    ));
    assert!(matches!(
        case(r#"{"version": 1, "widgets": [{"kind": "ellipse", "centre": [0, 0], "radii": [-1, 1], "colour": [1,1,1], "opacity": 1}]}"#.into()),
        Err(TfError::OutOfRange { field: "radii", .. })
    ));
    let dir = common::tempdir();
    assert!(matches!(
        Preset::load(&dir.path().join("missing.json")),
        Err(TfError::Io { .. })
    ));
    // Saving refuses an invalid TF, so a written preset always reads back.
    let mut bad = sample_tf();
    bad.widgets[0].opacity = f32::NAN;
    assert!(Preset::new("bad", &bad)
        .save(&dir.path().join("bad.json"))
        .is_err());
}

#[test]
fn raster_agrees_with_the_tf_at_texel_centres() {
    let tf = sample_tf();
    let embedding = [[-1.0, -1.0], [1.0, 1.0], [0.3, -0.2]];
    let bounds = Bounds::of_points(&embedding).unwrap();
    let raster = TfRaster::from_tf(&tf, bounds, 64, 32).unwrap();
    for j in 0..32 {
        for i in 0..64 {
            let p = [
                -1.0 + (i as f32 + 0.5) / 64.0 * 2.0,
                -1.0 + (j as f32 + 0.5) / 32.0 * 2.0,
            ];
            assert_eq!(raster.sample(p, RasterFilter::Nearest), tf.evaluate(p));
        }
    }
    assert_eq!(raster.sample([1.5, 0.0], RasterFilter::Bilinear), [0.0; 4]);
    let img = raster.to_image();
    assert_eq!(img.dimensions(), (64, 32));
    // The default 512² raster of a one-landmark level is well defined.
    let one = Bounds::of_points(&[[3.0, 3.0]]).unwrap();
    let r = TfRaster::from_tf(&tf, one, 512, 512).unwrap();
    assert_eq!(r.texels.len(), 512 * 512);
}

#[test]
fn empty_and_covering_tfs() {
    let embedding = [[0.0, 0.0], [2.0, 5.0]];
    assert!(TransferFunction::default()
        .landmark_colours(&embedding)
        .iter()
        .all(|c| *c == [0.0; 4]));
    let all = TransferFunction::new(vec![Widget::new(
        Shape::Rectangle {
            min: [-1e6, -1e6],
            max: [1e6, 1e6],
        },
        [0.5, 0.5, 0.5],
        1.0,
    )]);
    assert!(all
        .landmark_colours(&embedding)
        .iter()
        .all(|c| *c == [0.5, 0.5, 0.5, 1.0]));
}

#[test]
fn labels_tf_carries_between_levels_through_voxels() {
    let volume = generate(&PhantomParams {
        dims: [16, 16, 16],
        channels: 8,
        seed: 3,
    })
    .unwrap();
    let labels = volume.labels().unwrap();
    let tf = LabelTf::phantom();
    assert_eq!(tf.colours[0][3], 0.0, "background is transparent");
    // Two synthetic levels (landmarks every 5th and every 3rd voxel).
    let source =
        LandmarkSet::from_volume(&volume, &every_nth_voxel(volume.voxel_count(), 5)).unwrap();
    let target = every_nth_voxel(volume.voxel_count(), 3);
    let source_colours = tf
        .landmark_colours(labels, source.original_voxel())
        .unwrap();
    let map = nearest_landmark_map(volume.attributes_slice(), &source);
    let carried = carry_colours(&source_colours, SourceMap::Landmarks(&map), &target).unwrap();
    // Each target landmark gets the colour of the source landmark its voxel maps to.
    for (c, &v) in carried.iter().zip(&target) {
        assert_eq!(*c, source_colours[map[v as usize] as usize]);
    }
    // And that is almost always the colour of its own label: the nearest source landmark
    // shares the class.
    let own = tf.landmark_colours(labels, &target).unwrap();
    let same = carried.iter().zip(&own).filter(|(a, b)| a == b).count();
    assert!(
        same as f64 > 0.9 * target.len() as f64,
        "{same} / {}",
        target.len()
    );
    // From a flat embedding of all voxels: carrying is a lookup of the target's voxels.
    let flat: Vec<[f32; 2]> = (0..volume.voxel_count())
        .map(|v| [labels[v] as f32, 0.0])
        .collect();
    let paint = TransferFunction::new(vec![Widget::new(
        Shape::Rectangle {
            min: [0.5, -1.0],
            max: [1.5, 1.0],
        },
        [1.0, 0.0, 0.0],
        1.0,
    )]);
    let carried = carry_tf(&paint, &flat, SourceMap::Voxels, &target).unwrap();
    for (c, &v) in carried.iter().zip(&target) {
        assert_eq!(c[3] == 1.0, labels[v as usize] == 1);
    }
    // Landmark colours and the splatted raster of the labels TF.
    let embedding: Vec<[f32; 2]> = target
        .iter()
        .map(|&v| [labels[v as usize] as f32, (v % 7) as f32])
        .collect();
    let bounds = Bounds::of_points(&embedding).unwrap();
    let raster = TfRaster::from_landmark_colours(&embedding, &own, bounds, 64, 64, 3.0).unwrap();
    for (p, c) in embedding.iter().zip(&own).take(50) {
        // A landmark's own texel shows its own label's colour (landmarks at one point share
        // a label here).
        assert_eq!(raster.sample(*p, RasterFilter::Nearest), *c);
    }
}

/// A preset records the level and data it was painted on, reads back without them from older
/// files, and says when it is applied elsewhere.
#[test]
fn presets_record_where_they_were_painted_and_warn_elsewhere() {
    let tf = TransferFunction::new(vec![Widget::new(
        Shape::Rectangle {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
        },
        [1.0, 0.0, 0.0],
        0.5,
    )]);
    let p = Preset::new("t", &tf).painted_on(2, "abc");
    let back = Preset::from_json(&p.to_json().unwrap(), "test").unwrap();
    assert_eq!(back, p);
    assert_eq!(back.origin_warning(2, "abc"), None);
    let w = back.origin_warning(3, "abc").unwrap();
    assert!(w.contains("level 2") && w.contains("level 3"), "{w}");
    let w = back.origin_warning(2, "xyz").unwrap();
    assert!(w.contains("other data"), "{w}");
    let old = Preset::from_json(
        r#"{"version": 1, "widgets": [{"kind": "rectangle", "min": [0, 0], "max": [1, 1],
            "colour": [1, 0, 0], "opacity": 0.5}]}"#,
        "old",
    )
    .unwrap();
    assert_eq!(
        old.origin_warning(5, "anything"),
        None,
        "an old preset names no origin"
    );
}
