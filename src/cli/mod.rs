//! The `hsne-volume` command line: each subcommand is a thin call into the core.

pub mod bench;
pub mod compare;
mod data;
pub mod gpu_bench;
mod info;
mod phantom;
pub mod preprocess;
mod progress;
mod render;

use crate::pipeline::options::parse_floats;

/// The version and the fingerprint of the sources the binary was built from (see `build.rs`).
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (sources ",
    env!("HSNE_VOLUME_SOURCE_HASH"),
    ")"
);
use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;

pub use data::{ClipArg, DataArgs};

/// Explore large multivariate volumes through HSNE landmark embeddings and 2D transfer
/// functions.
///
/// With no subcommand, opens the viewer on the built-in phantom. DATA is one or more NIfTI
/// files (.nii, .nii.gz; several files are the channels of one volume and must share a grid),
/// a raw file with a JSON sidecar (.json or .raw), or the word `phantom`.
#[derive(Debug, Parser)]
#[command(name = "hsne-volume", version = VERSION, about, long_about = None)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    view: ViewArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print dims, voxel count, channels, spacing, channel names, per-channel ranges and the
    /// labels present (voxel counts, names).
    Info(info::InfoArgs),
    /// Write the built-in phantom (attributes as 4D NIfTI, labels as 3D NIfTI) into a folder.
    Phantom(phantom::PhantomArgs),
    /// Export attributes, labels, and a level's embedding, landmarks and weights as .npy.
    Export(ExportArgs),
    /// Build the HSNE hierarchy (kNN graph, landmark levels, influence) and cache it.
    Preprocess(preprocess::PreprocessArgs),
    /// Render one frame with the CPU reference renderer (full-data or 2D-position mode).
    Render(render::RenderArgs),
    /// Render the same view for several levels × modes (CPU, headless) into a labelled grid.
    Compare(compare::CompareArgs),
    /// Measure everything the thesis measured (and the speed–accuracy trade) on the phantom,
    /// and write a Markdown report, CSV tables and PNG charts.
    Bench(bench::BenchArgs),
    /// Time the GPU renderer offscreen (no window, no display server) on whatever adapter
    /// exists, in both modes at given levels, sizes and cameras, each frame put beside the CPU
    /// renderer's (PSNR); prints JSON: adapter, ms per frame, PSNR.
    GpuBench(gpu_bench::GpuBenchArgs),
    /// Open the viewer (the default when no subcommand is given).
    View(ViewArgs),
}

/// Arguments of `export`.
#[derive(Debug, clap::Args)]
struct ExportArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Write the attributes, N×D float32 (voxel i = x + X·(y + Y·z)), after normalisation.
    #[arg(long, value_name = "OUT.npy")]
    npy: Option<PathBuf>,
    /// Write the ground-truth labels, N int32 (needs labelled data, e.g. the phantom).
    #[arg(long, value_name = "OUT.npy")]
    labels: Option<PathBuf>,
    /// The level whose embedding, landmarks, weights or segmentation are exported (0 = flat
    /// t-SNE of all voxels). Built and cached like `preprocess` when missing.
    #[arg(long, visible_alias = "tf-level", default_value_t = 1)]
    level: usize,
    /// Write a segmentation by the transfer function --tf painted on --level's embedding: per
    /// voxel the 1-based index of the widget (bottom first) whose colour the renderer gives it,
    /// 0 for none and outside a mask, as a 3D NIfTI on the data's grid and affine. Beside it,
    /// OUT.csv lists every segment: voxels, volume in the spacing's unit³, and each channel's
    /// mean and standard deviation in the data's own units (before normalisation).
    #[arg(long, value_name = "OUT.nii.gz", requires = "tf")]
    segmentation: Option<PathBuf>,
    /// The transfer-function preset (JSON, as the viewer saves it) of --segmentation.
    #[arg(long, value_name = "PRESET.json", requires = "segmentation")]
    tf: Option<PathBuf>,
    /// The renderer whose rule --segmentation follows: `full` (a voxel takes its nearest
    /// landmark in attribute space) or `position` (its max-influence landmark).
    #[arg(long, value_enum, default_value_t = SegmentModeArg::Full)]
    mode: SegmentModeArg,
    /// Write the level's 2D embedding, L×2 float32, in landmark order.
    #[arg(long, value_name = "OUT.npy")]
    embedding: Option<PathBuf>,
    /// Write each landmark's original voxel index, L int64.
    #[arg(long, value_name = "OUT.npy")]
    landmarks: Option<PathBuf>,
    /// Write each landmark's weight (voxels it stands for), L float32.
    #[arg(long, value_name = "OUT.npy")]
    weights: Option<PathBuf>,
    /// Write the level's t-SNE input into this folder: P as CSR (p_indptr.npy int64,
    /// p_indices.npy int32, p_data.npy float32) and the PCA initialisation (init.npy, L×2),
    /// so that other t-SNE tools can be run on exactly the same problem.
    #[arg(long, value_name = "DIR")]
    affinities: Option<PathBuf>,
    #[command(flatten)]
    hierarchy: preprocess::HierarchyArgs,
    #[command(flatten)]
    tsne: preprocess::EmbeddingArgs,
}

