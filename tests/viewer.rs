//! The viewer window opens (under Xvfb when there is no display) on software Vulkan and a
//! screenshot of it shows the volume.
//!
//! Without a display server or a GPU adapter the test is skipped with a printed reason;
//! `HSNE_VOLUME_REQUIRE_GPU=1` (set by CI) turns that skip into a failure.

#![cfg(feature = "viewer")]

mod common;

use std::path::Path;
use std::process::Command;

fn on_path(tool: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()))
}

/// Skips (or, when CI requires GPU tests, fails) with a reason.
fn skip(reason: &str) {
    if std::env::var("HSNE_VOLUME_REQUIRE_GPU").is_ok_and(|v| v == "1") {
        panic!("GPU test required (HSNE_VOLUME_REQUIRE_GPU=1) but it cannot run: {reason}");
    }
    eprintln!("SKIPPED: viewer screenshot test: {reason}");
}

/// Runs the viewer with `args`, under xvfb-run when there is no DISPLAY. `None` = skipped.
fn run_viewer(args: &[&str]) -> Option<std::process::Output> {
    let bin = env!("CARGO_BIN_EXE_hsne-volume");
    let has_display = std::env::var_os("DISPLAY").is_some();
    if !has_display && !on_path("xvfb-run") {
        skip("no DISPLAY and no xvfb-run (install xvfb)");
        return None;
    }
    let runtime = common::tempdir();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(runtime.path(), std::fs::Permissions::from_mode(0o700)).unwrap();
    }
    let mut cmd = if has_display {
        Command::new("timeout")
    } else {
        let mut c = Command::new("timeout");
        c.args(["600", "xvfb-run", "-a", "-s", "-screen 0 1280x720x24"]);
        c
    };
    if has_display {
        cmd.arg("600");
    }
    let out = cmd
        .arg(bin)
        .args(args)
        .env("XDG_RUNTIME_DIR", runtime.path())
        .output()
        .expect("timeout/xvfb-run start");
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let lower = stderr.to_lowercase();
        if lower.contains("adapter") || lower.contains("unable to find a gpu") {
            skip(&format!(
                "no GPU adapter (install mesa-vulkan-drivers): {stderr}"
            ));
            return None;
        }
        panic!("viewer failed ({}): {stderr}", out.status);
    }
    Some(out)
}

fn screenshot_pixels(path: &Path) -> image::RgbImage {
    image::open(path)
        .expect("screenshot is a readable PNG")
        .to_rgb8()
}

#[test]
fn viewer_window_screenshot_shows_the_volume() {
    let dir = common::tempdir();
    let shot = dir.path().join("viewer.png");
    let Some(_) = run_viewer(&[
        "view",
        "phantom",
        "--dims",
        "48,48,48",
        "--channels",
        "8",
        "--size",
        "400x300",
        "--frames",
        "10",
        "--screenshot",
        shot.to_str().unwrap(),
    ]) else {
        return;
    };
    let img = screenshot_pixels(&shot);
    assert!(
        img.width() >= 300 && img.height() >= 200,
        "{}x{}",
        img.width(),
        img.height()
    );
    // The clear colour is a near-black grey; the volume is drawn in the ramp's colours.
    let background = image::Rgb([16u8, 16, 20]);
    let far = |p: &image::Rgb<u8>| {
        p.0.iter()
            .zip(background.0)
            .map(|(a, b)| (*a as i32 - b as i32).abs())
            .sum::<i32>()
            > 40
    };
    let drawn = img.pixels().filter(|p| far(p)).count() as f64 / img.pixels().len() as f64;
    let mut colours: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    colours.sort_unstable();
    colours.dedup();
    assert!(
        drawn > 0.05,
        "only {:.1}% of pixels show the volume",
        drawn * 100.0
    );
    assert!(
        colours.len() > 30,
        "only {} distinct colours: no structure",
        colours.len()
    );
    // The corners lie outside the box: background.
    assert!(!far(img.get_pixel(0, 0)) && !far(img.get_pixel(img.width() - 1, img.height() - 1)));
    eprintln!(
        "viewer screenshot: {:.1}% of pixels drawn, {} colours",
        drawn * 100.0,
        colours.len()
    );
}

/// PSNR in dB of two 8-bit RGB images of the same size (∞ when identical).
fn psnr(a: &image::RgbImage, b: &image::RgbImage) -> f64 {
    assert_eq!(a.dimensions(), b.dimensions(), "image sizes differ");
    let se: f64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum();
    let mse = se / a.as_raw().len() as f64;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (255.0f64 * 255.0 / mse).log10()
    }
}

/// Renders the 24³ phantom's level 1 in `mode` with `hsne-volume render` (CPU) and with the
/// viewer's material (GPU, same camera, TF, step and background) and returns the PSNR.
fn gpu_vs_cpu(mode: &str) -> Option<f64> {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let (cpu, gpu) = (dir.path().join("cpu.png"), dir.path().join("gpu.png"));
    let common_args = [
        "phantom",
        "--dims",
        "24,24,24",
        "--levels",
        "2",
        "--cache",
        cache.to_str().unwrap(),
        "--level",
        "1",
        "--mode",
        mode,
        "--fov",
        "35",
        "--size",
        "160x120",
    ];
    // The CPU frame first: it builds the cached hierarchy and embedding the viewer then loads.
    let out = common::run(
        &[
            &["render"][..],
            &common_args,
            &["--orbit", "35,25", "--out", cpu.to_str().unwrap()],
        ]
        .concat(),
    );
    assert!(
        out.status.success(),
        "render failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = run_viewer(
        &[
            &["view"][..],
            &common_args,
            &[
                "--camera-orbit",
                "35,25",
                "--background",
                "0,0,0",
                "--frames",
                "6",
                "--screenshot",
                gpu.to_str().unwrap(),
            ],
        ]
        .concat(),
    )?;
    let frame_time = String::from_utf8_lossy(&out.stderr)
        .lines()
        .find(|l| l.starts_with("frame time"))
        .unwrap_or("frame time: not logged")
        .to_string();
    let p = psnr(&screenshot_pixels(&cpu), &screenshot_pixels(&gpu));
    eprintln!("{mode} mode, GPU vs CPU at 160×120: PSNR {p:.1} dB; GPU {frame_time}");
    Some(p)
}

#[test]
fn gpu_position_mode_matches_the_cpu_renderer() {
    if let Some(p) = gpu_vs_cpu("position") {
        assert!(p >= 35.0, "position mode PSNR {p:.1} dB < 35 dB");
    }
}

/// The cell search on the GPU against the CPU's. (Before its loops had constant trip counts
/// this was ≈ 18 dB on lavapipe: llvmpipe ends an invocation's loops after 65,535 iterations in
/// total, which cut full-data rays short.)
#[test]
fn gpu_full_mode_matches_the_cpu_renderer() {
    if let Some(p) = gpu_vs_cpu("full") {
        assert!(p >= 35.0, "full mode PSNR {p:.1} dB < 35 dB");
    }
}
