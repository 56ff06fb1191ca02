//! Picking: the first visible sample of a pixel's ray is the first sample of that pixel, in
//! the frame's own recorded order, whose colour is not transparent.

use hsne_volume::render::camera::Camera;
use hsne_volume::render::cpu::{pick, render, ClipBox, Mode, RenderSettings};
use hsne_volume::volume::phantom::{generate, PhantomParams};

#[test]
fn a_pick_is_the_first_visible_sample_the_renderer_composites() {
    let volume = generate(&PhantomParams {
        dims: [16, 14, 12],
        channels: 3,
        seed: 5,
    })
    .unwrap();
    let dims = volume.dims();
    let labels = volume.labels().unwrap();
    // Half the classes transparent, so that rays pass through some before a pick.
    let colours: Vec<[f32; 4]> = (0..8)
        .map(|c| [c as f32 / 8.0, 0.5, 0.2, if c % 2 == 0 { 0.0 } else { 0.3 }])
        .collect();
    let mode = Mode::NearestVoxel {
        labels,
        colours: &colours,
    };
    let size = dims.map(|n| n as f32);
    let (mut picked, mut empty) = (0, 0);
    for clip in [
        None,
        Some(ClipBox {
            lo: [3, 0, 2],
            hi: [12, 9, 12],
        }),
    ] {
        for (az, el) in [(35.0, 25.0), (200.0, -40.0)] {
            let camera = Camera::orbit(size, az, el, 35.0, 0.9);
            let settings = RenderSettings {
                width: 20,
                height: 16,
                early_termination: 0.95,
                record_samples: true,
                clip,
                ..Default::default()
            };
            let frame = render(&volume, &camera, &mode, &settings).unwrap();
            let ids = frame.samples.unwrap();
            for p in 0..ids.pixels() {
                let (x, y) = ((p % 20) as u32, (p / 20) as u32);
                let expected = ids
                    .pixel(p)
                    .iter()
                    .position(|&v| colours[labels[v as usize] as usize][3] > 0.0);
                let got = pick(&volume, &camera, &mode, &settings, [x, y]).unwrap();
                match (expected, got) {
                    (None, None) => empty += 1,
                    (Some(k), Some(g)) => {
                        let row = ids.pixel(p)[k];
                        assert_eq!(g.landmark, Some(row), "pixel {x},{y}");
                        let v = row as usize;
                        let at = [v % dims[0], v / dims[0] % dims[1], v / (dims[0] * dims[1])];
                        assert_eq!(g.voxel, at, "pixel {x},{y}: the sample's nearest voxel");
                        assert!(g.opacity > 0.0);
                        if let Some(b) = clip {
                            assert!((0..3).all(|a| b.lo[a] <= at[a] && at[a] < b.hi[a]));
                        }
                        picked += 1;
                    }
                    (e, g) => panic!("pixel {x},{y}: expected sample {e:?}, picked {g:?}"),
                }
            }
        }
    }
    assert!(picked > 100 && empty > 50, "{picked} picked, {empty} empty");
}

#[test]
fn picks_outside_the_image_or_through_a_transparent_volume_are_clean() {
    let volume = generate(&PhantomParams {
        dims: [8, 8, 8],
        channels: 2,
        seed: 1,
    })
    .unwrap();
    let clear = vec![[1.0, 1.0, 1.0, 0.0]; 8];
    let mode = Mode::NearestVoxel {
        labels: volume.labels().unwrap(),
        colours: &clear,
    };
    let camera = Camera::orbit([8.0; 3], 30.0, 20.0, 35.0, 0.9);
    let settings = RenderSettings {
        width: 10,
        height: 10,
        ..Default::default()
    };
    assert_eq!(
        pick(&volume, &camera, &mode, &settings, [5, 5]).unwrap(),
        None
    );
    let err = pick(&volume, &camera, &mode, &settings, [10, 3]).unwrap_err();
    assert!(err.to_string().contains("outside"), "{err}");
}
