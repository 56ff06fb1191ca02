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

/// Why the viewer cannot run here, decided before it is started: no display (and no
/// xvfb-run), or no Vulkan driver. `None`: it can run, and any failure is a failure.
fn cannot_run() -> Option<String> {
    let has_display = std::env::var_os("DISPLAY").is_some();
    if !has_display && !on_path("xvfb-run") {
        return Some("no DISPLAY and no xvfb-run (install xvfb)".into());
    }
    if common::vulkan_driver().is_none() {
        return Some(format!(
            "no Vulkan driver manifest in {} (install mesa-vulkan-drivers)",
            common::ICD_DIRS.join(", ")
        ));
    }
    None
}

/// Runs the viewer with `args`, under xvfb-run when there is no DISPLAY. `None` = skipped,
/// which is decided before the run (see [`cannot_run`]): once started, a crash, a shader
/// error or a timeout fails the test.
/// One viewer at a time: lavapipe renders on the CPU's cores, and several software-rendered
/// viewers at once (the test harness runs tests in parallel) slow each other down past the
/// timeout on a 2-core machine.
static ONE_VIEWER: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Wall-clock limit of one viewer run. A full-data frame costs seconds on lavapipe and more on
/// a loaded 2-core CI machine (the comparison grid's level-1 full-data cell took 222 s for its
/// settle frames there at 160×120), so the limit is generous; a hang still fails.
const VIEWER_TIMEOUT_S: u32 = 1200;

fn run_viewer(args: &[&str]) -> Option<std::process::Output> {
    if let Some(reason) = cannot_run() {
        common::skip_gpu_test("viewer screenshot test", &reason);
        return None;
    }
    // A test that failed while holding the lock leaves it poisoned; the next may still run.
    let _one = ONE_VIEWER.lock().unwrap_or_else(|e| e.into_inner());
    let bin = env!("CARGO_BIN_EXE_hsne-volume");
    let has_display = std::env::var_os("DISPLAY").is_some();
    let runtime = common::tempdir();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(runtime.path(), std::fs::Permissions::from_mode(0o700)).unwrap();
    }
    let mut cmd = Command::new("timeout");
    cmd.arg(VIEWER_TIMEOUT_S.to_string());
    if !has_display {
        cmd.args(["xvfb-run", "-a", "-s", "-screen 0 1280x720x24"]);
    }
    let out = cmd
        .arg(bin)
        .args(args)
        .env("XDG_RUNTIME_DIR", runtime.path())
        .output()
        .expect("timeout/xvfb-run start");
    assert!(
        out.status.success(),
        "viewer failed ({}{}): {}",
        out.status,
        if out.status.code() == Some(124) {
            format!(", timed out after {VIEWER_TIMEOUT_S} s")
        } else {
            String::new()
        },
        String::from_utf8_lossy(&out.stderr)
    );
    // Bevy logs a shader that does not compile (and other render failures) as an error and
    // goes on drawing the overlay without the volume: that is a failure too.
    let stderr = String::from_utf8_lossy(&out.stderr);
    let errors: Vec<&str> = stderr.lines().filter(|l| l.contains("ERROR")).collect();
    assert!(errors.is_empty(), "the viewer logged errors: {errors:#?}");
    Some(out)
}

