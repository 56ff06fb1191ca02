//! `hsne-volume bench`: every headline figure of the project from one command, on the built-in
//! phantom. It builds the hierarchy (timing each stage and its peak memory), embeds the levels,
//! times index construction and frames like the thesis (Fig 5.4: empty TF, no early ray
//! termination), measures the speed–accuracy trade with the labels TF, fits growth exponents
//! of preprocessing over several sizes, and writes a Markdown report, one CSV per table and
//! PNG charts into one folder.
//!
//! One module per section, in the order they run: [`hierarchy`], [`embeddings`],
//! [`rendering`] (with [`scene`], [`index`] and [`trade`]) and [`scaling`]; [`util`] holds the
//! timing and formatting helpers they share.

mod cell_exact;
mod embeddings;
mod hierarchy;
mod index;
mod rendering;
mod scaling;
mod scene;
mod trade;
mod util;

use super::preprocess::{EmbeddingArgs, HierarchyArgs};
use crate::dr::hierarchy::HierarchyParams;
use crate::dr::tsne::TsneParams;
use crate::report::{memory, Table};
use crate::volume::phantom::PhantomParams;
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::time::Instant;
use util::{machine, phantom, today};

/// `--size` presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BenchSize {
    /// 20³ voxels, one run, 48² images, scaling over 12³–20³: CI's smoke run (minutes).
    Tiny,
    /// 64³ voxels, five runs, 128² images, scaling over 32³–64³.
    Small,
    /// 194×175×175 voxels (the thesis's phantom size), five runs, 128² images, scaling over
    /// 32³–128³ and the thesis size. Hours on two cores.
    Thesis,
}

impl BenchSize {
    fn dims(self) -> [usize; 3] {
        match self {
            Self::Tiny => [20, 20, 20],
            Self::Small => [64, 64, 64],
            Self::Thesis => [194, 175, 175],
        }
    }

    fn scaling(self) -> Vec<usize> {
        match self {
            Self::Tiny => vec![12, 16],
            Self::Small => vec![32, 48],
            Self::Thesis => vec![32, 48, 64, 96, 128],
        }
    }

    fn runs(self) -> usize {
        match self {
            Self::Tiny => 1,
            _ => 5,
        }
    }

    fn image(self) -> (u32, u32) {
        match self {
            Self::Tiny => (48, 48),
            _ => (128, 128),
        }
    }
}

/// `--flat` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FlatArg {
    /// Measure the flat baseline up to 300,000 voxels.
    Auto,
    /// Always measure it (flat t-SNE of every voxel and an HNSW index over all of them).
    On,
    /// Its HNSW index and full-data frames only, without computing its t-SNE (which takes
    /// hours at millions of voxels); a flat embedding that an earlier run cached (e.g.
    /// `preprocess --flat`) gives it position-mode rows.
    Index,
    /// Its full-data frames only, searched by the cell backend over the hierarchy's kNN graph
    /// of the voxels from each sample's corner voxels: no HNSW index (hours over millions of
    /// voxels on few cores) and no t-SNE computed (a cached one gives position-mode rows, as
    /// with `index`). The trade's reference is brute force over every
    /// voxel per sample, so keep --trade-image small at millions of voxels (8x8 took 107 s
    /// at the thesis size on 2 cores).
    Graph,
    /// Never.
    Off,
}

/// Parts of the benchmark (`--sections`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Section {
    /// The hierarchy build: seconds and peak memory per stage (always run: the rest needs it).
    Hierarchy,
    /// t-SNE of every level (and the flat baseline) and the points per embedding.
    Embeddings,
    /// Index construction, empty-TF frame times and the speed–accuracy trade per scale.
    Rendering,
    /// Preprocessing against voxel count, with fitted growth exponents.
    Scaling,
}

