//! `hsne-volume gpu-bench`: the GPU renderer offscreen, with no display server, on whatever
//! adapter exists (lavapipe in CI), each frame against the CPU renderer's.
//!
//! Without a Vulkan driver the drawing test is skipped with a printed reason;
//! `HSNE_VOLUME_REQUIRE_GPU=1` (set by CI) turns that skip into a failure. A build without the
//! viewer has no GPU renderer (`gpu-bench` says so), so these tests need the feature.
#![cfg(feature = "viewer")]

mod common;

/// The phantom, hierarchy and embedding settings both tests use (two landmark levels of the
/// 24³ phantom, its cache in `cache`).
fn data_args(cache: &str) -> Vec<&str> {
    vec![
        "gpu-bench",
        "phantom",
        "--dims",
        "24,24,24",
        "--levels",
        "2",
        "--cache",
        cache,
    ]
}

/// Whether a Vulkan driver is installed; without one the test `what` is skipped with the
/// reason printed (a failure under `HSNE_VOLUME_REQUIRE_GPU=1`).
fn has_vulkan(what: &str) -> bool {
    let found = common::vulkan_driver().is_some();
    if !found {
        common::skip_gpu_test(
            what,
            "no Vulkan driver manifest (install mesa-vulkan-drivers)",
        );
    }
    found
}

#[test]
fn gpu_bench_draws_both_modes_without_a_display_and_matches_the_cpu() {
    if !has_vulkan("gpu-bench test") {
        return;
    }
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let json = dir.path().join("bench.json");
    let mut args = data_args(cache.to_str().unwrap());
    args.extend([
        "--level",
        "2",
        // Full-data frames cost seconds on lavapipe: a small image, few frames.
        "--size",
        "96x72",
        "--frames",
        "2",
        "--warm-up",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    // No display server: no DISPLAY, no Wayland socket, no xvfb-run.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hsne-volume"))
        .args(&args)
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .expect("start hsne-volume");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "gpu-bench failed: {stderr}");
    eprintln!("{stderr}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).unwrap()).expect("JSON report");
    let name = report["adapter"]["name"].as_str().unwrap_or("");
    assert!(!name.is_empty(), "no adapter name: {report}");
    let views = report["views"].as_array().expect("views");
    // 1 level × 2 modes × the 3 default cameras.
    assert_eq!(views.len(), 6, "{report}");
    for v in views {
        let ms = v["ms_per_frame"]["median"].as_f64().unwrap();
        assert!(ms > 0.0 && ms.is_finite(), "{v}");
        assert_eq!(v["ms_per_frame"]["frames"], 2, "{v}");
        assert_eq!(v["level"], 2, "{v}");
        // Identical images have no finite PSNR.
        let db = v["psnr_vs_cpu_db"].as_f64().unwrap_or(f64::INFINITY);
        assert!(
            db >= 60.0,
            "level {} {} orbit {}: {db:.1} dB against the CPU",
            v["level"],
            v["mode"],
            v["orbit"]
        );
        // A frame that shows only the background would match trivially.
        assert!(v["cpu_ms"].as_f64().unwrap() > 0.0);
    }
    let modes: std::collections::BTreeSet<&str> =
        views.iter().filter_map(|v| v["mode"].as_str()).collect();
    assert_eq!(
        modes.into_iter().collect::<Vec<_>>(),
        ["full", "position"],
        "{report}"
    );
}

/// The share of cells the material's full-data upload left to sample, from its log line.
fn full_mode_sampled_shares(stderr: &str) -> Vec<f64> {
    stderr
        .lines()
        .filter(|l| l.contains("Full mode"))
        .filter_map(|l| {
            let rest = l.split("empty-space skipping: ").nth(1)?;
            rest.split(' ').next()?.parse().ok()
        })
        .collect()
}

#[test]
fn gpu_cell_exact_sets_match_the_exact_cpu_renderer_with_and_without_skipping() {
    if !has_vulkan("gpu-bench cell-exact test") {
        return;
    }
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    for (levels, skipping, orbits) in [
        ("1,2", true, "35,25;250,60;125,-20"),
        ("1", false, "125,-20"),
    ] {
        let json = dir.path().join(format!("cell-exact-{skipping}.json"));
        let mut args = data_args(cache.to_str().unwrap());
        args.extend([
            "--level",
            levels,
            "--mode",
            "full",
            "--nn",
            "cell-exact",
            "--size",
            "64x48",
            "--orbit",
            orbits,
            "--frames",
            "1",
            "--warm-up",
            "0",
            // The frames are 67.5-69.3 dB (one level of 255 on 2-3 % of pixels, as for the cell
            // search); a ray cut short by llvmpipe's loop limit gave 59.3 dB.
            "--min-psnr",
            "66",
            "--json",
            json.to_str().unwrap(),
        ]);
        if !skipping {
            args.push("--no-skipping");
        }
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_hsne-volume"))
            .args(&args)
            .env_remove("DISPLAY")
            .env_remove("WAYLAND_DISPLAY")
            .output()
            .expect("start hsne-volume");
        let stderr = String::from_utf8_lossy(&out.stderr);
        // --min-psnr 66 fails the run when a GPU frame is below 66 dB against the CPU's exact
        // backend (a ray cut short, a cell skipped that shows, a set without the answer).
        assert!(out.status.success(), "gpu-bench failed: {stderr}");
        let report: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&json).unwrap()).expect("JSON report");
        assert_eq!(report["full_search"], "cell-exact", "{report}");
        let views = report["views"].as_array().expect("views");
        let expected = levels.split(',').count() * orbits.split(';').count();
        assert_eq!(views.len(), expected, "{report}");
        for v in views {
            assert_eq!(v["skipping"], skipping, "{v}");
            let db = v["psnr_vs_cpu_db"].as_f64().unwrap_or(f64::INFINITY);
            assert!(db >= 66.0, "{v}");
        }
        // The phantom's background landmarks are transparent: with skipping some cells show
        // nothing and are skipped; without it no share is uploaded.
        let shares = full_mode_sampled_shares(&stderr);
        if skipping {
            assert_eq!(shares.len(), 2, "{stderr}");
            assert!(shares.iter().all(|&s| s > 0.0 && s < 100.0), "{shares:?}");
        } else {
            assert!(shares.is_empty(), "{shares:?}: {stderr}");
        }
    }
}