/// Whether a pixel differs from the viewer's default clear colour (a near-black grey): the
/// volume, or the overlay, is drawn there.
fn far_from_background(p: &image::Rgb<u8>) -> bool {
    let background = image::Rgb([16u8, 16, 20]);
    p.0.iter()
        .zip(background.0)
        .map(|(a, b)| (*a as i32 - b as i32).abs())
        .sum::<i32>()
        > 40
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
        // The preview alone (the default start would build the hierarchy first).
        "--mode",
        "channel",
        "--size",
        "1000x500",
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
    let far = far_from_background;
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

/// Orbit cameras (azimuth, elevation in degrees) the GPU is checked against the CPU at: the
/// default view, one from below and one from high above the other side.
const CAMERAS: [&str; 3] = ["35,25", "125,-20", "250,60"];

/// Least PSNR of the GPU against the CPU renderer; lavapipe measures about 69 dB (the
/// comparison lines of `benches/results/2026-12-15-lavapipe-viewer`).
const GPU_VS_CPU_DB: f64 = 60.0;

/// Renders the 24³ phantom's level 1 in `mode` with `hsne-volume render` (CPU) and with the
/// viewer's material (GPU, same camera at `orbit`, TF, step and background) and returns the
/// PSNR.
fn gpu_vs_cpu(mode: &str, orbit: &str) -> Option<f64> {
    gpu_vs_cpu_on(&["phantom", "--dims", "24,24,24"], mode, orbit)
}

/// [`gpu_vs_cpu`] on the data that `data` (DATA arguments and data options) names.
fn gpu_vs_cpu_on(data: &[&str], mode: &str, orbit: &str) -> Option<f64> {
    gpu_vs_cpu_drafted(data, mode, orbit, None)
}

/// [`gpu_vs_cpu_on`]; with `draft` = (step, factor) the viewer marches at `step` in draft
/// (coarse frames at `factor` times it) and the CPU at `step · factor`.
fn gpu_vs_cpu_drafted(
    data: &[&str],
    mode: &str,
    orbit: &str,
    draft: Option<(f32, f32)>,
) -> Option<f64> {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let (cpu, gpu) = (dir.path().join("cpu.png"), dir.path().join("gpu.png"));
    let common_args = [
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
    let (cpu_step, view_step, factor) = match draft {
        Some((step, factor)) => (step * factor, step, factor),
        None => (0.5, 0.5, 4.0),
    };
    let (cpu_step, view_step, factor) = (
        cpu_step.to_string(),
        view_step.to_string(),
        factor.to_string(),
    );
    // The CPU frame first: it builds the cached hierarchy and embedding the viewer then loads.
    let out = common::run(
        &[
            &["render"][..],
            data,
            &common_args,
            &["--step", &cpu_step],
            &["--orbit", orbit, "--out", cpu.to_str().unwrap()],
        ]
        .concat(),
    );
    assert!(
        out.status.success(),
        "render failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let script = format!("draft on; wait 3; screenshot {}; exit", gpu.display());
    let shot: Vec<&str> = if draft.is_some() {
        vec!["--script", &script]
    } else {
        vec!["--frames", "6", "--screenshot", gpu.to_str().unwrap()]
    };
    let out = run_viewer(
        &[
            &["view"][..],
            data,
            &common_args,
            &["--step", &view_step, "--coarse-step", &factor],
            &[
                "--camera-orbit",
                orbit,
                "--overlay",
                "false",
                "--background",
                "0,0,0",
            ],
            &shot,
        ]
        .concat(),
    )?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    let frame_time = match stderr.lines().find(|l| l.starts_with("frame time")) {
        Some(l) => l.to_string(),
        None if draft.is_some() => "(scripted: no frame time)".into(),
        None => panic!("the viewer logged no frame time: {stderr}"),
    };
    if mode == "position" {
        // The GPU skips the cells no painted texel can colour; the picture must not show it.
        let sampled: f64 = stderr
            .split("empty-space skipping: ")
            .nth(1)
            .and_then(|rest| rest.split(' ').next())
            .and_then(|share| share.parse().ok())
            .unwrap_or_else(|| panic!("position mode did not skip empty space: {stderr}"));
        assert!(sampled < 100.0, "every cell sampled: {stderr}");
        eprintln!("GPU position mode samples {sampled} % of the cells");
    }
    let p = psnr(&screenshot_pixels(&cpu), &screenshot_pixels(&gpu));
    eprintln!(
        "comparison: {mode} mode, orbit {orbit}, {}, GPU step {view_step}{} vs CPU step \
         {cpu_step} at 160×120: PSNR {p:.1} dB; GPU {frame_time}",
        data.join(" "),
        if draft.is_some() {
            format!(" in draft (×{factor})")
        } else {
            String::new()
        }
    );
    Some(p)
}

/// A draft frame (step 0.5 marched at 4× with the opacity corrected in the shader) is the full
/// frame of step 2 on the CPU, in both modes: the coarse frames drawn while the camera moves
/// are the same rule at a longer step, not another picture.
#[test]
fn a_draft_frame_is_the_cpu_frame_at_the_longer_step() {
    for mode in ["position", "full"] {
        let orbit = CAMERAS[0];
        let data = ["phantom", "--dims", "24,24,24"];
        if let Some(p) = gpu_vs_cpu_drafted(&data, mode, orbit, Some((0.5, 4.0))) {
            assert!(
                p >= GPU_VS_CPU_DB,
                "{mode} mode draft, orbit {orbit}: PSNR {p:.1} dB < {GPU_VS_CPU_DB} dB"
            );
        }
    }
}

#[test]
fn gpu_position_mode_matches_the_cpu_renderer() {
    for orbit in CAMERAS {
        if let Some(p) = gpu_vs_cpu("position", orbit) {
            assert!(
                p >= GPU_VS_CPU_DB,
                "position mode, orbit {orbit}: PSNR {p:.1} dB < {GPU_VS_CPU_DB} dB"
            );
        }
    }
}

/// The cell search on the GPU against the CPU's. (Before its loops had constant trip counts
/// this was ≈ 18 dB on lavapipe: llvmpipe ends an invocation's loops after 65,535 iterations in
/// total, which cut full-data rays short.)
#[test]
fn gpu_full_mode_matches_the_cpu_renderer() {
    for orbit in CAMERAS {
        if let Some(p) = gpu_vs_cpu("full", orbit) {
            assert!(
                p >= GPU_VS_CPU_DB,
                "full mode, orbit {orbit}: PSNR {p:.1} dB < {GPU_VS_CPU_DB} dB"
            );
        }
    }
}

/// A clip box cuts the same voxels away on the GPU as on the CPU (`--clip` reaches both
/// `render` and `view`; a GPU that ignored it would show the whole volume).
#[test]
fn gpu_clip_box_matches_the_cpu_renderer() {
    let data = ["phantom", "--dims", "24,24,24", "--clip", "3:20,:,8:"];
    for (mode, orbit) in [
        ("position", CAMERAS[0]),
        ("position", CAMERAS[2]),
        ("full", CAMERAS[1]),
    ] {
        if let Some(p) = gpu_vs_cpu_on(&data, mode, orbit) {
            assert!(
                p >= GPU_VS_CPU_DB,
                "clipped, {mode} mode, orbit {orbit}: PSNR {p:.1} dB < {GPU_VS_CPU_DB} dB"
            );
        }
    }
}

/// Share of pixels of `img` close to the script's widget colour (magenta, opacity 0.8).
fn magenta_share(img: &image::RgbImage) -> f64 {
    let m = img
        .pixels()
        .filter(|p| {
            let [r, g, b] = p.0;
            r > 120 && b > 120 && (g as i32) < (r.min(b) as i32) / 2
        })
        .count();
    m as f64 / img.pixels().len() as f64
}

/// A whole session, scripted: start on the phantom in 2D-position mode, switch level, paint a
/// widget, switch to full-data mode, record a comparison grid of levels 1–2 × both modes on the
/// GPU, exit. The grid and its single images exist; the cells differ where they should (the
/// widget's colour shows at both levels, carried to level 1; the two modes of a level differ;
/// full-data mode on the GPU matches the CPU's exact render as the caption's PSNR says).
#[test]
fn scripted_session_records_a_comparison_grid() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let grid = dir.path().join("grid.png");
    let script = format!(
        "level 2; widget rectangle; mode full; compare 1,2 full,position {}; exit",
        grid.display()
    );
    let Some(out) = run_viewer(&[
        "view",
        "phantom",
        "--dims",
        "24,24,24",
        "--levels",
        "2",
        "--cache",
        cache.to_str().unwrap(),
        "--mode",
        "position",
        "--size",
        "120x90",
        "--script",
        &script,
    ]) else {
        return;
    };
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("comparison grid:"), "no grid reported: {log}");
    let g = screenshot_pixels(&grid);
    let cell = |level: usize, mode: &str| {
        screenshot_pixels(&dir.path().join(format!("grid-level{level}-{mode}.png")))
    };
    let (f1, p1, f2, p2) = (
        cell(1, "full"),
        cell(1, "position"),
        cell(2, "full"),
        cell(2, "position"),
    );
    // Two columns of 120-pixel-wide renders with captions under them.
    assert!(
        g.width() >= 2 * 120 && g.height() >= 2 * 90,
        "grid {:?}",
        g.dimensions()
    );
    assert_eq!(f1.dimensions(), (120, 90));
    // The widget painted on level 2 shows there in full mode and is carried to level 1.
    let (m1, m2) = (magenta_share(&f1), magenta_share(&f2));
    eprintln!(
        "magenta share: level 1 full {m1:.3}, level 2 full {m2:.3}, position {:.3} / {:.3}",
        magenta_share(&p1),
        magenta_share(&p2)
    );
    assert!(m2 > 0.005, "the level-2 widget is not visible ({m2})");
    assert!(m1 > 0.005, "the widget was not carried to level 1 ({m1})");
    // Full and position mode differ (the 2D-position artefact), and so do the levels.
    assert!(psnr(&f1, &p1) < 60.0 && psnr(&f2, &p2) < 60.0);
    assert!(psnr(&f1, &f2) < 60.0);
    // Each full-data cell agrees with the CPU's exact render (its caption's PSNR, logged);
    // a missing or unreadable line fails.
    let lines: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("comparison: level"))
        .collect();
    let full: Vec<&&str> = lines.iter().filter(|l| l.contains(" full:")).collect();
    assert_eq!(
        full.len(),
        2,
        "one full-data comparison line per level: {lines:?}"
    );
    for line in full {
        eprintln!("{line}");
        let db = line
            .rsplit("exact ")
            .next()
            .and_then(|s| s.split_whitespace().next())
            .map(|s| match s {
                "∞" => f64::INFINITY,
                s => s.trim_end_matches("dB").parse().unwrap_or(f64::NAN),
            })
            .unwrap_or(f64::NAN);
        assert!(
            db >= FULL_CELL_VS_EXACT_DB,
            "GPU full mode vs CPU exact: {line}"
        );
    }
}