/// Arguments of `bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Preset of grid, runs, image size and scaling sizes.
    #[arg(long, value_enum, default_value_t = BenchSize::Small)]
    size: BenchSize,
    /// Phantom grid X,Y,Z instead of the preset's.
    #[arg(long, value_parser = super::data::parse_dims)]
    dims: Option<[usize; 3]>,
    /// Phantom attributes per voxel.
    #[arg(long, default_value_t = PhantomParams::DEFAULT_CHANNELS)]
    channels: usize,
    /// Seed of the phantom and of every random walk.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Repetitions of each timed measurement (median, min and max are reported); default 5,
    /// tiny 1.
    #[arg(long)]
    runs: Option<usize>,
    /// A measurement whose first run takes longer than this is not repeated (the report
    /// gives each row's run count).
    #[arg(long, default_value_t = 60.0)]
    repeat_below_seconds: f64,
    /// Image size of every frame, WIDTHxHEIGHT (default 128x128, tiny 48x48).
    #[arg(long, value_parser = super::data::parse_size)]
    image: Option<(u32, u32)>,
    /// Image size of the labels-TF trade frames and their exact reference, WIDTHxHEIGHT
    /// (default: --image). The reference is brute force over every landmark per sample, so
    /// at the thesis size a smaller trade image keeps it affordable.
    #[arg(long, value_parser = super::data::parse_size)]
    trade_image: Option<(u32, u32)>,
    /// Step between samples, in voxels.
    #[arg(long, default_value_t = crate::render::cpu::DEFAULT_STEP)]
    step: f32,
    /// hnsw search beams to measure.
    #[arg(long, value_delimiter = ',', default_value = "8,32,128")]
    ef: Vec<usize>,
    /// Candidate-list lengths of the cell backend to measure (1..=64).
    #[arg(long, value_delimiter = ',', default_value = "8,24")]
    cell_beam: Vec<usize>,
    /// The cell-list backend (per-cell candidate lists, built once per level): 0 measures
    /// the list alone, 1..=64 the list followed by a best-first search with that many
    /// entries (`cell-list descent N`); `none` skips the backend and its build.
    #[arg(long, value_delimiter = ',', default_value = "0,1,4")]
    cell_list_beam: Vec<String>,
    /// Also measure the cell-exact backend (exact by construction) at every level rendered:
    /// empty-TF frames while it builds its per-cell sets and after, a labels-TF frame with
    /// empty-space skipping, its agreement with exact under the labels and the random TF,
    /// and its sets. A set costs about 10 ms of CPU at the thesis size's level 3 (and more
    /// on larger levels), and the empty-TF frame builds one per cell its rays cross, so keep
    /// --image small there (16x16 reaches about 50,000 cells). The tree backend (exact too,
    /// no per-cell table) then joins the cell backend's rows.
    #[arg(long)]
    cell_exact: bool,
    /// Scales to render, comma-separated (0 = the flat baseline, 1.. = levels; default all).
    /// The hierarchy is still built (or loaded) whole; only these scales are embedded.
    #[arg(long, value_delimiter = ',')]
    scales: Option<Vec<usize>>,
    /// Also time an empty-TF frame of this size, no early termination, with the fast
    /// backends (cell-list, cell at the first --cell-beam, position mode): the size of the
    /// thesis's timing (default 512x512 at --size thesis; none otherwise).
    #[arg(long, value_parser = super::data::parse_size)]
    headline_image: Option<(u32, u32)>,
    /// Cube edges of the scaling study, comma-separated (the benchmark's own grid is always
    /// the last point); `none` skips it.
    #[arg(long, value_delimiter = ',')]
    scaling: Option<Vec<String>>,
    /// The flat t-SNE baseline (an index and an embedding over every voxel).
    #[arg(long, value_enum, default_value_t = FlatArg::Auto)]
    flat: FlatArg,
    /// Exact-backend frames (brute force over a level's landmarks) are timed only for levels
    /// with at most this many landmarks; the accuracy reference is rendered for every level.
    #[arg(long, default_value_t = 200_000)]
    exact_up_to: usize,
    /// Parts to run, comma-separated; rendering needs embeddings for its position-mode rows.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "hierarchy,embeddings,rendering,scaling"
    )]
    sections: Vec<Section>,
    /// Output folder: report.md, one CSV per table, PNG charts.
    #[arg(long, default_value = "bench-report")]
    out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Load the benchmark's hierarchy from the cache when a valid one is there instead of
    /// building it fresh: the hierarchy table then says it was not timed by this run. For
    /// rerunning the other sections at the thesis size without its 40-minute build. Not with
    /// the scaling section, whose last point is this build.
    #[arg(long)]
    reuse_hierarchy: bool,
    #[command(flatten)]
    hierarchy: HierarchyArgs,
    #[command(flatten)]
    tsne: EmbeddingArgs,
}

/// The thesis's Fig 5.4 figures for its dataset 1 (AMD Ryzen 7 6800H, 8 cores, RTX 3070
/// Laptop GPU; mean of 20 runs), by scale (0 = flat t-SNE).
fn thesis_index_seconds(scale: usize) -> Option<f64> {
    [Some(349.0), Some(15.0), Some(4.4), Some(3.3)]
        .get(scale)
        .copied()
        .flatten()
}

fn thesis_frame_seconds(scale: usize) -> Option<f64> {
    [Some(63.25), None, None, Some(29.27)]
        .get(scale)
        .copied()
        .flatten()
}

