//! `hsne-volume preprocess`: build (or load) the HSNE hierarchy of the data.

use super::progress::Bars;
use super::DataArgs;
use crate::dr::descent::DescentParams;
use crate::dr::embedding::{knn_classifier_accuracy, LevelView};
use crate::dr::influence::{visit_chained_rows, DEFAULT_THRESHOLD};
use crate::dr::knn::KnnBackend;
use crate::dr::tsne::{Repulsion, TsneParams};
use crate::dr::{Hierarchy, HierarchyParams};
use crate::pipeline::{self, Loaded, LoadedEmbedding, Store};
use crate::volume::Volume;
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Hierarchy options shared by every subcommand that needs one.
#[derive(Debug, Clone, clap::Args)]
pub struct HierarchyArgs {
    /// Landmark levels to build above the voxels (3 gives scales 0..3, as in the thesis).
    #[arg(long, default_value_t = 3)]
    pub levels: usize,
    /// Neighbours per voxel in the kNN graph.
    #[arg(long, default_value_t = 90)]
    pub knn: usize,
    /// Seed of every random walk (default: --seed, which also seeds the phantom).
    #[arg(long = "hsne-seed")]
    pub hsne_seed: Option<u64>,
    /// kNN backend: descent (deterministic NN-descent), hnsw (hnsw_rs) or exact.
    #[arg(long, value_enum, default_value_t = KnnBackendArg::Descent)]
    pub knn_backend: KnnBackendArg,
    /// HNSW links per node.
    #[arg(long, default_value_t = 16)]
    pub hnsw_m: usize,
    /// HNSW construction beam width.
    #[arg(long, default_value_t = 200)]
    pub ef_construction: usize,
    /// HNSW search beam width when building the kNN graph.
    #[arg(long, default_value_t = 200)]
    pub ef_search: usize,
    /// NN-descent: run the earlier pull rounds (each point measures its neighbours' own
    /// neighbours, one random row each) instead of the local join (each point measures the
    /// pairs of its near neighbours, in cache: about twice as fast at real sizes).
    #[arg(long)]
    pub descent_pull: bool,
    /// NN-descent with --descent-pull: how many of a neighbour's own neighbours are looked at
    /// per round.
    #[arg(long, default_value_t = 90)]
    pub descent_sample: usize,
    /// NN-descent: how many of a point's nearest neighbours (and as many reverse neighbours)
    /// join per round (default 40), or are expanded with --descent-pull (default 15). Smaller
    /// is faster, with lower recall (reported).
    #[arg(long)]
    pub descent_expand: Option<usize>,
    /// NN-descent: most rounds.
    #[arg(long, default_value_t = 12)]
    pub descent_rounds: usize,
    /// Insert into HNSW from all threads: faster, but the graph (and so the hierarchy) then
    /// depends on thread timing.
    #[arg(long)]
    pub parallel_insert: bool,
    /// Cache folder (default: $HSNE_VOLUME_CACHE, else ~/.cache/hsne-volume).
    #[arg(long, value_name = "DIR")]
    pub cache: Option<PathBuf>,
    /// Ignore any cached hierarchy and build it again.
    #[arg(long)]
    pub rebuild: bool,
}

/// t-SNE options for embedding levels.
#[derive(Debug, Clone, clap::Args)]
pub struct EmbeddingArgs {
    /// Iterations after early exaggeration.
    #[arg(long, default_value_t = 750)]
    pub tsne_iterations: usize,
    /// Iterations of early exaggeration (factor 12).
    #[arg(long, default_value_t = 250)]
    pub exaggeration_iterations: usize,
    /// Repulsion: auto (Barnes–Hut below 10,000 points, FFT interpolation above), bh or fft.
    #[arg(long, value_enum, default_value_t = RepulsionArg::Auto)]
    pub repulsion: RepulsionArg,
    /// Learning rate, a finite number above 0 (default: max(points / 12, 200)).
    #[arg(long, value_parser = parse_learning_rate)]
    pub learning_rate: Option<f64>,
}

/// `--learning-rate`: refused at parse time by the core's own rule ([`TsneParams::validate`]).
fn parse_learning_rate(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|e| format!("{e}"))?;
    TsneParams {
        learning_rate: Some(v),
        ..TsneParams::default()
    }
    .validate()
    .map(|()| v)
    .map_err(|e| e.to_string())
}

