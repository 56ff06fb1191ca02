//! `hsne-volume bench`: every headline figure of the project from one command, on the built-in
//! phantom. It builds the hierarchy (timing each stage and its peak memory), embeds the levels,
//! times index construction and frames like the thesis (Fig 5.4: empty TF, no early ray
//! termination), measures the speed–accuracy trade with the labels TF, fits growth exponents
//! of preprocessing over several sizes, and writes a Markdown report, one CSV per table and
//! PNG charts into one folder.

use super::preprocess::{load_or_embed, EmbeddingArgs, HierarchyArgs, Loaded};
use super::progress::Bars;
use crate::dr::cache;
use crate::dr::hierarchy::{build_hierarchy, BuildSeconds, Hierarchy, HierarchyParams};
use crate::dr::influence::DEFAULT_THRESHOLD;
use crate::dr::Progress;
use crate::mapping::{
    CellListBackend, CellLists, CellParams, HnswBackend, HnswParams, LandmarkSet, LevelMaps,
    NearestLandmark, PositionRule, DEFAULT_GRAPH_K,
};
use crate::render::metrics::{differing_pixel_share, ground_truth, psnr, sample_agreement};
use crate::render::{render, Camera, Frame, Mode, RenderSettings};
use crate::report::chart::{self, TradePoint};
use crate::report::{memory, power_law, Summary, Table};
use crate::tf::labels::LabelTf;
use crate::tf::{RasterFilter, Rgba, TfRaster};
use crate::volume::phantom::{generate, PhantomParams};
use crate::volume::{Normalisation, Volume};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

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
    /// Its HNSW index and full-data frames only, without its t-SNE (which takes hours at
    /// millions of voxels): no position-mode row for it.
    Index,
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
    /// Scales to render, comma-separated (0 = the flat baseline, 1.. = levels; default all).
    /// The hierarchy and embeddings are still built (or loaded) whole.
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

/// One stage of a hierarchy build as the progress callbacks saw it.
#[derive(Debug, Clone)]
struct StageRecord {
    name: String,
    seconds: f64,
    peak: Option<u64>,
}

/// Progress that draws the usual bars and also records each stage's wall time and peak
/// resident memory (the peak is reset when a stage starts).
struct StageLog {
    bars: Bars,
    clock: Instant,
    stages: Mutex<Vec<(StageRecord, f64)>>,
}

impl StageLog {
    fn new() -> Self {
        Self {
            bars: Bars::default(),
            clock: Instant::now(),
            stages: Mutex::new(Vec::new()),
        }
    }

    fn close(&self, stages: &mut [(StageRecord, f64)]) {
        if let Some((rec, start)) = stages.last_mut() {
            if rec.peak.is_none() {
                rec.seconds = self.clock.elapsed().as_secs_f64() - *start;
                rec.peak = memory::heap_peak_bytes().or_else(memory::peak_bytes);
                // A line per stage as it ends, so a long run's log shows where time and
                // memory went even if the run does not finish.
                eprintln!(
                    "bench:   {}: {:.1} s, peak {} GiB",
                    rec.name,
                    rec.seconds,
                    gib(rec.peak)
                );
            }
        }
    }

    /// The stages, the last one closed now.
    fn records(&self) -> Vec<StageRecord> {
        let mut stages = self.stages.lock().expect("stage log");
        self.close(&mut stages);
        stages.iter().map(|(r, _)| r.clone()).collect()
    }
}

impl Progress for StageLog {
    fn stage(&self, name: &str, total: u64) {
        let mut stages = self.stages.lock().expect("stage log");
        self.close(&mut stages);
        memory::reset_heap_peak();
        memory::reset_peak();
        stages.push((
            StageRecord {
                name: name.to_string(),
                seconds: 0.0,
                peak: None,
            },
            self.clock.elapsed().as_secs_f64(),
        ));
        drop(stages);
        self.bars.stage(name, total);
    }

    fn advance(&self, units: u64) {
        self.bars.advance(units);
    }

    fn message(&self, text: &str) {
        self.bars.message(text);
    }

    fn finish(&self) {
        self.bars.finish();
    }
}

/// Stage groups of a build, in pipeline order.
const GROUPS: [&str; 4] = [
    "kNN graph",
    "Markov chain",
    "landmark walks",
    "influence walks + next transition matrix",
];

fn group_of(stage: &str) -> usize {
    if stage.starts_with("kNN") {
        0
    } else if stage.contains("Markov") {
        1
    } else if stage.contains("landmark walks") {
        2
    } else {
        3
    }
}

/// A timed hierarchy build: seconds and peak memory per stage group.
struct TimedBuild {
    voxels: usize,
    /// The hierarchy (taken by the benchmark's own build; dropped for the scaling builds).
    hierarchy: Option<Hierarchy>,
    recall: f64,
    seconds: BuildSeconds,
    group_seconds: [f64; 4],
    group_peak: [Option<u64>; 4],
    /// Heap (or resident) bytes when the build started: the volume and what came before.
    start_resident: Option<u64>,
    total_seconds: f64,
}

impl TimedBuild {
    /// The build's own peak: the highest stage peak above the resident size at its start.
    fn peak_above_start(&self) -> Option<u64> {
        let peak = self.group_peak.iter().flatten().copied().max()?;
        Some(peak.saturating_sub(self.start_resident?))
    }
}