/// Least PSNR of a comparison grid's GPU full-data cell against the CPU's exact render. The
/// GPU searches (the cell backend) where the reference is exact, and the script's widget
/// recolours one class, so wrong answers at class borders show: lavapipe measures 38.8 dB at
/// level 1 and 40.0 dB at level 2 (`benches/results/2026-12-15-lavapipe-viewer`).
const FULL_CELL_VS_EXACT_DB: f64 = 35.0;

/// Drill-down, scripted, from the channel preview (whose hierarchy loads on demand): paint a
/// widget on level 2, drill into the level-1 landmarks under it
/// (only they stay coloured, with the widget's colour carried down), then back up: the picture
/// before the drill-down returns.
#[test]
fn scripted_drill_down_and_back() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let shot = |n: &str| dir.path().join(format!("{n}.png"));
    // The second drill-down paints all of its embedding green; backing up carries that to
    // level 2.
    let script = format!(
        "mode full; level 2; widget ellipse; wait 3; screenshot {}; segment {}; drill; wait 3; \
         screenshot {}; back; wait 3; screenshot {}; drill; widget rectangle 0.5,0.5 0,1,0 0.6; back; wait 3; \
         screenshot {}; wait 2; exit",
        shot("before").display(),
        dir.path().join("seg.nii.gz").display(),
        shot("down").display(),
        shot("up").display(),
        shot("carried").display()
    );
    let Some(out) = run_viewer(&[
        "view",
        "phantom",
        "--dims",
        "24,24,24",
        "--levels",
        "2",
        "--cache",
        cache.to_str().unwrap(),
        // Starts on the channel preview: the hierarchy is loaded when `mode full` asks.
        "--mode",
        "channel",
        "--size",
        "120x90",
        "--overlay",
        "false",
        "--script",
        &script,
    ]) else {
        return;
    };
    let log = String::from_utf8_lossy(&out.stderr);
    let line = log
        .lines()
        .find(|l| l.starts_with("drill-down:"))
        .unwrap_or_else(|| panic!("no drill-down reported: {log}"));
    eprintln!("{line}");
    let n: usize = line
        .split_whitespace()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .expect("landmark count");
    assert!(n > 0);
    // The overlay's measured cost of the GPU search setting, for the level shown.
    let measured = log
        .lines()
        .find_map(|l| l.split("search agreement: level 2, ").nth(1))
        .unwrap_or_else(|| panic!("no search agreement measured for level 2: {log}"));
    eprintln!("search agreement: {measured}");
    let share: f64 = measured
        .split(": ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .expect("a share");
    assert!(share > 0.5 && share <= 1.0, "{measured}");
    // The segmentation of the level-2 widget: on the volume's grid, its count in the table.
    let (info, labels) =
        hsne_volume::volume::nifti_io::read_labels(&dir.path().join("seg.nii.gz")).unwrap();
    assert_eq!(info.dims, [24, 24, 24]);
    let table = std::fs::read_to_string(dir.path().join("seg.csv")).unwrap();
    let widget_row = table.lines().nth(2).expect("a row for the widget");
    let counted: usize = widget_row.split(',').nth(4).unwrap().parse().unwrap();
    let segmented = labels.iter().filter(|&&l| l == 1).count();
    eprintln!("segmentation: {segmented} voxels under the widget");
    assert_eq!(counted, segmented, "{table}");
    assert!(segmented > 0 && labels.iter().all(|&l| l <= 1));
    let (before, down, up) = (
        screenshot_pixels(&shot("before")),
        screenshot_pixels(&shot("down")),
        screenshot_pixels(&shot("up")),
    );
    let (pd, pu) = (psnr(&before, &down), psnr(&before, &up));
    eprintln!(
        "PSNR before vs drilled {pd:.1} dB, before vs back up {pu:.1} dB; magenta share \
         drilled {:.3}",
        magenta_share(&down)
    );
    assert!(
        magenta_share(&down) > 0.005,
        "the drilled landmarks lost the carried colour"
    );
    assert!(
        pd < 40.0,
        "the drill-down view shows the same as the level ({pd:.1} dB)"
    );
    assert!(
        pu > 45.0,
        "backing up did not restore the level's picture ({pu:.1} dB)"
    );
    // Edits made inside a drill-down survive backing up, as colours of the level above.
    let carried = log
        .lines()
        .find(|l| l.starts_with("back up: "))
        .unwrap_or_else(|| panic!("no edits carried up: {log}"));
    let green = |img: &image::RgbImage| {
        img.pixels()
            .filter(|p| p.0[1] > 100 && p.0[1] as i32 > 2 * p.0[0] as i32 + 20 && p.0[2] < 80)
            .count() as f64
            / img.pixels().len() as f64
    };
    let after = screenshot_pixels(&shot("carried"));
    eprintln!(
        "{carried}; green share before {:.4}, after backing up {:.4}",
        green(&before),
        green(&after)
    );
    assert!(
        green(&after) > green(&before) + 0.002,
        "the green painted in the drill-down did not come back up"
    );
}

