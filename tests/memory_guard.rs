//! The memory guard (issue 19, item 4): a build that cannot fit is refused at once, before
//! anything is allocated, with what would fit.

mod common;

use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn run_with_limit(limit: &str, args: &[&str]) -> (Output, Duration) {
    let clock = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_hsne-volume"))
        .args(args)
        .env("HSNE_VOLUME_MEMORY_LIMIT", limit)
        .output()
        .expect("the binary runs");
    (out, clock.elapsed())
}

#[test]
fn an_oversized_phantom_is_refused_before_it_is_generated() {
    let cache = common::tempdir();
    let cache = cache.path().to_str().unwrap();
    // 600³ × 26 attributes: 21 GiB of attributes alone; at 8 GiB the phantom could not even
    // be generated, so an answer in seconds means nothing was allocated.
    let image = format!("{cache}/out.png");
    for command in ["preprocess", "render", "compare"] {
        let mut args = vec![command, "--dims", "600,600,600", "--cache", cache];
        if command != "preprocess" {
            args.extend(["--out", &image]);
        }
        let (out, took) = run_with_limit("8", &args);
        common::assert_clean_failure(&out, "needs about 338.0 GiB at its peak");
        let stderr = String::from_utf8_lossy(&out.stderr);
        for fits in [
            "--downsample 4",
            "--mask auto, otsu or FILE",
            "8.0 GiB is available",
        ] {
            assert!(stderr.contains(fits), "{command}: lacks {fits:?}: {stderr}");
        }
        assert!(took < Duration::from_secs(20), "{command} took {took:?}");
    }
    // Under the machine's own memory (no override) it is refused too: nowhere near 338 GiB.
    let out = common::run(&["preprocess", "--dims", "600,600,600", "--cache", cache]);
    common::assert_clean_failure(&out, "needs about 338.0 GiB");
}

#[test]
fn a_file_volume_is_checked_before_its_build_and_suggests_a_smaller_k() {
    let dir = common::tempdir();
    let path = dir.path().join("ramp.nii");
    let dims = [20, 20, 20];
    let values: Vec<f32> = (0..8000).map(|i| (i % 37) as f32).collect();
    common::write_nifti(&path, dims, &values);
    let cache = dir.path().join("cache");
    let (file, cache) = (path.to_str().unwrap(), cache.to_str().unwrap());
    // 8,000 voxels × 1 attribute at k = 90: about 75 MiB; 0.07 GiB fits k = 60 or so.
    let (out, _) = run_with_limit(
        "0.07",
        &["preprocess", file, "--no-embed", "--cache", cache],
    );
    common::assert_clean_failure(&out, "the hierarchy of 8000 voxels × 1 attributes");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("--knn "), "{stderr}");
    // The same file with a k that fits builds.
    let k = stderr
        .split("--knn ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|k| k.parse::<usize>().ok())
        .expect("a --knn suggestion");
    let (out, _) = run_with_limit(
        "0.07",
        &[
            "preprocess",
            file,
            "--no-embed",
            "--knn",
            &k.to_string(),
            "--cache",
            cache,
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // `off` builds whatever the estimate says; nonsense is refused.
    let (out, _) = run_with_limit("off", &["preprocess", file, "--no-embed", "--cache", cache]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (out, _) = run_with_limit(
        "lots",
        &[
            "preprocess",
            file,
            "--no-embed",
            "--rebuild",
            "--cache",
            cache,
        ],
    );
    common::assert_clean_failure(&out, "HSNE_VOLUME_MEMORY_LIMIT=\"lots\"");
}

#[test]
fn a_flat_baseline_that_cannot_fit_is_refused_before_the_build() {
    let cache = common::tempdir();
    let cache = cache.path().to_str().unwrap();
    // 40³ × 26 at k = 90: the hierarchy needs about 0.16 GiB, its flat t-SNE baseline about
    // 0.21 GiB more; at 0.19 GiB the build would fit and the baseline would not.
    let (out, took) = run_with_limit(
        "0.19",
        &[
            "preprocess",
            "--dims",
            "40,40,40",
            "--flat",
            "--cache",
            cache,
        ],
    );
    common::assert_clean_failure(
        &out,
        "the flat t-SNE baseline of 64000 voxels with k = 90 needs about",
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("leave out --flat"), "{stderr}");
    assert!(
        !stderr.contains("kNN graph"),
        "refused before the build: {stderr}"
    );
    assert!(took < Duration::from_secs(20), "took {took:?}");
    assert!(
        std::fs::read_dir(cache).map_or(0, |d| d.count()) == 0,
        "nothing was built"
    );
}
