//! `hsne-volume gpu-bench`: the GPU renderer timed offscreen (no window, no display server)
//! on whatever adapter exists, each frame put beside the CPU renderer's at the same camera,
//! printed as JSON.

use super::preprocess::{EmbeddingArgs, HierarchyArgs};
use super::render::{parse_pair, ModeArg};
use super::DataArgs;
use anyhow::Result;
use std::path::PathBuf;

/// Arguments of `gpu-bench`.
#[derive(Debug, clap::Args)]
pub struct GpuBenchArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Landmark levels to draw, comma-separated (default: every level of the hierarchy).
    #[arg(long = "level", value_name = "L,L,...", value_delimiter = ',')]
    levels_drawn: Vec<usize>,
    /// Renderers, comma-separated: full (full-data mode, the viewer's cell search) and
    /// position (2D-position mode).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "full,position"
    )]
    mode: Vec<ModeArg>,
    /// Full-data mode's search on the GPU: `cell` (the viewer's default: corner candidates,
    /// then a best-first search on the landmark graph; compared with its CPU twin) or
    /// `cell-exact` (every cell's cell-exact candidate set, built before the first frame,
    /// scanned per sample, and cells whose sets show nothing under the colours skipped;
    /// compared with the CPU's exact backend).
    #[arg(long, value_enum, default_value = "cell")]
    nn: GpuSearchArg,
    /// With `--nn cell-exact`: search every sample instead of skipping the cells whose sets
    /// show nothing under the colours (the same pixels, for timing the skipping).
    #[arg(long)]
    no_skipping: bool,
    /// Image sizes WIDTHxHEIGHT, comma-separated.
    #[arg(long, value_delimiter = ',', value_parser = super::data::parse_size, default_value = "256x256")]
    size: Vec<(u32, u32)>,
    /// Cameras: the CPU renderer's orbit AZIMUTH,ELEVATION in degrees, separated by `;`.
    #[arg(long, value_delimiter = ';', value_parser = parse_pair, allow_hyphen_values = true, default_value = "35,25;250,60;125,-20")]
    orbit: Vec<(f32, f32)>,
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 35.0)]
    fov: f32,
    /// Step between samples, in voxels.
    #[arg(long, default_value_t = crate::render::cpu::DEFAULT_STEP)]
    step: f32,
    /// Accumulated opacity at which a ray stops; 1 never stops a ray early.
    #[arg(long, default_value_t = crate::render::cpu::DEFAULT_EARLY_TERMINATION)]
    early_termination: f32,
    /// Frames timed per view (the median is reported).
    #[arg(long, default_value_t = 10)]
    frames: u32,
    /// Frames drawn and not timed before each view's timed frames.
    #[arg(long, default_value_t = 3)]
    warm_up: u32,
    /// Write the JSON report here instead of standard output.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Also save each view's GPU and CPU frames as PNGs into this folder.
    #[arg(long, value_name = "DIR")]
    save_images: Option<PathBuf>,
    /// Exit with an error when a frame's PSNR against the CPU renderer is below this many dB
    /// (the report is written first).
    #[arg(long, value_name = "DB")]
    min_psnr: Option<f64>,
    #[command(flatten)]
    hierarchy: HierarchyArgs,
    #[command(flatten)]
    tsne: EmbeddingArgs,
}

/// Full-data mode's search on the GPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GpuSearchArg {
    /// The cell search.
    Cell,
    /// The cell-exact candidate sets.
    CellExact,
}

impl GpuSearchArg {
    fn label(self) -> &'static str {
        match self {
            GpuSearchArg::Cell => "cell",
            GpuSearchArg::CellExact => "cell-exact",
        }
    }
}

/// Refuses settings that would fail later or measure nothing.
fn check(args: &GpuBenchArgs) -> Result<()> {
    super::check_march_options(args.step, args.fov, args.early_termination)?;
    anyhow::ensure!(args.frames >= 1, "--frames must be at least 1");
    anyhow::ensure!(
        !args.no_skipping || args.nn == GpuSearchArg::CellExact,
        "--no-skipping applies to --nn cell-exact only (the cell search skips nothing)"
    );
    anyhow::ensure!(!args.orbit.is_empty(), "--orbit needs at least one camera");
    anyhow::ensure!(
        args.size.iter().all(|&(w, h)| w <= 8192 && h <= 8192),
        "--size is limited to 8192x8192"
    );
    Ok(())
}