/// `--repulsion` values.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum RepulsionArg {
    /// Barnes–Hut below 10,000 points, FFT interpolation from there on.
    Auto,
    /// Barnes–Hut quadtree (θ = 0.5).
    Bh,
    /// FFT-accelerated interpolation (FIt-SNE).
    Fft,
}

impl EmbeddingArgs {
    /// The core's parameters; `seed` seeds the fallback initialisation.
    pub fn params(&self, seed: u64) -> TsneParams {
        TsneParams {
            iterations: self.tsne_iterations,
            exaggeration_iterations: self.exaggeration_iterations,
            learning_rate: self.learning_rate,
            repulsion: match self.repulsion {
                RepulsionArg::Auto => Repulsion::Auto,
                RepulsionArg::Bh => Repulsion::BarnesHut,
                RepulsionArg::Fft => Repulsion::Fft,
            },
            seed,
            ..TsneParams::default()
        }
    }
}

/// `--knn-backend` values.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum KnnBackendArg {
    /// Deterministic NN-descent (reproducible on any thread count).
    Descent,
    /// HNSW via hnsw_rs (M, ef_construction, ef_search apply).
    Hnsw,
    /// Brute force.
    Exact,
}

impl HierarchyArgs {
    /// The core's parameters; `seed` is used when --hsne-seed is not given.
    pub fn params(&self, seed: u64) -> HierarchyParams {
        let mut p = HierarchyParams::default();
        p.knn.k = self.knn;
        p.knn.backend = match self.knn_backend {
            KnnBackendArg::Descent => KnnBackend::Descent,
            KnnBackendArg::Hnsw => KnnBackend::Hnsw,
            KnnBackendArg::Exact => KnnBackend::Exact,
        };

        p.knn.m = self.hnsw_m;
        p.knn.ef_construction = self.ef_construction;
        p.knn.ef_search = self.ef_search;
        p.knn.parallel_insert = self.parallel_insert;
        p.hsne.scales = self.levels + 1;
        p.hsne.seed = self.hsne_seed.unwrap_or(seed);
        if self.descent_pull {
            p.knn.descent = DescentParams::pull();
        }
        p.knn.descent.seed = p.hsne.seed;
        p.knn.descent.sample = self.descent_sample;
        if let Some(expand) = self.descent_expand {
            p.knn.descent.expand = expand;
            p.knn.descent.reverse = expand;
        }
        p.knn.descent.max_rounds = self.descent_rounds;
        p
    }
}

/// Arguments of `preprocess`.
#[derive(Debug, clap::Args)]
pub struct PreprocessArgs {
    #[command(flatten)]
    data: DataArgs,
    #[command(flatten)]
    hierarchy: HierarchyArgs,
    #[command(flatten)]
    embedding: EmbeddingArgs,
    /// Build the hierarchy only; embed no level.
    #[arg(long)]
    no_embed: bool,
    /// Also embed all voxels with flat t-SNE (perplexity 30), the thesis's baseline, stored
    /// as level 0. Slow on large volumes, and refused at once when its affinities (about 26
    /// bytes per voxel and neighbour) would not fit in the memory available.
    #[arg(long)]
    flat: bool,
    /// Do not chain every voxel's influence to each level after the build. By default the
    /// chains are stored beside the hierarchy, so that 2D-position mode opens every level
    /// from the store and no level's first maps chain again.
    #[arg(long)]
    no_chain: bool,
    /// Also build and cache every level's full maps (full-data mode's nearest landmarks and
    /// search graph), so that no level waits for them when it is first shown in full-data
    /// mode, `render` or `compare`.
    #[arg(long)]
    full_maps: bool,
    /// Worker threads (default: all cores). The result does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    json: bool,
}

impl HierarchyArgs {
    /// The store of `--cache` and `--rebuild`.
    pub fn store(&self) -> Store {
        Store::new(self.cache.clone(), self.rebuild)
    }