fn timed_build(volume: &Volume, params: &HierarchyParams) -> Result<TimedBuild> {
    let start_resident = memory::heap_bytes().or_else(memory::resident_bytes);
    let log = StageLog::new();
    let clock = Instant::now();
    let (hierarchy, seconds) = build_hierarchy(
        volume.attributes_slice(),
        volume.channel_count(),
        Some(volume.dims()),
        params,
        &log,
    )
    .context("building the HSNE hierarchy")?;
    let total_seconds = clock.elapsed().as_secs_f64();
    let mut group_peak: [Option<u64>; 4] = [None; 4];
    for r in log.records() {
        let g = group_of(&r.name);
        group_peak[g] = match (group_peak[g], r.peak) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
    }
    let levels = &seconds.levels;
    let group_seconds = [
        seconds.knn,
        seconds.markov_chain,
        levels.iter().map(|l| l.landmark_walks).sum(),
        levels
            .iter()
            .map(|l| l.influence_walks + l.transition)
            .sum(),
    ];
    Ok(TimedBuild {
        voxels: volume.voxel_count(),
        recall: hierarchy.knn_report.recall,
        hierarchy: Some(hierarchy),
        seconds,
        group_seconds,
        group_peak,
        start_resident,
        total_seconds,
    })
}

fn phantom(dims: [usize; 3], channels: usize, seed: u64) -> Result<Volume> {
    let mut v = generate(&PhantomParams {
        dims,
        channels,
        seed,
    })
    .context("generating the phantom")?;
    v.normalise(Normalisation::MinMax);
    Ok(v)
}

/// Runs `f` up to `runs` times (once if the first run is slower than `repeat_below`), and
/// summarises the seconds it reports; returns the last result too.
fn repeat<T>(
    runs: usize,
    repeat_below: f64,
    mut f: impl FnMut() -> Result<(f64, T)>,
) -> Result<(Summary, T)> {
    let mut seconds = Vec::new();
    let mut last = None;
    for r in 0..runs.max(1) {
        let (s, t) = f()?;
        seconds.push(s);
        last = Some(t);
        if r == 0 && s > repeat_below {
            break;
        }
    }
    let summary = Summary::of(&seconds).context("a measurement was not finite")?;
    Ok((summary, last.expect("at least one run")))
}

/// The frame time of `f` by [`repeat`], and the samples of its frame.
fn time_frame(
    runs: usize,
    repeat_below: f64,
    f: &dyn Fn() -> Result<Frame>,
) -> Result<(Summary, u64)> {
    repeat(runs, repeat_below, || {
        let frame = f()?;
        Ok((frame.stats.wall_seconds, frame.stats.samples))
    })
}

fn timed<T>(f: impl FnOnce() -> Result<T>) -> Result<(f64, T)> {
    let clock = Instant::now();
    let t = f()?;
    Ok((clock.elapsed().as_secs_f64(), t))
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemTotal"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|k| k.parse::<u64>().ok())
        })
        .map_or("unknown memory".into(), |kib| {
            format!("{:.0} GiB", memory::gib(kib * 1024))
        });
    format!(
        "{cpu}, {cores} logical cores available, {mem}, {} {}",
        std::env::consts::OS,
        std::env::consts::ARCH
    )
}

/// Today's date (UTC) as YYYY-MM-DD, from the system clock.
fn today() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    // Howard Hinnant's civil-from-days.
    let z = secs.div_euclid(86_400) + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

fn gib(b: Option<u64>) -> String {
    b.map_or("n/a".into(), |b| format!("{:.2}", memory::gib(b)))
}

fn secs(s: f64) -> String {
    if s >= 100.0 {
        format!("{s:.0}")
    } else if s >= 1.0 {
        format!("{s:.2}")
    } else {
        format!("{s:.4}")
    }
}

fn opt(v: Option<f64>, f: impl Fn(f64) -> String) -> String {
    v.map_or("—".into(), f)
}

fn db(p: f64) -> String {
    if p.is_infinite() {
        "∞ (identical)".into()
    } else {
        format!("{p:.1}")
    }
}

/// One rendered configuration of a level.
struct Config<'a> {
    mode: &'static str,
    backend: String,
    nn: Option<&'a dyn NearestLandmark>,
}