const THESIS_HARDWARE: &str = "thesis, dataset 1: Ryzen 7 6800H 8 cores + RTX 3070 Laptop";

/// A chart the report shows: its file name in the output folder and its caption.
type Chart = (String, String);

/// The validated arguments that every section reads.
struct Plan<'a> {
    args: &'a BenchArgs,
    dims: [usize; 3],
    runs: usize,
    /// Width and height of every frame (--image).
    image: (u32, u32),
    /// Width and height of the labels-TF trade frames (--trade-image).
    trade_image: (u32, u32),
    /// The thesis-size empty-TF frame, when timed.
    headline: Option<(u32, u32)>,
    cell_list_beams: Vec<usize>,
    /// Cube edges of the scaling study; empty without it.
    scaling: Vec<usize>,
    embed: bool,
    rendering: bool,
    threads: usize,
    params: HierarchyParams,
    tsne: TsneParams,
    /// When the benchmark proper began (after the output folder was made).
    started: Instant,
}

impl<'a> Plan<'a> {
    /// Checks the arguments, sets the thread count and makes the output folder.
    fn new(args: &'a BenchArgs) -> Result<Self> {
        if let Some(t) = args.threads {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build_global()
                .context("setting the thread count")?;
        }
        if args.ef.is_empty() || args.ef.contains(&0) {
            bail!("--ef needs at least one value, each at least 1");
        }
        if args.cell_beam.is_empty()
            || args
                .cell_beam
                .iter()
                .any(|&b| b == 0 || b > crate::mapping::MAX_BEAM)
        {
            bail!(
                "--cell-beam values must lie in 1..={}",
                crate::mapping::MAX_BEAM
            );
        }
        let cell_list_beams = cell_list_beams(&args.cell_list_beam)?;
        let headline = args.headline_image.or(match args.size {
            BenchSize::Thesis => Some((512, 512)),
            _ => None,
        });
        let dims = args.dims.unwrap_or(args.size.dims());
        let runs = args.runs.unwrap_or(args.size.runs());
        if runs == 0 {
            bail!("--runs must be at least 1");
        }
        let image = args.image.unwrap_or(args.size.image());
        let trade_image = args.trade_image.unwrap_or(image);
        let scaling = scaling_edges(args)?;
        let scaling = if args.sections.contains(&Section::Scaling) {
            scaling
        } else {
            Vec::new()
        };
        if args.reuse_hierarchy && !scaling.is_empty() {
            bail!(
                "--reuse-hierarchy skips the timed build that the scaling section's last point \
                 is: add --scaling none or drop scaling from --sections"
            );
        }
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        let plan = Self {
            args,
            dims,
            runs,
            image,
            trade_image,
            headline,
            cell_list_beams,
            scaling,
            embed: args.sections.contains(&Section::Embeddings),
            rendering: args.sections.contains(&Section::Rendering),
            started: Instant::now(),
            threads: rayon::current_num_threads(),
            params: args.hierarchy.params(args.seed),
            tsne: args.tsne.params(args.seed),
        };
        // Before the build, against the levels asked for (the build may stop with fewer).
        let most_levels = plan.params.hsne.scales.saturating_sub(1);
        if let Some(bad) = args.scales.iter().flatten().find(|&&s| s > most_levels) {
            bail!(
                "--scales {bad}: the hierarchy is built with at most {most_levels} levels (0 = the \
                 flat baseline)"
            );
        }
        Ok(plan)
    }

    /// Whether the flat baseline is measured, given the built hierarchy; checks --scales
    /// against what this run renders.
    fn flat_baseline(&self, voxels: usize, levels: usize) -> Result<bool> {
        let args = self.args;
        let flat = match args.flat {
            FlatArg::On | FlatArg::Index | FlatArg::Graph => true,
            FlatArg::Off => false,
            FlatArg::Auto => voxels <= 300_000,
        };
        if let Some(bad) = args
            .scales
            .iter()
            .flatten()
            .find(|&&s| s > levels || s == 0 && !flat)
        {
            bail!(
                "--scales {bad}: this run renders {} (0 = the flat baseline, with --flat on, \
                 index or graph, or auto up to 300,000 voxels)",
                if flat {
                    format!("scales 0 to {levels}")
                } else {
                    format!("levels 1 to {levels}")
                }
            );
        }
        Ok(flat)
    }
}