    /// The cached hierarchy of `volume` under these options, or its build (with bars);
    /// `seed` is used when --hsne-seed is not given.
    pub fn load_or_build(&self, volume: &Volume, seed: u64) -> Result<Loaded> {
        Ok(pipeline::load_or_build(
            volume,
            &self.params(seed),
            &self.store(),
            &Bars::default(),
        )?)
    }
}

/// The cached embedding of `level` (0 = flat baseline), or its computation (with bars).
pub fn load_or_embed(
    volume: &Volume,
    loaded: &Loaded,
    level: usize,
    params: &TsneParams,
) -> Result<LoadedEmbedding> {
    Ok(pipeline::load_or_embed(
        volume,
        loaded,
        level,
        params,
        &Bars::default(),
    )?)
}

/// Share of landmarks whose area of influence (over voxels) is more than half one label.
/// Each landmark keeps only the labels its area touches, so memory follows the landmarks,
/// never the label values (a label may be 2³¹); the chained influence rows are visited a
/// block of voxels at a time, never kept whole (a coarse level's map outgrows the hierarchy).
pub fn label_purity(hierarchy: &Hierarchy, level: usize, labels: &[u32]) -> f64 {
    let landmarks = hierarchy.points(level);
    let mut mass: Vec<Vec<(u32, f64)>> = vec![Vec::new(); landmarks];
    visit_chained_rows(&hierarchy.levels, level, DEFAULT_THRESHOLD, |v, row| {
        let Some(&label) = labels.get(v) else {
            return;
        };
        for (l, w) in row {
            let classes = &mut mass[l as usize];
            match classes.iter_mut().find(|(c, _)| *c == label) {
                Some((_, m)) => *m += w as f64,
                None => classes.push((label, w as f64)),
            }
        }
    });
    // Summed in label order, as a dense per-label table would sum them.
    mass.iter_mut()
        .for_each(|m| m.sort_unstable_by_key(|&(c, _)| c));
    let dominated = mass
        .iter()
        .filter(|m| {
            let total: f64 = m.iter().map(|(_, w)| w).sum();
            total > 0.0 && m.iter().map(|(_, w)| *w).fold(0.0, f64::max) > 0.5 * total
        })
        .count();
    dominated as f64 / landmarks as f64
}

/// Refuses `--flat` before the hierarchy is built when its flat baseline, not yet cached,
/// could not fit even in the memory available now (the hierarchy will only take more); the
/// embedding itself checks again once the hierarchy is loaded.
fn check_flat_fits(args: &PreprocessArgs, volume: &Volume, tsne: &TsneParams) -> Result<()> {
    let params = args.hierarchy.params(args.data.seed);
    let key = pipeline::hierarchy_key(volume, &params);
    let store = args.hierarchy.store();
    let cached = store
        .embedding_path(0, crate::dr::cache::embedding_key(key, 0, tsne))
        .exists();
    if !cached || !store.reads() {
        pipeline::memory::check_flat_embedding_memory(volume.voxel_count(), params.knn.k)
            .context("--flat")?;
    }
    Ok(())
}