/// Runs `gpu-bench`.
#[cfg(feature = "viewer")]
pub fn run(args: &GpuBenchArgs) -> Result<()> {
    use crate::app::gpu_bench::{self, GpuBenchPlan};
    use crate::app::level::RenderMode;
    use crate::app::material::{FullSearch, MarchSettings};
    use crate::pipeline::level::HierarchyLevels;
    use anyhow::Context;
    use std::sync::Arc;
    use std::time::Duration;
    check(args)?;
    let volume = Arc::new(args.data.load_for_hierarchy(args.hierarchy.knn)?);
    crate::render::cpu::check_step(args.step, volume.dims())
        .map_err(|e| anyhow::anyhow!("--step: {e}"))?;
    let loaded = args.hierarchy.load_or_build(&volume, args.data.seed)?;
    let count = loaded.hierarchy.levels.len();
    let levels: Vec<usize> = if args.levels_drawn.is_empty() {
        (1..=count).collect()
    } else {
        args.levels_drawn.clone()
    };
    if let Some(&bad) = levels.iter().find(|&&l| l == 0 || l > count) {
        anyhow::bail!(
            "--level {bad} does not exist: the hierarchy has landmark levels 1 to {count}"
        );
    }
    let seed = args.hierarchy.hsne_seed.unwrap_or(args.data.seed);
    let source = Arc::new(HierarchyLevels::new(
        volume.clone(),
        loaded,
        args.tsne.params(seed),
        crate::tf::raster::DEFAULT_RESOLUTION,
    ));
    let background = [0.06, 0.06, 0.08];
    let plan = GpuBenchPlan {
        levels,
        modes: args
            .mode
            .iter()
            .map(|m| match m {
                ModeArg::Full => RenderMode::Full,
                ModeArg::Position => RenderMode::Position,
            })
            .collect(),
        sizes: args.size.clone(),
        orbits: args.orbit.clone(),
        fov_degrees: args.fov,
        march: MarchSettings {
            step: args.step,
            early_termination: args.early_termination,
            background,
            clip: None,
        },
        search: match args.nn {
            GpuSearchArg::Cell => FullSearch::Cell,
            GpuSearchArg::CellExact => FullSearch::CellExact {
                skip_empty: !args.no_skipping,
            },
        },
        warm_up: args.warm_up,
        frames: args.frames,
        level_timeout: Duration::from_secs(3600),
    };
    let drawn = gpu_bench::run(volume.clone(), source, &plan)?;
    if let Some(dir) = &args.save_images {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let mut views = Vec::new();
    for f in &drawn.frames {
        let cpu = reference::cpu_frame(&volume, f, &plan)?;
        if let Some(dir) = &args.save_images {
            for (who, image) in [("gpu", &f.image), ("cpu", &cpu.image)] {
                let name = reference::file_name(who, f);
                crate::render::metrics::save_png(image, &dir.join(name))?;
            }
        }
        let mut view = reference::summary(f, &cpu)?;
        if f.mode == RenderMode::Full {
            view["search"] = args.nn.label().into();
            view["skipping"] = (args.nn == GpuSearchArg::CellExact && !args.no_skipping).into();
        }
        views.push(view);
    }
    let report = serde_json::json!({
        "adapter": drawn.adapter,
        "max_storage_binding_bytes": drawn.max_storage_binding,
        "volume": {
            "dims": volume.dims(),
            "channels": volume.channel_count(),
            "modelled_voxels": volume.voxel_count(),
        },
        "step": args.step.to_string().parse::<f64>().ok(),
        // Shortest decimal of the f32, not its f64 expansion.
        "early_termination": args.early_termination.to_string().parse::<f64>().ok(),
        "fov_degrees": args.fov,
        "warm_up_frames": args.warm_up,
        "timed_frames": args.frames,
        "full_search": args.nn.label(),
        "views": views,
    });
    let text = serde_json::to_string_pretty(&report)? + "\n";
    match &args.json {
        Some(path) => std::fs::write(path, &text)
            .with_context(|| format!("cannot write {}", path.display()))?,
        None => print!("{text}"),
    }
    reference::print_table(&views);
    if let Some(min) = args.min_psnr {
        let low: Vec<String> = views
            .iter()
            .filter(|v| v["psnr_vs_cpu_db"].as_f64().is_some_and(|p| p < min))
            .map(|v| {
                format!(
                    "level {} {} {} orbit {}: {:.1} dB",
                    v["level"], v["mode"], v["size"], v["orbit"], v["psnr_vs_cpu_db"]
                )
            })
            .collect();
        anyhow::ensure!(
            low.is_empty(),
            "{} of {} views are below --min-psnr {min}: {}",
            low.len(),
            views.len(),
            low.join("; ")
        );
    }
    Ok(())
}

/// Without the viewer there is no GPU renderer to measure.
#[cfg(not(feature = "viewer"))]
pub fn run(args: &GpuBenchArgs) -> Result<()> {
    check(args)?;
    anyhow::bail!("this build has no GPU renderer: rebuild with the default `viewer` feature")
}

/// The CPU renderer's twin of each GPU view and the comparison of the two.
#[cfg(feature = "viewer")]
mod reference {
    use crate::app::gpu_bench::{GpuBenchPlan, GpuFrame};
    use crate::app::level::RenderMode;
    use crate::app::material::FullSearch;
    use crate::mapping::CellParams;
    use crate::render::metrics::{differing_pixel_share, psnr};
    use crate::render::{render, Camera, Frame, Mode, RenderSettings};
    use crate::tf::RasterFilter;
    use crate::volume::Volume;
    use anyhow::Result;

    /// The CPU renderer's frame of `view`: the same level data, camera, step and colours; in
    /// full-data mode the GPU's search's CPU twin (the cell backend with the viewer's default
    /// settings; the exact backend for cell-exact, whose every answer is exact), in position
    /// mode nearest-texel lookup without skipping.
    pub fn cpu_frame(volume: &Volume, view: &GpuFrame, plan: &GpuBenchPlan) -> Result<Frame> {
        let world: [f32; 3] =
            std::array::from_fn(|i| volume.dims()[i] as f32 * volume.spacing()[i]);
        let camera = Camera::orbit(world, view.orbit.0, view.orbit.1, plan.fov_degrees, 0.9);
        let settings = RenderSettings {
            width: view.size.0,
            height: view.size.1,
            step: plan.march.step,
            early_termination: plan.march.early_termination,
            background: plan.march.background,
            record_samples: false,
            clip: None,
        };
        let level = &view.prepared;
        Ok(match view.mode {
            RenderMode::Full => {
                let cell;
                let exact;
                let backend: &dyn crate::mapping::NearestLandmark = match plan.search {
                    FullSearch::Cell => {
                        cell = level.maps.cell(CellParams::default())?;
                        &cell
                    }
                    FullSearch::CellExact { .. } => {
                        exact = level.maps.exact();
                        &exact
                    }
                };
                render(
                    volume,
                    &camera,
                    &Mode::Full {
                        backend,
                        colours: &level.landmark_colours,
                    },
                    &settings,
                )?
            }
            _ => render(
                volume,
                &camera,
                &Mode::Position {
                    positions: &level.voxel_positions,
                    raster: &level.raster,
                    filter: RasterFilter::Nearest,
                    skip: None,
                },
                &settings,
            )?,
        })
    }

    fn mode_name(mode: RenderMode) -> &'static str {
        match mode {
            RenderMode::Full => "full",
            RenderMode::Position => "position",
            RenderMode::Channel => "channel",
        }
    }

    /// `WHO-level1-full-256x256-az35-el25.png`.
    pub fn file_name(who: &str, view: &GpuFrame) -> String {
        format!(
            "{who}-level{}-{}-{}x{}-az{}-el{}.png",
            view.level,
            mode_name(view.mode),
            view.size.0,
            view.size.1,
            view.orbit.0,
            view.orbit.1
        )
    }

    /// One view's row of the report.
    pub fn summary(view: &GpuFrame, cpu: &Frame) -> Result<serde_json::Value> {
        let db = psnr(&view.image, &cpu.image)?;
        let frames = crate::report::Summary::of(&view.frame_ms)
            .ok_or_else(|| anyhow::anyhow!("no finite frame time for this view"))?;
        let gpu_ms = frames.median;
        let cpu_ms = cpu.stats.wall_seconds * 1e3;
        Ok(serde_json::json!({
            "level": view.level,
            "landmarks": view.prepared.maps.landmarks.len(),
            "mode": mode_name(view.mode),
            "size": format!("{}x{}", view.size.0, view.size.1),
            "orbit": [view.orbit.0, view.orbit.1],
            "ms_per_frame": {
                "median": frames.median,
                "min": frames.min,
                "max": frames.max,
                "frames": frames.runs,
            },
            // JSON has no infinity: identical images are `null` with `identical` true.
            "psnr_vs_cpu_db": db.is_finite().then_some(db),
            "identical": !db.is_finite(),
            "differing_pixels": differing_pixel_share(&view.image, &cpu.image, 0)?,
            "cpu_ms": cpu_ms,
            "cpu_threads": cpu.stats.threads,
            "cpu_over_gpu": cpu_ms / gpu_ms,
        }))
    }

    /// The report as a table on standard error.
    pub fn print_table(views: &[serde_json::Value]) {
        eprintln!("level  mode      size       orbit        GPU ms (median)  CPU ms  PSNR dB");
        for v in views {
            let db = v["psnr_vs_cpu_db"]
                .as_f64()
                .map_or("identical".to_string(), |d| format!("{d:.1}"));
            eprintln!(
                "{:<6} {:<9} {:<10} {:<12} {:>15.2} {:>7.1}  {db}",
                v["level"].to_string(),
                v["mode"].as_str().unwrap_or(""),
                v["size"].as_str().unwrap_or(""),
                format!("{},{}", v["orbit"][0], v["orbit"][1]),
                v["ms_per_frame"]["median"].as_f64().unwrap_or(f64::NAN),
                v["cpu_ms"].as_f64().unwrap_or(f64::NAN),
            );
        }
    }
}