/// Unlabelled data (the phantom's attributes as a NIfTI written by `hsne-volume phantom`,
/// without its label file) opens in 2D-position mode with the default colours: every
/// landmark by its place in the embedding. The volume shows, the corners stay background.
#[test]
fn unlabelled_data_opens_in_position_mode_with_the_embedding_colours() {
    let dir = common::tempdir();
    let data = common::write_phantom_attributes(dir.path(), "24,24,24", "8");
    let cache = dir.path().join("cache");
    let shot = dir.path().join("unlabelled.png");
    let Some(_) = run_viewer(&[
        "view",
        data.to_str().unwrap(),
        "--levels",
        "2",
        "--cache",
        cache.to_str().unwrap(),
        "--mode",
        "position",
        "--overlay",
        "false",
        "--size",
        "160x120",
        "--frames",
        "6",
        "--screenshot",
        shot.to_str().unwrap(),
    ]) else {
        return;
    };
    let img = screenshot_pixels(&shot);
    let far = far_from_background;
    let drawn = img.pixels().filter(|p| far(p)).count() as f64 / img.pixels().len() as f64;
    eprintln!(
        "unlabelled position mode: {:.1} % of pixels drawn",
        drawn * 100.0
    );
    assert!(
        drawn > 0.05,
        "only {:.1} % of pixels show the volume",
        drawn * 100.0
    );
    assert!(!far(img.get_pixel(0, 0)) && !far(img.get_pixel(img.width() - 1, img.height() - 1)));
}