/// `export --mode` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SegmentModeArg {
    /// Full-data mode: a voxel takes its nearest landmark in attribute space.
    Full,
    /// 2D-position mode: a voxel takes its max-influence landmark.
    Position,
}

/// Arguments of `view`.
#[derive(Debug, clap::Args)]
pub struct ViewArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Save a screenshot of the window to this PNG after --frames frames, then exit.
    #[arg(long, value_name = "PNG")]
    screenshot: Option<PathBuf>,
    /// Frame at which --screenshot is taken, counted from when the first level is shown (the
    /// scene needs a few frames to appear).
    #[arg(long, default_value_t = 10)]
    frames: u32,
    /// Steps to run, separated by `;`: `level L`, `mode full|position|channel`, `widget
    /// rectangle|ellipse|lasso [FX,FY [R,G,B [SIZE]]]`, `brush rectangle|ellipse|lasso
    /// [FX,FY]|off`, `pick PX,PY`, `camera YAW,PITCH`, `save-session FILE.json`, `drill`,
    /// `back`, `clip X0:X1,Y0:Y1,Z0:Z1|off`, `segment OUT.nii.gz`, `compare LEVELS MODES
    /// OUT.png`, `screenshot OUT.png`, `wait N`, `exit` (each waits for the previous one's
    /// maps, drill-downs and comparisons).
    #[arg(long)]
    script: Option<String>,
    /// Draw the egui overlay (TF editor, pickers, statistics).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    overlay: bool,
    /// Window size in pixels, WIDTHxHEIGHT.
    #[arg(long, default_value = "1280x720", value_parser = data::parse_size)]
    size: (u32, u32),
    /// Channel of the preview (switch with [ and ] in the viewer).
    #[arg(long, default_value_t = 0)]
    channel: usize,
    /// Renderer shown first: `auto` (the channel preview at once, while the hierarchy loads or
    /// builds in the background, then the coarsest level in 2D-position mode, the quickest to
    /// show), `channel` (maximum intensity of --channel; a level is built when asked for),
    /// `full` (full-data mode, cell search) or `position` (2D-position mode); the last two
    /// load or build the hierarchy first. Levels open with the labels TF on labelled data and
    /// the embedding's colours otherwise.
    #[arg(long, value_enum, default_value_t = ViewModeArg::Auto)]
    mode: ViewModeArg,
    /// Landmark level of full and position mode (1 = finest).
    #[arg(long, default_value_t = 1)]
    level: usize,
    /// A fixed camera instead of the interactive one: the camera of `hsne-volume render
    /// --orbit AZIMUTH,ELEVATION --fov F` (degrees), for comparing the two renderers.
    #[arg(long, value_name = "AZ,EL", value_parser = parse_floats::<2>)]
    camera_orbit: Option<[f32; 2]>,
    /// Vertical field of view in degrees.
    #[arg(long, default_value_t = 35.0)]
    fov: f32,
    /// Background colour R,G,B in 0..1.
    #[arg(long, value_parser = parse_floats::<3>, default_value = "0.06,0.06,0.08")]
    background: [f32; 3],
    /// Step between samples, in voxels.
    #[arg(long, default_value_t = crate::render::cpu::DEFAULT_STEP)]
    step: f32,
    /// Accumulated opacity at which a ray stops; 1 never stops a ray early.
    #[arg(long, default_value_t = crate::render::cpu::DEFAULT_EARLY_TERMINATION)]
    early_termination: f32,
    #[command(flatten)]
    clip: ClipArg,
    /// Progressive refinement: while the camera moves (and while a level builds behind the
    /// channel preview) the GPU marches at this many times the step, with opacity corrected
    /// for it, and draws the full-step frame once the camera is still for a quarter second;
    /// 1 always draws the full step. Screenshots always wait for the full frame.
    #[arg(long, value_name = "FACTOR", default_value_t = 4.0)]
    coarse_step: f32,
    /// Restore a session saved by the viewer (`save session` in the view panel, or the script
    /// step `save-session FILE`): level, mode, camera, widgets and their home level, the
    /// drill-down stack, the clip box, step and search settings. It overrides --mode, --level,
    /// --step, --early-termination and --clip; other data than it was saved on is warned of.
    #[arg(long, value_name = "FILE.json")]
    session: Option<PathBuf>,
    #[command(flatten)]
    hierarchy: preprocess::HierarchyArgs,
    #[command(flatten)]
    tsne: preprocess::EmbeddingArgs,
}