/// `--cell-list-beam`: list lengths 0..=MAX_BEAM, or none for `none`.
fn cell_list_beams(values: &[String]) -> Result<Vec<usize>> {
    Ok(match values {
        [none] if none == "none" => Vec::new(),
        v => v
            .iter()
            .map(|b| match b.trim().parse::<usize>() {
                Ok(b) if b <= crate::mapping::MAX_BEAM => Ok(b),
                _ => bail!(
                    "--cell-list-beam takes list lengths 0..={} (or `none`), got {b:?}",
                    crate::mapping::MAX_BEAM
                ),
            })
            .collect::<Result<_>>()?,
    })
}

/// `--scaling`: cube edges, none for `none`, the preset's when not given.
fn scaling_edges(args: &BenchArgs) -> Result<Vec<usize>> {
    Ok(match &args.scaling {
        Some(v) if v.len() == 1 && v[0] == "none" => Vec::new(),
        Some(v) => v
            .iter()
            .map(|s| s.trim().parse::<usize>())
            .collect::<Result<_, _>>()
            .context("--scaling takes cube edges such as 32,48 (or `none`)")?,
        None => args.size.scaling(),
    })
}

/// Runs `bench`.
pub fn run(args: &BenchArgs) -> Result<()> {
    // Heap bytes are counted from here on, for the stage peaks (the volume included).
    memory::start_counting();
    let plan = Plan::new(args)?;
    // Scaling: fresh builds at smaller sizes first (so the allocator holds nothing of the
    // big one yet); the benchmark's own build is the last point.
    let builds = scaling::builds(&plan)?;

    // Preprocessing at the benchmark's own size, built fresh so every stage is timed.
    let dims = plan.dims;
    eprintln!(
        "bench: phantom {}×{}×{}×{}",
        dims[0], dims[1], dims[2], args.channels
    );
    if !args.reuse_hierarchy {
        crate::pipeline::memory::check_build_memory(crate::pipeline::memory::BuildSize {
            voxels: dims.iter().product(),
            channels: args.channels,
            k: args.hierarchy.knn,
            masked: false,
        })
        .context("the benchmark's phantom")?;
    }
    let volume = phantom(dims, args.channels, args.seed)?;
    let (loaded, main_build, hierarchy_table) = hierarchy::section(&plan, &volume)?;
    let flat = plan.flat_baseline(volume.voxel_count(), loaded.hierarchy.levels.len())?;
    let mut tables = vec![hierarchy_table];
    let mut charts = Vec::new();

    let (embeddings, table, chart) = embeddings::section(&plan, &volume, &loaded, flat)?;
    tables.push(table);
    charts.push(chart);

    let (more_tables, more_charts) =
        rendering::section(&plan, &volume, &loaded.hierarchy, &embeddings, flat)?;
    tables.extend(more_tables);
    charts.extend(more_charts);

    if let Some((table, chart)) = scaling::section(&plan, &builds, main_build.as_ref())? {
        tables.push(table);
        charts.push(chart);
    }
    write_report(&plan, &tables, &charts)
}

/// One CSV per table, then report.md with every table and chart.
fn write_report(plan: &Plan, tables: &[Table], charts: &[Chart]) -> Result<()> {
    let (args, dims, threads, runs) = (plan.args, plan.dims, plan.threads, plan.runs);
    for t in tables {
        std::fs::write(args.out.join(format!("{}.csv", t.name)), t.csv())
            .with_context(|| format!("writing {}.csv", t.name))?;
    }
    let mut md = format!(
        "# hsne-volume benchmark report\n\n\
         - date: {}\n- machine: {}\n- threads: {threads}\n- command: `{}`\n\
         - phantom: {}×{}×{} voxels × {} attributes, seed {}\n- runs per measurement: up to \
         {runs} (a first run slower than {} s is not repeated)\n- wall time of the whole \
         benchmark: {:.0} s\n\n\
         Figures marked as the thesis's are from its Fig 5.4 (dataset 1, a real tissue volume \
         of similar size) on its own hardware; everything else was measured by this run. Each \
         table is also a CSV file beside this report.\n\n",
        today(),
        machine(),
        std::env::args().collect::<Vec<_>>().join(" "),
        dims[0],
        dims[1],
        dims[2],
        args.channels,
        args.seed,
        args.repeat_below_seconds,
        plan.started.elapsed().as_secs_f64(),
    );
    for t in tables {
        md.push_str(&t.markdown());
    }
    md.push_str("## Charts\n\n");
    for (file, caption) in charts {
        md.push_str(&format!("![{caption}]({file})\n\n"));
    }
    let report = args.out.join("report.md");
    std::fs::write(&report, md).with_context(|| format!("writing {}", report.display()))?;
    eprintln!(
        "bench: wrote {} ({} tables, {} charts) in {:.0} s",
        report.display(),
        tables.len(),
        charts.len(),
        plan.started.elapsed().as_secs_f64()
    );
    Ok(())
}