/// Runs `bench`.
// Scales index the hierarchy, its levels and the embeddings alike.
#[allow(clippy::needless_range_loop)]
pub fn run(args: &BenchArgs) -> Result<()> {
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
    let cell_list_beams: Vec<usize> = match args.cell_list_beam.as_slice() {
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
    };
    let headline = args.headline_image.or(match args.size {
        BenchSize::Thesis => Some((512, 512)),
        _ => None,
    });
    let dims = args.dims.unwrap_or(args.size.dims());
    let runs = args.runs.unwrap_or(args.size.runs());
    if runs == 0 {
        bail!("--runs must be at least 1");
    }
    let (w, h) = args.image.unwrap_or(args.size.image());
    let (tw, th) = args.trade_image.unwrap_or((w, h));
    let scaling: Vec<usize> = match &args.scaling {
        Some(v) if v.len() == 1 && v[0] == "none" => Vec::new(),
        Some(v) => v
            .iter()
            .map(|s| s.trim().parse::<usize>())
            .collect::<Result<_, _>>()
            .context("--scaling takes cube edges such as 32,48 (or `none`)")?,
        None => args.size.scaling(),
    };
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
    let embed = args.sections.contains(&Section::Embeddings);
    let rendering = args.sections.contains(&Section::Rendering);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let started = Instant::now();
    let threads = rayon::current_num_threads();
    let params = args.hierarchy.params(args.seed);
    let tsne = args.tsne.params(args.seed);
    // Before the build, against the levels asked for (the build may stop with fewer).
    let most_levels = params.hsne.scales.saturating_sub(1);
    if let Some(bad) = args.scales.iter().flatten().find(|&&s| s > most_levels) {
        bail!(
            "--scales {bad}: the hierarchy is built with at most {most_levels} levels (0 = the \
             flat baseline)"
        );
    }
    let mut tables: Vec<Table> = Vec::new();
    let mut charts: Vec<(String, String)> = Vec::new();

    // Scaling: fresh builds at smaller sizes first (so the allocator holds nothing of the
    // big one yet); the benchmark's own build is the last point.
    let mut builds = Vec::new();
    if !scaling.is_empty() {
        for &edge in &scaling {
            eprintln!("bench: scaling: hierarchy of {edge}³");
            let v = phantom([edge; 3], args.channels, args.seed)?;
            let mut b = timed_build(&v, &params)?;
            b.hierarchy = None;
            builds.push(b);
        }
    }

    // Preprocessing at the benchmark's own size, built fresh so every stage is timed.
    eprintln!(
        "bench: phantom {}×{}×{}×{}",
        dims[0], dims[1], dims[2], args.channels
    );
    let volume = phantom(dims, args.channels, args.seed)?;
    let voxels = volume.voxel_count();
    let key = cache::key(
        volume.attributes_slice(),
        volume.dims(),
        volume.channel_count(),
        &params,
    );
    let dir = args
        .hierarchy
        .cache
        .clone()
        .unwrap_or_else(cache::default_dir);
    let path = cache::path_for(&dir, key);
    let reused = if args.reuse_hierarchy && path.exists() {
        eprintln!("bench: loading the hierarchy from {}", path.display());
        match cache::load(&path, key) {
            Ok(h) => Some(h),
            Err(e) => {
                eprintln!("bench: the cached hierarchy is not usable ({e}); building it");
                None
            }
        }
    } else {
        None
    };
    let (hierarchy, main_build) = match reused {
        Some(h) => (h, None),
        None => {
            eprintln!("bench: building the hierarchy of {voxels} voxels");
            let mut build = timed_build(&volume, &params)?;
            let h = build
                .hierarchy
                .take()
                .expect("a fresh build has its hierarchy");
            cache::save(&h, key, &path).context("saving the hierarchy")?;
            (h, Some(build))
        }
    };

    let mut t = Table::new(
        "hierarchy",
        "Hierarchy build: seconds and peak memory per stage",
        &["stage", "seconds", "peak memory (GiB)"],
    );
    t.note = format!(
        "{voxels} voxels × {} attributes, k = {}, {} landmark levels, seed {}; one build \
         (a build is deterministic, its time varies little). kNN recall {:.3} on {} sampled \
         voxels{}. Peak memory is the peak of live heap bytes during the stage (counted by the \
         binary's allocator; the resident peak where it is not installed), so it includes \
         the volume itself.",
        args.channels,
        hierarchy.knn_report.k,
        hierarchy.levels.len(),
        args.seed,
        hierarchy.knn_report.recall,
        hierarchy.knn_report.recall_sample,
        if hierarchy.knn_report.exact {
            " (exact graph)"
        } else {
            ""
        }
    );
    if let Some(main_build) = &main_build {
        let ks = &main_build.seconds.knn_stages;
        for (i, g) in GROUPS.iter().enumerate() {
            t.push(vec![
                g.to_string(),
                secs(main_build.group_seconds[i]),
                gib(main_build.group_peak[i]),
            ]);
            if i == 0 {
                for (name, s) in [
                    ("  kNN: index / tree order and leaves", ks.insert),
                    ("  kNN: search / descent rounds", ks.search),
                    ("  kNN: recall check", ks.recall),
                ] {
                    if s > 0.0 {
                        t.push(vec![name.into(), secs(s), String::new()]);
                    }
                }
            }
        }
        for (i, l) in main_build.seconds.levels.iter().enumerate() {
            t.push(vec![
                format!("  level {}: walks / influence / transition", i + 1),
                format!(
                    "{} / {} / {}",
                    secs(l.landmark_walks),
                    secs(l.influence_walks),
                    secs(l.transition)
                ),
                String::new(),
            ]);
        }
        t.push(vec![
            "total".into(),
            secs(main_build.total_seconds),
            gib(main_build.group_peak.iter().flatten().copied().max()),
        ]);
    } else {
        t.note.push_str(&format!(
            " This run loaded the hierarchy from {} (--reuse-hierarchy): its build was not \
             timed here.",
            path.display()
        ));
    }
    if let Some(reason) = &hierarchy.stopped {
        t.note
            .push_str(&format!(" The hierarchy stopped early: {reason}."));
    }
    tables.push(t);

    let loaded = Loaded {
        hierarchy,
        path,
        built: main_build.as_ref().map(|b| b.seconds.clone()),
        seconds: main_build.as_ref().map_or(0.0, |b| b.total_seconds),
        key,
        dir,
        rebuild: args.hierarchy.rebuild,
    };
    let hierarchy = &loaded.hierarchy;
    let levels = hierarchy.levels.len();
    let flat = match args.flat {
        FlatArg::On | FlatArg::Index => true,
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
            "--scales {bad}: this run renders {} (0 = the flat baseline, with --flat on or \
             index, or auto up to 300,000 voxels)",
            if flat {
                format!("scales 0 to {levels}")
            } else {
                format!("levels 1 to {levels}")
            }
        );
    }

    // Embeddings (cached between runs of the benchmark; their time is reported when built).
    let mut t = Table::new(
        "embeddings",
        "Points per embedding and embedding time (Fig 5.4 right)",
        &["scale", "points", "share of voxels", "t-SNE seconds"],
    );
    t.note = "Scale 0 is the flat t-SNE baseline over every voxel. t-SNE seconds are those of \
              this run, or 'cached' when an earlier run's embedding was loaded."
        .into();
    let mut embeddings: Vec<Option<Vec<[f32; 2]>>> = vec![None; levels + 1];
    let flat_embedding = flat && args.flat != FlatArg::Index;
    for scale in (if flat_embedding { 0 } else { 1 })..=levels {
        if !embed {
            break;
        }
        eprintln!("bench: embedding scale {scale}");
        let e = load_or_embed(&volume, &loaded, scale, &tsne)?;
        let seconds = e
            .built_seconds
            .map_or("cached".into(), |s| secs(s.affinities + s.optimisation));
        embeddings[scale] = Some(e.embedding.positions);
        let points = hierarchy.points(scale);
        t.push(vec![
            if scale == 0 {
                "0 (flat t-SNE)".into()
            } else {
                format!("level {scale}")
            },
            points.to_string(),
            format!("{:.4}", points as f64 / voxels as f64),
            seconds,
        ]);
    }
    if !embed {
        t.note = "Embeddings were not part of this run (--sections); points per scale only.".into();
        for scale in 0..=levels {
            t.push(vec![
                scale_name(scale),
                hierarchy.points(scale).to_string(),
                format!("{:.4}", hierarchy.points(scale) as f64 / voxels as f64),
                "not run".into(),
            ]);
        }
    } else if !flat_embedding {
        t.push(vec![
            "0 (flat t-SNE)".into(),
            voxels.to_string(),
            "1".into(),
            if flat {
                "not run (--flat index: its index and frames only)".into()
            } else {
                "not run (--flat off, or auto above 300,000 voxels)".into()
            },
        ]);
    }
    charts.push((
        "points.png".into(),
        "Points per embedding (log scale)".into(),
    ));
    chart::bars(
        &args.out.join("points.png"),
        "Points per embedding",
        "points",
        &(0..=levels)
            .map(|s| (scale_name(s), hierarchy.points(s) as f64))
            .collect::<Vec<_>>(),
    )?;
    tables.push(t);

    // Index construction, empty-TF frames and the trade, scale by scale.
    let world: [f32; 3] = std::array::from_fn(|i| dims[i] as f32 * volume.spacing()[i]);
    let camera = Camera::orbit(world, 35.0, 25.0, 35.0, 0.9);
    let empty_settings = RenderSettings {
        width: w,
        height: h,
        step: args.step,
        early_termination: 1.0,
        background: [0.0; 3],
        record_samples: false,
    };
    let tf_settings = RenderSettings {
        width: tw,
        height: th,
        early_termination: crate::render::cpu::DEFAULT_EARLY_TERMINATION,
        ..empty_settings
    };
    let mut index_t = Table::new(
        "index",
        "Index construction per scale (Fig 5.4 left)",
        &[
            "scale",
            "points",
            "HNSW over the points (s)",
            "cell backend maps (s)",
            "maps search",
            "cell lists (s, mean landmarks per list)",
            THESIS_HARDWARE,
        ],
    );
    index_t.note = format!(
        "HNSW: hnsw_rs, M = 16, ef_construction = 200, parallel insert on {threads} threads, \
         as the thesis's ANN index. Cell backend maps: the nearest landmark of every voxel \
         and cell centre, the max-influence landmark and the landmark search graph: brute \
         force (exact) up to {pairs:.0e} voxel × landmark pairs or below {floor} landmarks, beyond \
         that an NN-descent graph \
         over the landmarks and seeded graph searches, checked against brute force on {sample} \
         evenly spaced voxels and cell centres (agreement given as voxels / cell centres). \
         Cell lists: the cell-list backend's candidates per trilinear cell, the nearest \
         landmarks of a 3×3×3 lattice over it (built on the maps). \
         Median (min–max, runs) of up to {runs} runs.",
        pairs = crate::mapping::EXACT_MAP_PAIRS,
        floor = crate::mapping::GRAPH_FROM_LANDMARKS,
        sample = crate::mapping::MAP_VERIFY_SAMPLE,
    );
    let mut frame_t = Table::new(
        "frames",
        "Frame time per scale, empty TF, no early ray termination (Fig 5.4 middle)",
        &[
            "scale",
            "points",
            "mode",
            "backend",
            "frame seconds",
            "ns per sample",
            THESIS_HARDWARE,
        ],
    );
    frame_t.note = format!(
        "CPU reference renderer on {threads} threads, {w}×{h} pixels, step {} voxels, camera at \
         azimuth 35°, elevation 25°; every sample pays for its lookup, as in the thesis's timing. \
         The thesis rendered 512×512 (or its screen) on a GPU, so compare ratios between scales, \
         not absolute times.",
        args.step
    );
    let mut headline_t = Table::new(
        "headline",
        "The thesis's timing at its image size: empty TF, no early ray termination, fast backends",
        &[
            "scale",
            "points",
            "mode",
            "backend",
            "pixels",
            "frame seconds",
            "ns per sample",
            "samples",
            THESIS_HARDWARE,
        ],
    );
    headline_t.note = format!(
        "As the frame table, at the size the thesis timed (its figures: hnsw on a GPU, \
         512×512 or its screen), with the backends cheap enough for it on {threads} threads: \
         cell-list (alone and with its descent), cell at list {} and position mode. Sample \
         agreement of each backend: the trade table. Median (min–max, runs) of up to {runs} \
         runs.",
        args.cell_beam[0]
    );
    let mut trade_t = Table::new(
        "trade",
        "Speed–accuracy trade, labels TF",
        &[
            "scale",
            "mode",
            "backend",
            "frame seconds",
            "speed-up vs exact",
            "sample agreement vs exact",
            "PSNR vs exact (dB)",
            "PSNR vs ground truth (dB)",
            "pixels differing from exact",
        ],
    );
    trade_t.note = format!(
        "The labels TF (one colour per ground-truth class of each landmark's own voxel), \
         early ray termination at {}; {tw}×{th} pixels. Exact is the full-data reference of its \
         level (brute force over the landmarks); ground truth colours every sample by the true \
         label of its nearest voxel. Sample agreement: share of samples given the same \
         landmark as exact.",
        crate::render::cpu::DEFAULT_EARLY_TERMINATION
    );
    let mut trade_points: Vec<TradePoint> = Vec::new();
    let mut index_bars = Vec::new();
    let mut frame_bars = Vec::new();
    let labels = volume.labels().context("the phantom has labels")?.to_vec();
    let truth = rendering
        .then(|| ground_truth(&volume, &camera, &LabelTf::phantom(), &tf_settings))
        .transpose()?;

    for scale in (if flat { 0 } else { 1 })..=levels {
        let Some(truth) = &truth else {
            break;
        };
        if args.scales.as_ref().is_some_and(|s| !s.contains(&scale)) {
            continue;
        }
        let name = scale_name(scale);
        let points = hierarchy.points(scale);
        let original: Vec<u32> = if scale == 0 {
            (0..voxels as u32).collect()
        } else {
            hierarchy.levels[scale - 1].original_voxel.clone()
        };
        eprintln!("bench: {name}: index construction ({points} points)");
        let set = LandmarkSet::from_volume(&volume, &original)?;
        let hnsw_params = HnswParams {
            parallel_insert: true,
            ..HnswParams::default()
        };
        let (hnsw_s, mut hnsw) = repeat(runs, args.repeat_below_seconds, || {
            timed(|| Ok(HnswBackend::build(&set, hnsw_params)?))
        })?;
        let maps = if scale == 0 {
            None
        } else {
            let (s, m) = repeat(runs, args.repeat_below_seconds, || {
                timed(|| {
                    // The trade uses max-influence positions only: no influence map kept.
                    Ok(LevelMaps::for_level_with(
                        &volume,
                        &hierarchy.levels,
                        scale,
                        DEFAULT_THRESHOLD,
                        DEFAULT_GRAPH_K,
                        false,
                        &Bars::default(),
                    )?)
                })
            })?;
            Some((s, m))
        };
        let lists = match &maps {
            Some((_, m)) if !cell_list_beams.is_empty() => {
                eprintln!("bench: {name}: per-cell candidate lists");
                let search = m.cell(CellParams::default())?;
                Some(repeat(runs, args.repeat_below_seconds, || {
                    timed(|| {
                        Ok(CellLists::build(
                            volume.attributes_slice(),
                            volume.channel_count(),
                            dims,
                            &m.nearest,
                            &search,
                            &Bars::default(),
                        )?)
                    })
                })?)
            }
            _ => None,
        };
        index_t.push(vec![
            name.clone(),
            points.to_string(),
            hnsw_s.describe(3, ""),
            maps.as_ref().map_or(
                "— (the flat baseline has no landmark maps)".into(),
                |(s, _)| s.describe(3, ""),
            ),
            maps.as_ref()
                .map_or("—".into(), |(_, m)| match &m.verification {
                    None => "exact".into(),
                    Some(v) => format!(
                        "graph: {:.4} / {:.4} (landmark graph recall {:.3})",
                        v.voxel_agreement, v.cell_agreement, v.graph_recall
                    ),
                }),
            lists.as_ref().map_or("—".into(), |(s, l)| {
                format!("{} ({:.1})", s.describe(3, ""), l.mean_len())
            }),
            opt(thesis_index_seconds(scale), |s| format!("{s:.1}")),
        ]);
        index_bars.push((format!("{name} HNSW"), hnsw_s.median));
        if let Some((s, _)) = &maps {
            index_bars.push((format!("{name} cell maps"), s.median));
        }
        if let Some((s, _)) = &lists {
            index_bars.push((format!("{name} cell lists"), s.median));
        }
        let maps = maps.map(|(_, m)| m);
        let cells = match &maps {
            Some(m) => args
                .cell_beam
                .iter()
                .map(|&beam| {
                    let params = CellParams {
                        beam,
                        ..CellParams::default()
                    };
                    Ok((format!("cell beam {beam}"), m.cell(params)?))
                })
                .collect::<Result<Vec<_>>>()?,
            None => Vec::new(),
        };
        let list_backends = match (&maps, &lists) {
            (Some(m), Some((_, l))) => cell_list_beams
                .iter()
                .map(|&beam| {
                    let list = CellListBackend::new(&m.landmarks, l)?;
                    Ok(match beam {
                        0 => ("cell-list".to_string(), list),
                        _ => (
                            format!("cell-list descent {beam}"),
                            list.with_descent(&m.search_graph, beam)?,
                        ),
                    })
                })
                .collect::<Result<Vec<_>>>()?,
            _ => Vec::new(),
        };
        // Every approximate full-data backend but hnsw (whose ef is set per row).
        let approximate: Vec<(&str, &dyn NearestLandmark)> = cells
            .iter()
            .map(|(l, c)| (l.as_str(), c as &dyn NearestLandmark))
            .chain(
                list_backends
                    .iter()
                    .map(|(l, c)| (l.as_str(), c as &dyn NearestLandmark)),
            )
            .collect();
        let exact = maps.as_ref().map(|m| m.exact());
        let embedding = embeddings[scale].as_deref();
        let positions = match (&maps, embedding) {
            (Some(m), Some(e)) => Some(m.positions(e, PositionRule::MaxInfluence)?),
            (None, Some(e)) => Some(e.to_vec()),
            _ => None,
        };

        // Empty TF: every configuration that can run, timed.
        let empty_colours = vec![[0.0f32; 4]; points];
        let mut frame_row =
            |mode: &str, backend: &str, f: &dyn Fn() -> Result<Frame>| -> Result<()> {
                eprintln!("bench: {name}: empty-TF frame, {mode} {backend}");
                let (s, samples) = time_frame(runs, args.repeat_below_seconds, f)?;
                frame_t.push(vec![
                    name.clone(),
                    points.to_string(),
                    mode.into(),
                    backend.into(),
                    s.describe(3, ""),
                    format!(
                        "{:.0}",
                        s.median * 1e9 * threads as f64 / samples.max(1) as f64
                    ),
                    if mode == "full" && backend == format!("hnsw ef {}", args.ef[0]) {
                        opt(thesis_frame_seconds(scale), |s| format!("{s:.2}"))
                    } else {
                        "—".into()
                    },
                ]);
                if mode == "full" && backend == format!("hnsw ef {}", args.ef[0])
                    || mode == "position"
                {
                    frame_bars.push((format!("{name} {mode}"), s.median));
                }
                Ok(())
            };
        let full = |nn: &dyn NearestLandmark, colours: &[Rgba], s: &RenderSettings| {
            Ok(render(
                &volume,
                &camera,
                &Mode::Full {
                    backend: nn,
                    colours,
                },
                s,
            )?)
        };
        if let Some(exact) = &exact {
            if points <= args.exact_up_to {
                frame_row("full", "exact", &|| {
                    full(exact, &empty_colours, &empty_settings)
                })?;
            }
        }
        for &(label, nn) in &approximate {
            frame_row("full", label, &|| full(nn, &empty_colours, &empty_settings))?;
        }
        for &ef in &args.ef {
            hnsw.set_ef(ef);
            let backend = &hnsw;
            frame_row("full", &format!("hnsw ef {ef}"), &|| {
                full(backend, &empty_colours, &empty_settings)
            })?;
        }
        let empty_raster = positions
            .as_ref()
            .map(|_| {
                TfRaster::from_tf(
                    &crate::tf::TransferFunction::default(),
                    crate::tf::Bounds::of_points(embedding.expect("positions need one"))
                        .context("the embedding has no extent")?,
                    64,
                    64,
                )
                .map_err(anyhow::Error::from)
            })
            .transpose()?;
        let position = |p: &[[f32; 2]], raster: &TfRaster, s: &RenderSettings| {
            let mode = Mode::Position {
                positions: p,
                raster,
                filter: RasterFilter::Nearest,
            };
            Ok(render(&volume, &camera, &mode, s)?)
        };
        if let (Some(p), Some(r)) = (&positions, &empty_raster) {
            frame_row("position", "—", &|| position(p, r, &empty_settings))?;
        }

        // The thesis's timing at its image size, for the backends cheap enough for it.
        if let Some((hw, hh)) = headline {
            let big = RenderSettings {
                width: hw,
                height: hh,
                ..empty_settings
            };
            let mut headline_row =
                |mode: &str, backend: &str, f: &dyn Fn() -> Result<Frame>| -> Result<()> {
                    eprintln!("bench: {name}: {hw}×{hh} empty-TF frame, {mode} {backend}");
                    let (s, samples) = time_frame(runs, args.repeat_below_seconds, f)?;
                    headline_t.push(vec![
                        name.clone(),
                        points.to_string(),
                        mode.into(),
                        backend.into(),
                        format!("{hw}×{hh}"),
                        s.describe(3, ""),
                        format!(
                            "{:.0}",
                            s.median * 1e9 * threads as f64 / samples.max(1) as f64
                        ),
                        samples.to_string(),
                        if mode == "full" {
                            opt(thesis_frame_seconds(scale), |s| format!("{s:.2} (hnsw)"))
                        } else {
                            "—".into()
                        },
                    ]);
                    Ok(())
                };
            // cell-list and its descents, then cell at the first list length.
            let fast = list_backends
                .iter()
                .map(|(l, c)| (l.as_str(), c as &dyn NearestLandmark))
                .chain(
                    cells
                        .first()
                        .map(|(l, c)| (l.as_str(), c as &dyn NearestLandmark)),
                );
            for (label, nn) in fast {
                headline_row("full", label, &|| full(nn, &empty_colours, &big))?;
            }
            if let (Some(p), Some(r)) = (&positions, &empty_raster) {
                headline_row("position", "—", &|| position(p, r, &big))?;
            }
        }

        // The trade, with the labels TF.
        let colours = LabelTf::phantom().landmark_colours(&labels, &original)?;
        let record = RenderSettings {
            record_samples: true,
            ..tf_settings
        };
        let reference = match &exact {
            Some(exact) => {
                eprintln!("bench: {name}: exact reference frame");
                let (s, frame) = repeat(
                    if points <= args.exact_up_to { runs } else { 1 },
                    args.repeat_below_seconds,
                    || {
                        let f = full(exact, &colours, &record)?;
                        Ok((f.stats.wall_seconds, f))
                    },
                )?;
                Some((s, frame))
            }
            None => None,
        };
        let mut configs: Vec<Config> = Vec::new();
        for &(label, nn) in &approximate {
            configs.push(Config {
                mode: "full",
                backend: label.to_string(),
                nn: Some(nn),
            });
        }
        let mut hnsw_rows = Vec::new();
        for &ef in &args.ef {
            hnsw.set_ef(ef);
            eprintln!("bench: {name}: labels-TF frame, full hnsw ef {ef}");
            let (s, f) = repeat(runs, args.repeat_below_seconds, || {
                let f = full(&hnsw, &colours, &record)?;
                Ok((f.stats.wall_seconds, f))
            })?;
            hnsw_rows.push((format!("hnsw ef {ef}"), s, f));
        }
        let mut rows: Vec<(&str, String, Summary, Frame)> = Vec::new();
        for c in &configs {
            eprintln!("bench: {name}: labels-TF frame, {} {}", c.mode, c.backend);
            let nn = c.nn.expect("full-data configs have a backend");
            let (s, f) = repeat(runs, args.repeat_below_seconds, || {
                let f = full(nn, &colours, &record)?;
                Ok((f.stats.wall_seconds, f))
            })?;
            rows.push((c.mode, c.backend.clone(), s, f));
        }
        for (b, s, f) in hnsw_rows {
            rows.push(("full", b, s, f));
        }
        if let (Some(p), Some(e)) = (&positions, embedding) {
            eprintln!("bench: {name}: labels-TF frame, position");
            let raster = LabelTf::raster(e, &colours, crate::tf::raster::DEFAULT_RESOLUTION)?;
            let (s, f) = repeat(runs, args.repeat_below_seconds, || {
                let f = position(p, &raster, &tf_settings)?;
                Ok((f.stats.wall_seconds, f))
            })?;
            rows.push(("position", "—".into(), s, f));
        }
        if let Some((s, f)) = &reference {
            rows.insert(0, ("full", "exact".into(), *s, f.clone()));
        }
        let exact_median = reference.as_ref().map(|(s, _)| s.median);
        for (mode, backend, s, f) in rows {
            let vs_exact = reference.as_ref().map(|(_, r)| r);
            let agreement = match (vs_exact.and_then(|r| r.samples.as_ref()), &f.samples) {
                (Some(a), Some(b)) if mode == "full" => Some(sample_agreement(a, b)?.share()),
                _ => None,
            };
            let p_exact = vs_exact.map(|r| psnr(&r.image, &f.image)).transpose()?;
            let differ = vs_exact
                .map(|r| differing_pixel_share(&r.image, &f.image, 0))
                .transpose()?;
            let p_truth = psnr(&truth.image, &f.image)?;
            trade_t.push(vec![
                name.clone(),
                mode.into(),
                backend.clone(),
                s.describe(3, ""),
                opt(exact_median, |e| format!("{:.1}×", e / s.median)),
                opt(agreement, |a| format!("{:.4}", a)),
                opt(p_exact, db),
                db(p_truth),
                opt(differ, |d| format!("{:.4}", d)),
            ]);
            if let Some(p) = p_exact {
                trade_points.push(TradePoint {
                    label: format!("{name} {}", if mode == "full" { &backend } else { mode }),
                    series: if mode == "full" {
                        backend.split_whitespace().next().unwrap_or("").to_string()
                    } else {
                        "position".into()
                    },
                    seconds: s.median,
                    psnr_db: p,
                });
            }
        }
    }
    if rendering {
        chart::bars(
            &args.out.join("index.png"),
            "Index construction per scale",
            "seconds",
            &index_bars,
        )?;
        chart::bars(
            &args.out.join("frames.png"),
            &format!(
                "Frame time per scale (empty TF; full = hnsw ef {})",
                args.ef[0]
            ),
            "seconds",
            &frame_bars,
        )?;
        charts.push(("index.png".into(), "Index construction (log scale)".into()));
        charts.push(("frames.png".into(), "Frame time (log scale)".into()));
        // Only the levels have an exact reference: a run of the flat baseline alone has no
        // point to plot.
        if !trade_points.is_empty() {
            chart::trade_scatter(
                &args.out.join("trade.png"),
                "Speed–accuracy trade (labels TF)",
                &trade_points,
            )?;
            charts.push((
                "trade.png".into(),
                "Frame time vs PSNR against exact, Pareto front in black".into(),
            ));
        }
        tables.push(index_t);
        tables.push(frame_t);
        if headline.is_some() {
            tables.push(headline_t);
        }
        tables.push(trade_t);
    }

    // Scaling: fresh builds at smaller sizes, the benchmark's own build as the last point.
    if !scaling.is_empty() {
        let mut all: Vec<&TimedBuild> = builds.iter().collect();
        all.extend(main_build.as_ref());
        all.sort_by_key(|b| b.voxels);
        let mut t = Table::new(
            "scaling",
            "Preprocessing against voxel count",
            &[
                "voxels",
                "kNN graph (s)",
                "Markov chain (s)",
                "landmark walks (s)",
                "influence + transition (s)",
                "total (s)",
                "peak memory above the build's start (GiB)",
                "kNN recall",
            ],
        );
        t.note = "One fresh build per size (phantom, same parameters). The last row of fits is \
                  t ∝ voxels^e by least squares in log–log space, with R²; predict a volume of \
                  n voxels as t(n) = t(n₀)·(n/n₀)^e."
            .into();
        for b in &all {
            let mut row = vec![b.voxels.to_string()];
            row.extend(b.group_seconds.iter().map(|&s| secs(s)));
            row.push(secs(b.total_seconds));
            row.push(gib(b.peak_above_start()));
            row.push(format!("{:.3}", b.recall));
            t.push(row);
        }
        let fit = |f: &dyn Fn(&TimedBuild) -> f64| {
            power_law(
                &all.iter()
                    .map(|b| (b.voxels as f64, f(b)))
                    .collect::<Vec<_>>(),
            )
        };
        let describe = |p: Option<crate::report::PowerLaw>| {
            p.map_or("—".into(), |p| {
                format!("e = {:.2} (R² {:.3})", p.exponent, p.r_squared)
            })
        };
        let mut row = vec!["fitted exponent".into()];
        for g in 0..4 {
            row.push(describe(fit(&|b| b.group_seconds[g])));
        }
        row.push(describe(fit(&|b| b.total_seconds)));
        row.push(describe(fit(&|b| b.peak_above_start().unwrap_or(0) as f64)));
        t.push(row);
        let series: Vec<(String, Vec<(f64, f64)>)> = (0..4)
            .map(|g| {
                (
                    GROUPS[g].to_string(),
                    all.iter()
                        .map(|b| (b.voxels as f64, b.group_seconds[g]))
                        .collect(),
                )
            })
            .chain(std::iter::once((
                "total".to_string(),
                all.iter()
                    .map(|b| (b.voxels as f64, b.total_seconds))
                    .collect(),
            )))
            .collect();
        chart::scaling(
            &args.out.join("scaling.png"),
            "Preprocessing time against voxel count",
            "voxels",
            "seconds",
            &series,
        )?;
        charts.push((
            "scaling.png".into(),
            "Preprocessing seconds per stage against voxels, fits dashed".into(),
        ));
        tables.push(t);
    }

    // The report.
    for t in &tables {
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
        started.elapsed().as_secs_f64(),
    );
    for t in &tables {
        md.push_str(&t.markdown());
    }
    md.push_str("## Charts\n\n");
    for (file, caption) in &charts {
        md.push_str(&format!("![{caption}]({file})\n\n"));
    }
    let report = args.out.join("report.md");
    std::fs::write(&report, md).with_context(|| format!("writing {}", report.display()))?;
    eprintln!(
        "bench: wrote {} ({} tables, {} charts) in {:.0} s",
        report.display(),
        tables.len(),
        charts.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn scale_name(scale: usize) -> String {
    if scale == 0 {
        "flat t-SNE".into()
    } else {
        format!("level {scale}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn today_is_a_plausible_date() {
        let d = today();
        assert_eq!(d.len(), 10);
        assert!(d.as_str() >= "2024-01-01", "{d}");
    }

    #[test]
    fn stage_groups_follow_the_core_stage_names() {
        assert_eq!(group_of("kNN graph: descent round 3"), 0);
        assert_eq!(group_of("kNN recall (exact search on a sample)"), 0);
        assert_eq!(group_of("scale 0: Markov chain"), 1);
        assert_eq!(group_of("level 2: landmark walks"), 2);
        assert_eq!(group_of("level 2: influence walks"), 3);
    }

    #[test]
    fn repeat_stops_after_a_slow_first_run() {
        let mut calls = 0;
        let (s, _) = repeat(5, 1.0, || {
            calls += 1;
            Ok((2.0, ()))
        })
        .unwrap();
        assert_eq!((calls, s.runs), (1, 1));
        let (s, _) = repeat(3, 1.0, || Ok((0.5, ()))).unwrap();
        assert_eq!(s.runs, 3);
    }
}