/// `view --mode` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ViewModeArg {
    /// The channel preview until the coarsest level is built, then that level in 2D-position
    /// mode.
    Auto,
    /// Maximum intensity of one channel.
    Channel,
    /// Full-data mode.
    Full,
    /// 2D-position mode.
    Position,
}

/// Parses the command line and runs it.
pub fn run() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Info(args)) => info::run(&args),
        Some(Command::Phantom(args)) => phantom::run(&args),
        Some(Command::Export(args)) => export(&args),
        Some(Command::Preprocess(args)) => preprocess::run(&args),
        Some(Command::Render(args)) => render::run(&args),
        Some(Command::Compare(args)) => compare::run(&args),
        Some(Command::Bench(args)) => bench::run(&args),
        Some(Command::GpuBench(args)) => gpu_bench::run(&args),
        Some(Command::View(args)) => view(args),
        None => view(cli.view),
    }
}

fn export(args: &ExportArgs) -> Result<()> {
    use anyhow::Context;
    let wants_level = args.embedding.is_some()
        || args.landmarks.is_some()
        || args.weights.is_some()
        || args.segmentation.is_some();
    if args.npy.is_none() && args.labels.is_none() && !wants_level {
        anyhow::bail!(
            "nothing to export: give --npy, --labels, --embedding, --landmarks or --weights \
             (each OUT.npy), or --segmentation OUT.nii.gz --tf PRESET.json"
        );
    }
    // A bad preset is refused before the hierarchy is loaded or built.
    let preset = match &args.tf {
        Some(path) => Some(
            crate::tf::preset::Preset::load(path)
                .with_context(|| format!("--tf {}", path.display()))?,
        ),
        None => None,
    };
    let tf = preset
        .as_ref()
        .map(crate::tf::preset::Preset::transfer_function);
    anyhow::ensure!(
        tf.as_ref().is_none_or(|t| !t.widgets.is_empty()),
        "--tf: the preset has no widgets, so there is nothing to segment"
    );
    anyhow::ensure!(
        args.segmentation.is_none() || args.level >= 1,
        "--segmentation needs a landmark level (--tf-level 1 or above); level 0 has no level maps"
    );
    let volume = args.data.load_normalised()?;
    if let (Some(p), Some(path)) = (&preset, &args.tf) {
        let here = crate::pipeline::session::dataset_checksum(&volume);
        if let Some(w) = p.origin_warning(args.level, &here) {
            eprintln!("warning: --tf {}: {w}", path.display());
        }
    }
    let labels = match &args.labels {
        Some(_) => Some(volume.labels().context(
            "--labels needs labelled data (the phantom, or --label-file FILE); this data has none",
        )?),
        None => None,
    };
    if let Some(path) = &args.npy {
        crate::volume::npy::write_attributes(&volume, path)
            .with_context(|| format!("exporting attributes to {}", path.display()))?;
        eprintln!(
            "wrote {} ({} {} × {} channels, float32)",
            path.display(),
            volume.voxel_count(),
            if volume.foreground().is_some() {
                "foreground voxels in voxel order"
            } else {
                "voxels"
            },
            volume.channel_count()
        );
    }
    if let (Some(path), Some(labels)) = (&args.labels, labels) {
        let as_i32: Vec<i32> = labels.iter().map(|&l| l as i32).collect();
        crate::volume::npy::write(path, &[as_i32.len()], &as_i32)
            .with_context(|| format!("exporting labels to {}", path.display()))?;
        eprintln!("wrote {} ({} labels, int32)", path.display(), as_i32.len());
    }
    if wants_level {
        export_level(args, &volume, tf.as_ref())?;
    }
    Ok(())
}