/// A masked volume (the 10³ phantom in an 18³ grid of zeros, `--mask auto`): the GPU's
/// row table, empty-space rule and ray skipping match the CPU renderer's in both modes.
#[test]
fn gpu_matches_the_cpu_on_a_masked_volume() {
    let dir = common::tempdir();
    let data = dir.path().join("padded.nii.gz");
    hsne_volume::volume::nifti_io::write_attributes(&common::padded_phantom(), &data).unwrap();
    let args = [data.to_str().unwrap(), "--mask", "auto"];
    for mode in ["full", "position"] {
        for orbit in &CAMERAS[..2] {
            if let Some(p) = gpu_vs_cpu_on(&args, mode, orbit) {
                assert!(
                    p >= GPU_VS_CPU_DB,
                    "masked, {mode} mode, orbit {orbit}: PSNR {p:.1} dB < {GPU_VS_CPU_DB} dB"
                );
            }
        }
    }
}

/// Pixels whose rays meet a voxel within one voxel of the foreground of
/// [`common::padded_phantom`], seen by `render --orbit AZ,EL --fov 35` at 160×120: outside
/// them every sample's cell has only background corners, so a transparent background leaves
/// the background colour there.
fn near_foreground(orbit: (f32, f32)) -> Vec<bool> {
    use hsne_volume::render::{render, Camera, Mode, RenderSettings};
    let v = common::padded_phantom();
    let [x, y, z] = v.dims();
    let labels = v.labels().unwrap();
    // Label 1 on the foreground and its 26 neighbours.
    let mut near = vec![0u32; labels.len()];
    for k in 0..z {
        for j in 0..y {
            for i in 0..x {
                let inside = (k.saturating_sub(1)..(k + 2).min(z)).any(|kk| {
                    (j.saturating_sub(1)..(j + 2).min(y)).any(|jj| {
                        (i.saturating_sub(1)..(i + 2).min(x))
                            .any(|ii| labels[v.index(ii, jj, kk)] > 0)
                    })
                });
                near[v.index(i, j, k)] = inside as u32;
            }
        }
    }
    let s = v.spacing();
    let world = [x as f32 * s[0], y as f32 * s[1], z as f32 * s[2]];
    let camera = Camera::orbit(world, orbit.0, orbit.1, 35.0, 0.9);
    let settings = RenderSettings {
        width: 160,
        height: 120,
        ..Default::default()
    };
    let colours = [[0.0; 4], [1.0, 1.0, 1.0, 1.0]];
    let mode = Mode::NearestVoxel {
        labels: &near,
        colours: &colours,
    };
    let frame = render(&v, &camera, &mode, &settings).unwrap();
    // One pixel of margin for the GPU's rasterisation.
    let (w, h) = (160i64, 120i64);
    let lit = |px: i64, py: i64| {
        (px.max(0).min(w - 1), py.max(0).min(h - 1)) == (px, py)
            && frame.image.get_pixel(px as u32, py as u32).0 != [0, 0, 0]
    };
    (0..h)
        .flat_map(|py| (0..w).map(move |px| (px, py)))
        .map(|(px, py)| (-1..=1).any(|dy| (-1..=1).any(|dx| lit(px + dx, py + dy))))
        .collect()
}

