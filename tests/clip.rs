//! The clip box: a clipped ray takes exactly the samples of the unclipped ray whose nearest
//! voxel lies in the box, and `render`/`compare --clip` refuse boxes off the grid.

mod common;

use hsne_volume::render::camera::Camera;
use hsne_volume::render::cpu::{render, ClipBox, Frame, Mode, RenderSettings};
use hsne_volume::volume::phantom::{generate, PhantomParams};
use hsne_volume::volume::Volume;

fn phantom() -> Volume {
    generate(&PhantomParams {
        dims: [16, 14, 12],
        channels: 3,
        seed: 3,
    })
    .unwrap()
}

/// The ground-truth renderer (each sample its nearest voxel's class colour), recording the
/// nearest voxel of every sample, no early termination.
fn frame(volume: &Volume, camera: &Camera, clip: Option<ClipBox>) -> Frame {
    let labels = volume.labels().unwrap();
    let colours: Vec<[f32; 4]> = (0..8).map(|c| [c as f32 / 8.0, 0.5, 0.2, 0.05]).collect();
    let settings = RenderSettings {
        width: 24,
        height: 20,
        early_termination: 1.0,
        record_samples: true,
        clip,
        ..Default::default()
    };
    render(
        volume,
        camera,
        &Mode::NearestVoxel {
            labels,
            colours: &colours,
        },
        &settings,
    )
    .unwrap()
}

#[test]
fn clipped_rays_take_exactly_the_samples_inside_the_box() {
    let volume = phantom();
    let dims = volume.dims();
    let size = [dims[0] as f32, dims[1] as f32, dims[2] as f32];
    let inside = |b: &ClipBox, v: u32| {
        let v = v as usize;
        let at = [v % dims[0], v / dims[0] % dims[1], v / (dims[0] * dims[1])];
        (0..3).all(|a| b.lo[a] <= at[a] && at[a] < b.hi[a])
    };
    let boxes = [
        ClipBox {
            lo: [2, 4, 0],
            hi: [12, 14, 9],
        },
        ClipBox {
            lo: [0, 0, 6],
            hi: [16, 14, 7],
        },
        ClipBox {
            lo: [6, 6, 5],
            hi: [9, 9, 7],
        },
    ];
    for (az, el) in [(35.0, 25.0), (0.0, 0.0), (90.0, 0.0), (210.0, -60.0)] {
        let camera = Camera::orbit(size, az, el, 35.0, 0.9);
        let whole = frame(&volume, &camera, None);
        let all = frame(&volume, &camera, Some(ClipBox::whole(dims)));
        assert_eq!(whole.image, all.image, "a whole-grid box changes nothing");
        let ws = whole.samples.as_ref().unwrap();
        for b in &boxes {
            let clipped = frame(&volume, &camera, Some(*b));
            let cs = clipped.samples.as_ref().unwrap();
            let mut taken = 0;
            for p in 0..ws.pixels() {
                let expected: Vec<u32> = ws
                    .pixel(p)
                    .iter()
                    .copied()
                    .filter(|&v| inside(b, v))
                    .collect();
                assert_eq!(
                    cs.pixel(p),
                    expected,
                    "camera {az},{el}, box {b:?}, pixel {p}"
                );
                taken += expected.len();
            }
            assert!(taken > 0, "the box {b:?} is seen from {az},{el}");
            assert!(clipped.stats.samples < whole.stats.samples);
        }
    }
}

#[test]
fn boxes_off_the_grid_are_refused() {
    let volume = phantom();
    let camera = Camera::orbit([16.0, 14.0, 12.0], 35.0, 25.0, 35.0, 0.9);
    for b in [
        ClipBox {
            lo: [0, 0, 0],
            hi: [17, 14, 12],
        },
        ClipBox {
            lo: [5, 0, 0],
            hi: [5, 14, 12],
        },
    ] {
        let settings = RenderSettings {
            width: 8,
            height: 8,
            clip: Some(b),
            ..Default::default()
        };
        let labels = volume.labels().unwrap();
        let result = render(
            &volume,
            &camera,
            &Mode::NearestVoxel {
                labels,
                colours: &[[1.0; 4]],
            },
            &settings,
        );
        assert!(result.is_err(), "{b:?}");
    }
}

#[test]
fn render_and_compare_take_a_clip_box() {
    let dir = common::tempdir();
    let p = |name: &str| dir.path().join(name).to_string_lossy().into_owned();
    let cache = p("cache");
    let base = [
        "phantom",
        "--dims",
        "16,16,16",
        "--levels",
        "2",
        "--cache",
        &cache,
        "--tsne-iterations",
        "100",
        "--size",
        "32x32",
        "--level",
        "1",
        "--mode",
        "position",
    ];
    let render_with = |out: &str, clip: Option<&str>| {
        let mut args = vec!["render"];
        args.extend_from_slice(&base);
        args.extend_from_slice(&["--out", out]);
        if let Some(c) = clip {
            args.extend_from_slice(&["--clip", c]);
        }
        common::run(&args)
    };
    let (full, half, whole) = (p("full.png"), p("half.png"), p("whole.png"));
    assert!(render_with(&full, None).status.success());
    let out = render_with(&half, Some(":,:,8:"));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(render_with(&whole, Some("0:16,0:16,0:16")).status.success());
    let read = |f: &str| image::open(f).unwrap().to_rgb8();
    assert_eq!(read(&full), read(&whole));
    assert_ne!(read(&full), read(&half));
    common::assert_clean_failure(&render_with(&half, Some("0:99,,")), "--clip");
    let out = render_with(&half, Some("a:b"));
    assert_eq!(out.status.code(), Some(2));

    let mut args = vec!["compare"];
    args.extend_from_slice(&base[..9]);
    let grid = p("grid.png");
    args.extend_from_slice(&["--compare-levels", "1", "--modes", "position"]);
    args.extend_from_slice(&["--size", "32x32", "--clip", "4:12,,", "--out", &grid]);
    let out = common::run(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