#[test]
fn gpu_bench_refuses_bad_settings_before_drawing() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    for (extra, expect) in [
        (&["--frames", "0"][..], "--frames"),
        (&["--step", "0"][..], "--step"),
        (&["--level", "7"][..], "--level 7 does not exist"),
        (&["--mode", "sideways"][..], "invalid value"),
        (
            &["--no-skipping"][..],
            "--no-skipping applies to --nn cell-exact",
        ),
    ] {
        let mut args = data_args(cache.to_str().unwrap());
        args.extend(extra);
        let out = common::run(&args[..]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{extra:?} was accepted");
        assert!(stderr.contains(expect), "{extra:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{extra:?}: {stderr}");
    }
}

#[test]
fn gpu_bench_without_an_adapter_says_so_and_fails() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let mut args = data_args(cache.to_str().unwrap());
    args.extend(["--frames", "1"]);
    // A Vulkan loader pointed at a driver that does not exist finds no adapter.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hsne-volume"))
        .args(&args)
        .env("VK_DRIVER_FILES", dir.path().join("no-driver.json"))
        .env("VK_ICD_FILENAMES", dir.path().join("no-driver.json"))
        .env("WGPU_BACKEND", "vulkan")
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .expect("start hsne-volume");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "drew without an adapter: {stderr}");
    assert!(
        stderr.contains("the GPU renderer could not start"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(out.stdout.is_empty(), "a report without frames");
}