fn export_level(
    args: &ExportArgs,
    volume: &crate::volume::Volume,
    tf: Option<&crate::tf::TransferFunction>,
) -> Result<()> {
    use anyhow::Context;
    let loaded = args.hierarchy.load_or_build(volume, args.data.seed)?;
    let h = &loaded.hierarchy;
    let view = crate::dr::embedding::LevelView::new(h, args.level).with_context(|| {
        format!(
            "--level {} does not exist: the hierarchy has levels 0 (flat t-SNE) to {}",
            args.level,
            h.levels.len()
        )
    })?;
    let write = |path: &PathBuf, what: &str, result: Result<(), crate::volume::VolumeError>| {
        result.with_context(|| format!("exporting {what} to {}", path.display()))?;
        eprintln!("wrote {} (level {} {what})", path.display(), args.level);
        anyhow::Ok(())
    };
    let seed = args.hierarchy.hsne_seed.unwrap_or(args.data.seed);
    let embed = || preprocess::load_or_embed(volume, &loaded, args.level, &args.tsne.params(seed));
    if let (Some(path), Some(tf)) = (&args.segmentation, tf) {
        // The position rule needs only the chain; the full-data rule the full maps.
        let build = match args.mode {
            SegmentModeArg::Full => crate::pipeline::load_or_build_maps,
            SegmentModeArg::Position => crate::pipeline::maps::load_or_build_position_maps,
        };
        let maps = build(volume, &loaded, args.level, &progress::Bars::default())?;
        let e = embed()?;
        let raw = args.data.load_raw()?;
        use crate::pipeline::segment;
        let input = segment::SegmentInput {
            volume,
            raw: Some(&raw),
            maps: &maps,
            embedding: &e.embedding.positions,
            tf,
            mode: match args.mode {
                SegmentModeArg::Full => segment::SegmentMode::Full,
                SegmentModeArg::Position => segment::SegmentMode::Position,
            },
        };
        let stats = segment::write(&input, path)
            .with_context(|| format!("writing the segmentation {}", path.display()))?;
        let covered: usize = stats.iter().skip(1).map(|s| s.voxels).sum();
        eprintln!(
            "wrote {} and {} (level {}, {} widgets covering {covered} of {} voxels)",
            path.display(),
            segment::table_path(path).display(),
            args.level,
            tf.widgets.len(),
            volume.voxel_count()
        );
    }
    if let Some(path) = &args.embedding {
        let e = embed()?;
        let flat: Vec<f32> = e.embedding.positions.iter().flatten().copied().collect();
        let n = view.len();
        write(
            path,
            "embedding, L×2 float32",
            crate::volume::npy::write(path, &[n, 2], &flat),
        )?;
    }
    if let Some(path) = &args.landmarks {
        let ids: Vec<i64> = (0..view.len())
            // Grid voxels, also in a masked volume (whose hierarchy indexes its rows).
            .map(|i| volume.voxel_of_row(view.original_voxel(i) as usize) as i64)
            .collect();
        write(
            path,
            "landmark voxels, int64",
            crate::volume::npy::write(path, &[ids.len()], &ids),
        )?;
    }
    if let Some(dir) = &args.affinities {
        use crate::volume::npy::write;
        let p = crate::dr::embedding::level_affinities(h, volume.attributes_slice(), args.level)?;
        let init = crate::dr::embedding::level_initialisation(
            h,
            volume.attributes_slice(),
            args.level,
            args.tsne.params(seed).seed,
        )?;
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let ptr: Vec<i64> = p.row_ptr.iter().map(|&x| x as i64).collect();
        let cols: Vec<i32> = p.cols.iter().map(|&c| c as i32).collect();
        let init: Vec<f32> = init.iter().flatten().copied().collect();
        for (name, result) in [
            (
                "p_indptr.npy",
                write(&dir.join("p_indptr.npy"), &[ptr.len()], &ptr),
            ),
            (
                "p_indices.npy",
                write(&dir.join("p_indices.npy"), &[cols.len()], &cols),
            ),
            (
                "p_data.npy",
                write(&dir.join("p_data.npy"), &[p.vals.len()], &p.vals),
            ),
            (
                "init.npy",
                write(&dir.join("init.npy"), &[view.len(), 2], &init),
            ),
        ] {
            result.with_context(|| format!("writing {}", dir.join(name).display()))?;
        }
        eprintln!(
            "wrote P ({} × {}, {} entries) and the initialisation to {}",
            p.nrows(),
            p.ncols,
            p.nnz(),
            dir.display()
        );
    }
    if let Some(path) = &args.weights {
        let w = view.weights();
        write(
            path,
            "landmark weights, float32",
            crate::volume::npy::write(path, &[w.len()], &w),
        )?;
    }
    Ok(())
}