/// Runs `preprocess`.
pub fn run(args: &PreprocessArgs) -> Result<()> {
    if let Some(t) = args.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("setting the thread count")?;
    }
    let volume = args.data.load_for_hierarchy(args.hierarchy.knn)?;
    let tsne = args
        .embedding
        .params(args.hierarchy.hsne_seed.unwrap_or(args.data.seed));
    if args.flat && !args.no_embed {
        check_flat_fits(args, &volume, &tsne)?;
    }
    let loaded = args.hierarchy.load_or_build(&volume, args.data.seed)?;
    let h = &loaded.hierarchy;
    let first = if args.flat { 0 } else { 1 };
    let chained = if args.no_chain {
        None
    } else {
        let progress = Bars::default();
        Some(
            pipeline::maps::chain_every_level(&volume, &loaded, &progress)
                .context("chaining the influence to every level")?,
        )
    };
    let mut full_maps = Vec::new();
    if args.full_maps {
        for level in 1..=h.levels.len() {
            let clock = std::time::Instant::now();
            pipeline::load_or_build_maps(&volume, &loaded, level, &Bars::default())
                .with_context(|| format!("building the level {level} maps"))?;
            full_maps.push(serde_json::json!({
                "level": level, "seconds": clock.elapsed().as_secs_f64() }));
        }
    }
    let mut embeddings = Vec::new();
    if !args.no_embed {
        for level in first..=h.levels.len() {
            embeddings.push((level, load_or_embed(&volume, &loaded, level, &tsne)?));
        }
    }
    let embedding_json = |level: usize| {
        embeddings.iter().find(|(l, _)| *l == level).map(|(_, e)| {
            let accuracy = volume.labels().map(|labels| {
                let view = LevelView::new(h, level).expect("embedded levels exist");
                let own: Vec<u32> = (0..view.len())
                    .map(|i| labels[view.original_voxel(i) as usize])
                    .collect();
                let flat: Vec<f32> = e.embedding.positions.iter().flatten().copied().collect();
                serde_json::json!({
                    "embedding": knn_classifier_accuracy(&flat, 2, &own, 10),
                    "attributes": knn_classifier_accuracy(
                        &view.attributes(volume.attributes_slice()), h.channels, &own, 10),
                })
            });
            serde_json::json!({
                "knn10_accuracy": accuracy,
                "kl_divergence": e.embedding.kl_divergence,
                "iterations": e.embedding.iterations,
                "repulsion": e.embedding.repulsion,
                "seconds": e.built_seconds,
                "cached": e.built_seconds.is_none(),
            })
        })
    };
    let mut levels = vec![serde_json::json!({
        "level": 0,
        "points": h.voxels,
        "seconds": loaded.built.as_ref().map(|s| serde_json::json!({
            "knn": s.knn, "knn_insert": s.knn_stages.insert, "knn_search": s.knn_stages.search,
            "knn_recall_check": s.knn_stages.recall, "markov_chain": s.markov_chain })),
        "knn_recall": h.knn_report.recall,
        "knn_exact": h.knn_report.exact,
        "calibration_fallback_rows": h.calibration.uniform_fallback,
        "flat_embedding": embedding_json(0),
    })];
    for (i, level) in h.levels.iter().enumerate() {
        let weight_sum: f64 = level.weights.iter().map(|&w| w as f64).sum();
        let purity = volume.labels().map(|l| label_purity(h, i + 1, l));
        levels.push(serde_json::json!({
            "level": i + 1,
            "points": level.len(),
            "ratio_to_previous": level.len() as f64 / h.points(i) as f64,
            "seconds": loaded.built.as_ref().map(|s| s.levels[i]),
            "weight_sum": weight_sum,
            "unreached_share": level.unreached_share,
            "label_purity": purity,
            "embedding": embedding_json(i + 1),
        }));
    }
    let summary = serde_json::json!({
        "cached": loaded.built.is_none(),
        "cache_file": loaded.path,
        "seconds": loaded.seconds,
        "threads": rayon::current_num_threads(),
        "voxels": h.voxels,
        "channels": h.channels,
        "knn": { "k": h.knn_report.k, "recall": h.knn_report.recall,
                 "recall_sample": h.knn_report.recall_sample, "exact": h.knn_report.exact },
        "levels": levels,
        "chain": chained,
        "full_maps": full_maps,
        "stopped": h.stopped.as_ref().map(|s| s.to_string()),
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        eprintln!(
            "{} hierarchy in {:.1} s ({}): {}",
            if loaded.built.is_some() {
                "built"
            } else {
                "loaded"
            },
            loaded.seconds,
            loaded.path.display(),
            (0..=h.levels.len())
                .map(|s| format!("level {s}: {}", h.points(s)))
                .collect::<Vec<_>>()
                .join(", ")
        );
        if let Some(c) = &chained {
            eprintln!(
                "influence chained to levels 1 to {}: {} in {:.1} s",
                c.levels,
                if c.cached { "loaded" } else { "chained" },
                c.seconds
            );
        }
        for (level, e) in &embeddings {
            eprintln!(
                "level {level} embedding: KL {:.4}, {} ({})",
                e.embedding.kl_divergence,
                match e.built_seconds {
                    Some(s) => format!("built in {:.1} s", s.affinities + s.optimisation),
                    None => "loaded".to_string(),
                },
                e.path.display()
            );
        }
    }
    Ok(())
}
