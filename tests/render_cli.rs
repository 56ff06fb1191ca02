//! The `render` command end to end on a small phantom: both modes, the reference comparison,
//! and clear errors for bad requests.

mod common;

fn render(cache: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "render",
        "phantom",
        "--dims",
        "14,14,14",
        "--levels",
        "2",
        "--cache",
        cache,
        "--size",
        "48x40",
        "--tsne-iterations",
        "100",
        "--exaggeration-iterations",
        "50",
    ];
    args.extend_from_slice(extra);
    common::run(&args)
}

use common::json_stdout as json;

#[test]
fn both_modes_with_reference_and_ground_truth() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let png = |n: &str| dir.path().join(n).to_string_lossy().to_string();
    let (a, b, c) = (png("cell.png"), png("pos.png"), png("exact.png"));
    let cell = json(&render(
        &cache,
        &[
            "--level",
            "1",
            "--nn",
            "cell",
            "--reference",
            "--json",
            "--out",
            &a,
        ],
    ));
    assert_eq!(cell["mode"], "full");
    assert!(cell["samples"].as_u64().unwrap() > 1000);
    assert!(cell["sample_agreement"].as_f64().unwrap() > 0.9, "{cell}");
    assert!(cell["psnr_vs_exact_db"].as_f64().unwrap() > 25.0, "{cell}");
    assert!(
        cell["psnr_vs_ground_truth_db"].as_f64().unwrap() > 15.0,
        "{cell}"
    );
    for stage in [
        "frame",
        "cpu_ray_setup",
        "cpu_interpolation",
        "cpu_nn",
        "cpu_compositing",
    ] {
        assert!(cell["seconds"][stage].as_f64().unwrap() >= 0.0, "{stage}");
    }
    let img = image::open(&a).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (48, 40));
    assert!(
        img.pixels().any(|p| p.0 != [0, 0, 0]),
        "the labels TF shows something"
    );

    let pos = json(&render(
        &cache,
        &[
            "--level",
            "2",
            "--mode",
            "position",
            "--reference",
            "--json",
            "--out",
            &b,
        ],
    ));
    assert_eq!(pos["mode"], "position");
    assert!(pos["sample_agreement"].is_null());
    let share = pos["differing_pixel_share_vs_exact"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&share));

    // An empty TF with early termination off leaves the background everywhere.
    let empty = json(&render(
        &cache,
        &[
            "--level",
            "1",
            "--nn",
            "exact",
            "--tf",
            "empty",
            "--early-termination",
            "1",
            "--background",
            "0.2,0.4,0.6",
            "--json",
            "--out",
            &c,
        ],
    ));
    assert_eq!(empty["rays_terminated_early"], 0);
    let img = image::open(&c).unwrap().to_rgb8();
    assert!(
        img.pixels().all(|p| p.0 == [51, 102, 153]),
        "{:?}",
        img.get_pixel(24, 20)
    );

    // The flat baseline renders in position mode.
    let flat = json(&render(
        &cache,
        &["--level", "0", "--mode", "position", "--json", "--out", &b],
    ));
    assert_eq!(flat["landmarks"], 14 * 14 * 14);
}

#[test]
fn bad_requests_fail_clearly() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let out = dir.path().join("x.png").to_string_lossy().to_string();
    common::assert_clean_failure(
        &render(&cache, &["--level", "7", "--out", &out]),
        "--level 7 does not exist",
    );
    common::assert_clean_failure(
        &render(&cache, &["--level", "0", "--nn", "exact", "--out", &out]),
        "level 0",
    );
    let missing = dir.path().join("nope.json").to_string_lossy().to_string();
    common::assert_clean_failure(
        &render(&cache, &["--tf", &missing, "--out", &out]),
        "nope.json",
    );
    common::assert_clean_failure(&render(&cache, &["--step", "0", "--out", &out]), "step");
    assert!(!std::path::Path::new(&out).exists());
}

fn compare(cache: &str, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "compare",
        "phantom",
        "--dims",
        "14,14,14",
        "--levels",
        "2",
        "--cache",
        cache,
        "--size",
        "40x32",
        "--tsne-iterations",
        "100",
        "--exaggeration-iterations",
        "50",
    ];
    args.extend_from_slice(extra);
    common::run(&args)
}

/// `compare`: a labelled grid of levels × modes with single images beside it, the JSON per
/// cell, and clear errors for bad requests.
#[test]
fn compare_writes_a_grid_and_refuses_bad_requests() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let grid = dir.path().join("g.png");
    let g = grid.to_string_lossy().to_string();
    let out = json(&compare(
        &cache,
        &[
            "--compare-levels",
            "1,2",
            "--nn",
            "exact",
            "--json",
            "--out",
            &g,
        ],
    ));
    let cells = out["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 4);
    for c in cells {
        let path = c["image"].as_str().unwrap();
        let img = image::open(path).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (40, 32));
        if c["mode"] == "full" {
            // Exact against exact: the same frame.
            assert_eq!(c["identical_to_exact"], true, "{c}");
        } else {
            assert!(
                c["differing_pixel_share_vs_exact"].as_f64().unwrap() > 0.0,
                "{c}"
            );
        }
    }
    let g = image::open(&grid).unwrap().to_rgb8();
    assert!(g.width() >= 80 && g.height() >= 64, "{:?}", g.dimensions());

    common::assert_clean_failure(
        &compare(
            &cache,
            &[
                "--compare-levels",
                "7",
                "--out",
                &dir.path().join("x.png").to_string_lossy(),
            ],
        ),
        "does not exist",
    );
    common::assert_clean_failure(
        &compare(
            &cache,
            &[
                "--tf",
                "/no/such/tf.json",
                "--out",
                &dir.path().join("y.png").to_string_lossy(),
            ],
        ),
        "tf.json",
    );
}

/// `compare --nn cell-exact`: the exact backend's frames, and a second grid starts from the
/// sets the first built and stored.
#[test]
fn compare_with_cell_exact_is_exact_and_reuses_the_stored_sets() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache").to_string_lossy().to_string();
    let g = dir.path().join("g.png").to_string_lossy().to_string();
    let args = [
        "--compare-levels",
        "1,2",
        "--modes",
        "full",
        "--nn",
        "cell-exact",
        "--json",
        "--out",
        &g,
    ];
    let first = compare(&cache, &args);
    let second = compare(&cache, &args);
    for (run, out) in [("first", &first), ("second", &second)] {
        let r = json(out);
        let cells = r["cells"].as_array().unwrap();
        assert_eq!(cells.len(), 2, "{run}: {r}");
        for c in cells {
            assert_eq!(c["identical_to_exact"], true, "{run}: {c}");
        }
    }
    let loaded = |out: &std::process::Output| {
        String::from_utf8_lossy(&out.stderr)
            .lines()
            .filter(|l| l.contains("cell-exact sets loaded from"))
            .count()
    };
    assert_eq!(loaded(&first), 0);
    assert_eq!(
        loaded(&second),
        2,
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
}