/// Refuses a GPU march's `--step`, `--fov` and `--early-termination` that would break the
/// renderer (`view` and `gpu-bench`).
fn check_march_options(step: f32, fov: f32, early_termination: f32) -> Result<()> {
    use crate::render::cpu::MIN_STEP;
    anyhow::ensure!(
        step.is_finite() && step >= MIN_STEP,
        "--step must be finite and at least {MIN_STEP} voxels, got {step}"
    );
    anyhow::ensure!(
        fov > 0.0 && fov < 180.0,
        "--fov must lie in (0, 180) degrees"
    );
    anyhow::ensure!(
        early_termination > 0.0 && early_termination <= 1.0,
        "--early-termination must lie in (0, 1] (1 never stops a ray early), got {early_termination}"
    );
    Ok(())
}

/// Refuses `view` options that would otherwise be changed silently or break the renderer.
fn check_view_options(args: &ViewArgs) -> Result<()> {
    check_march_options(args.step, args.fov, args.early_termination)?;
    anyhow::ensure!(
        args.background.iter().all(|c| (0.0..=1.0).contains(c)),
        "--background takes R,G,B each in 0..1, got {:?}",
        args.background
    );
    anyhow::ensure!(
        args.coarse_step.is_finite() && (1.0..=64.0).contains(&args.coarse_step),
        "--coarse-step must lie in [1, 64] (1: always the full step), got {}",
        args.coarse_step
    );
    anyhow::ensure!(
        args.frames >= 1,
        "--frames must be at least 1 (the frame of --screenshot)"
    );
    Ok(())
}