/// Issue 17's session on a person's own data: three unlabelled single-channel NIfTI files
/// (the padded phantom's first three channels, background exactly 0), scripted through both
/// modes, a widget, a level switch and a comparison grid. The widget's magenta shows in the
/// 3D view in both modes; pixels whose rays cross only background stay the background colour
/// (the background landmark is transparent and the widget does not paint it).
#[test]
fn scripted_session_on_unlabelled_three_file_data() {
    let dir = common::tempdir();
    let v = common::padded_phantom();
    let mut files = Vec::new();
    for c in 0..3 {
        let path = dir.path().join(format!("contrast{c}.nii.gz"));
        let values: Vec<f32> = (0..v.voxel_count()).map(|i| v.voxel(i)[c]).collect();
        common::write_nifti(&path, v.dims(), &values);
        files.push(path.to_str().unwrap().to_string());
    }
    let cache = dir.path().join("cache");
    let shot = |name: &str| dir.path().join(name);
    let script = format!(
        "screenshot {}; level 2; widget rectangle 0.5,0.5; screenshot {}; \
         mode full; screenshot {}; level 1; screenshot {}; compare 1,2 full,position {}; exit",
        shot("position-level1.png").display(),
        shot("position-level2.png").display(),
        shot("full-level2.png").display(),
        shot("full-level1.png").display(),
        shot("grid.png").display(),
    );
    let mut args: Vec<&str> = vec!["view"];
    args.extend(files.iter().map(String::as_str));
    args.extend([
        "--levels",
        "2",
        "--cache",
        cache.to_str().unwrap(),
        "--mode",
        "position",
        "--overlay",
        "false",
        "--camera-orbit",
        "35,25",
        "--fov",
        "35",
        "--background",
        "0,0,0",
        "--size",
        "160x120",
        "--script",
        &script,
    ]);
    let Some(out) = run_viewer(&args) else {
        return;
    };
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("comparison grid:"), "no grid reported: {log}");
    assert!(shot("grid.png").exists());
    let near = near_foreground((35.0, 25.0));
    for name in [
        "position-level1.png",
        "position-level2.png",
        "full-level2.png",
        "full-level1.png",
    ] {
        let img = screenshot_pixels(&shot(name));
        assert_eq!(img.dimensions(), (160, 120), "{name}");
        let stray = img
            .pixels()
            .zip(&near)
            .filter(|(p, &n)| !n && p.0.iter().any(|&c| c > 2))
            .count();
        let drawn = img.pixels().filter(|p| far_from_background(p)).count();
        let m = magenta_share(&img);
        eprintln!("{name}: {drawn} pixels drawn, magenta {m:.3}, {stray} beside the data");
        assert_eq!(stray, 0, "{name}: background voxels drawn");
        assert!(drawn > 200, "{name}: only {drawn} pixels drawn");
        // Before the widget no magenta at all; after it at least ≈ 20 pixels in each view
        // (the embedding colours are at opacity 0.15, the widget's at 0.8).
        if name == "position-level1.png" {
            assert!(m < 0.0005, "{name}: magenta before any widget ({m:.4})");
        } else {
            assert!(
                m >= 0.001,
                "{name}: the widget's colour does not show ({m:.4})"
            );
        }
    }
}

/// The numbers in `text` after `key` up to the next `)` or `]`, e.g. `view pixel (3, 4)`.
fn numbers_after(text: &str, key: &str) -> Vec<f64> {
    let rest = text
        .split(key)
        .nth(1)
        .unwrap_or_else(|| panic!("`{key}` not in `{text}`"));
    let end = rest.find([')', ']']).unwrap_or(rest.len());
    rest[..end]
        .replace("..", " ")
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect()
}

/// A pick in the 3D view names the voxel and landmark of the CPU renderer's first visible
/// sample at that pixel of the same view (`render --pick`): in 2D-position mode with the
/// overlay's panels beside the view (the pixel is the window's), and in full-data mode.
#[test]
fn a_pick_in_3d_is_the_cpu_renderers_first_visible_sample() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let data = ["phantom", "--dims", "24,24,24", "--levels", "2"];
    let cache_args = ["--cache", cache.to_str().unwrap()];
    // Full-data frames are slow on lavapipe: that run is small and without the overlay.
    let runs = [
        (
            "position",
            "900x500",
            "true",
            "pick 450,250; pick 430,200; exit",
        ),
        ("full", "160x120", "false", "pick 80,60; pick 70,50; exit"),
    ];
    for (mode, size, overlay, script) in runs {
        let Some(out) = run_viewer(
            &[
                &["view"][..],
                &data,
                &cache_args,
                &[
                    "--mode",
                    mode,
                    "--level",
                    "2",
                    "--camera-orbit",
                    "35,25",
                    "--size",
                    size,
                    "--overlay",
                    overlay,
                    "--script",
                    script,
                ],
            ]
            .concat(),
        ) else {
            return;
        };
        let log = String::from_utf8_lossy(&out.stderr);
        if overlay == "true" {
            let view = log
                .lines()
                .rfind(|l| l.contains("3D view: x "))
                .unwrap_or_else(|| panic!("no 3D view laid out: {log}"));
            let x = numbers_after(view, "3D view: x ");
            assert!(
                x[0] > 100.0 && x[1] < 800.0,
                "the 3D view should lie between the panels: {view}"
            );
        }
        let picks: Vec<&str> = log.lines().filter(|l| l.contains("pick: window")).collect();
        assert_eq!(picks.len(), 2, "{log}");
        for line in picks {
            check_pick(line, mode, &data, &cache_args, dir.path());
        }
    }
}