#[cfg(feature = "viewer")]
fn view(args: ViewArgs) -> Result<()> {
    check_view_options(&args)?;
    use crate::app::level::{RenderMode, RendererMode};
    use crate::pipeline::level::{HierarchyLevels, LazyHierarchyLevels, LevelSource};
    use std::sync::Arc;
    let volume = Arc::new(args.data.load_for_hierarchy(args.hierarchy.knn)?);
    anyhow::ensure!(
        args.channel < volume.channel_count(),
        "--channel {} is out of range: the volume has {} channels",
        args.channel,
        volume.channel_count()
    );
    crate::render::cpu::check_step(args.step, volume.dims())
        .map_err(|e| anyhow::anyhow!("--step: {e}"))?;
    let session = args
        .session
        .as_deref()
        .map(crate::pipeline::session::Session::load)
        .transpose()?;
    let script = match &args.script {
        Some(s) => crate::app::script::parse(s).map_err(|e| anyhow::anyhow!("--script: {e}"))?,
        None => Vec::new(),
    };
    let mode = match args.mode {
        ViewModeArg::Auto | ViewModeArg::Channel => RenderMode::Channel,
        ViewModeArg::Full => RenderMode::Full,
        ViewModeArg::Position => RenderMode::Position,
    };
    let seed = args.hierarchy.hsne_seed.unwrap_or(args.data.seed);
    let levels: Option<Arc<dyn LevelSource>> = if mode == RenderMode::Channel {
        // The preview needs no hierarchy: it is loaded (or built) when a level is first shown.
        let (v, params, store) = (
            volume.clone(),
            args.hierarchy.params(args.data.seed),
            args.hierarchy.store(),
        );
        Some(Arc::new(LazyHierarchyLevels::new(
            volume.clone(),
            Box::new(move |progress| crate::pipeline::load_or_build(&v, &params, &store, progress)),
            args.tsne.params(seed),
            crate::tf::raster::DEFAULT_RESOLUTION,
            args.hierarchy.levels,
        )))
    } else {
        // The hierarchy and embeddings come from the same cache as `render`'s, so both see
        // the same level.
        let loaded = args.hierarchy.load_or_build(&volume, args.data.seed)?;
        anyhow::ensure!(
            (1..=loaded.hierarchy.levels.len()).contains(&args.level),
            "--level {} does not exist in the viewer: the hierarchy has landmark levels 1 to {}",
            args.level,
            loaded.hierarchy.levels.len()
        );
        Some(Arc::new(HierarchyLevels::new(
            volume.clone(),
            loaded,
            args.tsne.params(seed),
            crate::tf::raster::DEFAULT_RESOLUTION,
        )))
    };
    let clip = args.clip.clip_box(volume.dims())?;
    crate::app::run(
        volume,
        crate::app::ViewerOptions {
            screenshot: args.screenshot,
            screenshot_frame: args.frames,
            window_size: args.size,
            channel: args.channel,
            renderer: RendererMode {
                mode,
                level: args.level,
            },
            levels,
            march: crate::app::material::MarchSettings {
                step: args.step,
                early_termination: args.early_termination,
                background: args.background,
                clip,
            },
            camera: crate::app::camera::CameraSetup {
                orbit: args.camera_orbit.map(|o| (o[0], o[1])),
                fov_degrees: args.fov,
            },
            script,
            overlay: args.overlay,
            auto_start: args.mode == ViewModeArg::Auto && session.is_none(),
            session,
            coarse_factor: args.coarse_step,
        },
    )
}

#[cfg(not(feature = "viewer"))]
fn view(args: ViewArgs) -> Result<()> {
    check_view_options(&args)?;
    anyhow::bail!("this build has no viewer: rebuild with the default `viewer` feature")
}