/// `render --pick` at the view pixel of the viewer's logged pick gives its voxel and, in
/// full-data mode, its landmark.
fn check_pick(line: &str, mode: &str, data: &[&str], cache_args: &[&str], dir: &Path) {
    eprintln!("{line}");
    let px = numbers_after(line, "view pixel (");
    let size: Vec<u32> = line
        .split("of a ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .unwrap()
        .split('×')
        .map(|n| n.parse().unwrap())
        .collect();
    let voxel = numbers_after(line, "voxel [");
    let cpu = common::json_stdout(&common::run(
        &[
            &["render"][..],
            data,
            cache_args,
            &[
                "--mode",
                mode,
                "--level",
                "2",
                "--orbit",
                "35,25",
                "--size",
                &format!("{}x{}", size[0], size[1]),
                "--pick",
                &format!("{},{}", px[0], px[1]),
                "--json",
                "--out",
                dir.join("cpu.png").to_str().unwrap(),
            ],
        ]
        .concat(),
    ));
    let pick = &cpu["pick"];
    assert!(pick.is_object(), "the CPU frame shows nothing there: {cpu}");
    let cpu_voxel: Vec<f64> = pick["voxel"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(voxel, cpu_voxel, "{line} vs {pick}");
    if mode == "full" {
        let landmark = line.split("landmark ").nth(1).unwrap().trim();
        assert_eq!(landmark, pick["landmark"].to_string(), "{line} vs {pick}");
    }
}

/// A brush on the embedding changes the 3D image only where rays meet the brushed region's
/// voxels (the CPU renderer with a TF of the brush's shape alone says where), and clearing it
/// restores the picture.
#[test]
fn a_brush_changes_the_3d_image_only_where_its_voxels_are() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let shot = |n: &str| dir.path().join(format!("{n}.png"));
    let data = ["phantom", "--dims", "24,24,24", "--levels", "2"];
    let view = [
        "--cache",
        cache.to_str().unwrap(),
        "--mode",
        "position",
        "--level",
        "2",
        "--size",
        "160x120",
        "--background",
        "0,0,0",
    ];
    let script = format!(
        "wait 3; screenshot {}; brush ellipse; wait 3; screenshot {}; brush off; wait 3; \
         screenshot {}; exit",
        shot("plain").display(),
        shot("brushed").display(),
        shot("cleared").display()
    );
    let Some(out) = run_viewer(
        &[
            &["view"][..],
            &data,
            &view,
            &[
                "--camera-orbit",
                "35,25",
                "--overlay",
                "false",
                "--script",
                &script,
            ],
        ]
        .concat(),
    ) else {
        return;
    };
    let log = String::from_utf8_lossy(&out.stderr);
    let line = log
        .lines()
        .find(|l| l.contains("brush: "))
        .unwrap_or_else(|| panic!("no brush: {log}"));
    eprintln!("{line}");
    let widget = &line[line.find('{').expect("the brush as a widget")..];
    let preset = dir.path().join("brush.json");
    std::fs::write(
        &preset,
        format!("{{\"version\": 1, \"name\": \"brush\", \"widgets\": [{widget}]}}"),
    )
    .unwrap();
    let out = common::run(
        &[
            &["render"][..],
            &data,
            &view,
            &[
                "--orbit",
                "35,25",
                "--tf",
                preset.to_str().unwrap(),
                "--out",
                shot("mask").to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (plain, brushed, cleared, mask) = (
        screenshot_pixels(&shot("plain")),
        screenshot_pixels(&shot("brushed")),
        screenshot_pixels(&shot("cleared")),
        screenshot_pixels(&shot("mask")),
    );
    let (w, h) = plain.dimensions();
    // Pixels whose rays meet the brushed region, grown by one pixel for rasterisation.
    let reached = |x: u32, y: u32| {
        (x.saturating_sub(1)..=(x + 1).min(w - 1)).any(|i| {
            (y.saturating_sub(1)..=(y + 1).min(h - 1)).any(|j| mask.get_pixel(i, j).0 != [0; 3])
        })
    };
    let (mut changed, mut outside) = (0, 0);
    for (x, y, p) in brushed.enumerate_pixels() {
        if p != plain.get_pixel(x, y) {
            changed += 1;
            outside += usize::from(!reached(x, y));
        }
    }
    let mask_share = mask.pixels().filter(|p| p.0 != [0; 3]).count() as f64 / (w * h) as f64;
    eprintln!(
        "brush: {changed} pixels changed ({:.1} % of the frame), {outside} of them where no ray \
         meets the brushed region; the region reaches {:.1} % of the frame",
        100.0 * changed as f64 / (w * h) as f64,
        100.0 * mask_share
    );
    assert!(changed > 20, "the brush highlighted nothing");
    assert!(
        outside * 100 <= changed,
        "{outside} of {changed} changed pixels lie where the brushed voxels are not"
    );
    assert!(
        mask_share < 0.9,
        "the brush covers the whole view: a weak test"
    );
    assert_eq!(psnr(&plain, &cleared), f64::INFINITY, "clearing the brush");
}

/// The default start (`--mode auto`) opens on the preview, builds the hierarchy in the
/// background and shows the coarsest level in 2D-position mode with its embedding, the 3D
/// view beside the panels.
#[test]
fn the_first_run_shows_a_level_with_its_embedding_beside_the_volume() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let shot = dir.path().join("first.png");
    let clock = std::time::Instant::now();
    let Some(out) = run_viewer(&[
        "view",
        "phantom",
        "--dims",
        "24,24,24",
        "--levels",
        "2",
        "--cache",
        cache.to_str().unwrap(),
        "--size",
        "1000x600",
        "--frames",
        "8",
        "--screenshot",
        shot.to_str().unwrap(),
    ]) else {
        return;
    };
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(
        log.contains("showing level 2 in 2D-position mode"),
        "the viewer did not show the coarsest level by itself: {log}"
    );
    let view = log
        .lines()
        .rfind(|l| l.contains("3D view: x "))
        .unwrap_or_else(|| panic!("no 3D view laid out: {log}"));
    let x = numbers_after(view, "3D view: x ");
    let (x0, x1) = (x[0] as u32, x[1] as u32);
    let img = screenshot_pixels(&shot);
    let (w, h) = img.dimensions();
    let share = |xa: u32, xb: u32| {
        let mut colours: Vec<[u8; 3]> = (xa..xb)
            .flat_map(|x| (0..h).map(move |y| (x, y)))
            .map(|(x, y)| img.get_pixel(x, y).0)
            .collect();
        let n = colours.len();
        let drawn = colours
            .iter()
            .filter(|c| far_from_background(&image::Rgb(**c)))
            .count();
        colours.sort_unstable();
        colours.dedup();
        (drawn as f64 / n as f64, colours.len())
    };
    let (volume, _) = share(x0, x1);
    let (_, tf_colours) = share(x1, w);
    eprintln!(
        "first run: level 2 shown after {:.1} s (hierarchy, embedding and maps of the 24³ \
         phantom included); 3D view x {x0}..{x1} of {w}; volume covers {:.1} % of it; the TF \
         panel shows {tf_colours} colours",
        clock.elapsed().as_secs_f64(),
        100.0 * volume
    );
    assert!(x0 > 150 && x1 < w - 200 && x1 - x0 > 300, "{view}");
    assert!(volume > 0.05, "the volume is not drawn in the 3D view");
    assert!(tf_colours > 20, "no embedding in the TF panel");
}

/// A session saved after moving the camera, painting, drilling down, painting inside the
/// drill-down and clipping, then opened with `--session`, gives the identical screenshot.
#[test]
fn a_saved_session_reopens_to_the_identical_picture() {
    let dir = common::tempdir();
    let cache = dir.path().join("cache");
    let session = dir.path().join("session.json");
    let shot = |n: &str| dir.path().join(format!("{n}.png"));
    let common_args = [
        "view",
        "phantom",
        "--dims",
        "24,24,24",
        "--levels",
        "2",
        "--cache",
        cache.to_str().unwrap(),
        "--mode",
        "channel",
        "--size",
        "160x120",
        "--overlay",
        "false",
    ];
    let script = format!(
        "mode position; level 2; camera 70,20; widget ellipse; drill; widget rectangle 0.5,0.5; \
         clip 2:22,,3:; save-session {}; wait 3; screenshot {}; exit",
        session.display(),
        shot("saved").display()
    );
    let Some(_) = run_viewer(&[&common_args[..], &["--script", &script]].concat()) else {
        return;
    };
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&session).unwrap()).unwrap();
    eprintln!(
        "session: mode {}, level {}, {} drill-down(s), {} widget(s), clip {}",
        saved["mode"],
        saved["level"],
        saved["drill"].as_array().unwrap().len(),
        saved["tf"]["widgets"].as_array().unwrap().len(),
        saved["clip"]
    );
    assert_eq!(saved["drill"].as_array().unwrap().len(), 1);
    assert_eq!(saved["tf"]["widgets"].as_array().unwrap().len(), 1);
    let script = format!("wait 3; screenshot {}; exit", shot("reopened").display());
    let Some(out) = run_viewer(
        &[
            &common_args[..],
            &["--session", session.to_str().unwrap(), "--script", &script],
        ]
        .concat(),
    ) else {
        return;
    };
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(log.contains("session: restored"), "{log}");
    assert!(!log.contains("other data"), "{log}");
    let (a, b) = (
        screenshot_pixels(&shot("saved")),
        screenshot_pixels(&shot("reopened")),
    );
    let p = psnr(&a, &b);
    eprintln!("session: saved vs reopened screenshot PSNR {p} dB");
    assert_eq!(
        p,
        f64::INFINITY,
        "the reopened session shows another picture"
    );
    // A plain start differs: the session, not the defaults, made the picture.
    assert!(
        magenta_share(&a) > 0.001,
        "the painted widget is not visible"
    );
}
