//! The whole hierarchy: kNN graph → scale-0 Markov chain → landmark levels.

use super::distance::sq_dist;
use super::hsne::{continue_levels, HsneParams, LandmarkLevel, LevelSeconds, StopReason};
use super::knn::{self, KnnGraph, KnnParams, KnnReport, KnnSeconds};
use super::markov::{self, CalibrationError, CalibrationReport};
use super::progress::Progress;
use super::sparse::Csr;
use rayon::prelude::*;
use std::time::Instant;

/// Everything that determines a hierarchy besides the data.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize, Default)]
pub struct HierarchyParams {
    /// kNN graph.
    pub knn: KnnParams,
    /// Perplexity of the scale-0 rows, between 1 and k (the k actually used, at most N − 1;
    /// anything else is refused); `None` = k/3 (HDILib's choice), raised to 1 when k < 3.
    pub perplexity: Option<f64>,
    /// Random walks and scales.
    pub hsne: HsneParams,
}

/// Errors building a hierarchy.
#[derive(Debug, thiserror::Error)]
pub enum HierarchyError {
    /// The input has NaN or infinite values (the loaders reject these first).
    #[error("{0} attribute value(s) are NaN or infinite; the hierarchy needs finite data")]
    NonFinite(usize),
    /// No voxels or no channels.
    #[error("the data is empty ({voxels} voxels × {channels} channels)")]
    Empty {
        /// Voxels.
        voxels: usize,
        /// Channels.
        channels: usize,
    },
    /// The scale-0 rows cannot be calibrated: a perplexity outside [1, k] or a distance that
    /// is not finite and non-negative.
    #[error("scale 0: {0}")]
    Calibration(#[from] CalibrationError),
}

/// Attributes that are not the hierarchy's voxels × channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{values} attribute values given for a hierarchy of {voxels} voxels × {channels} channels")]
pub struct AttributeShapeError {
    /// Values given.
    pub values: usize,
    /// Voxels of the hierarchy.
    pub voxels: usize,
    /// Channels of the hierarchy.
    pub channels: usize,
}

/// Seconds per stage of one build (not stored in the cache).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BuildSeconds {
    /// kNN graph, including the recall measurement.
    pub knn: f64,
    /// Its parts.
    pub knn_stages: KnnSeconds,
    /// Scale-0 Markov chain.
    pub markov_chain: f64,
    /// Each landmark level's stages.
    pub levels: Vec<LevelSeconds>,
}

/// An HSNE hierarchy over the voxels of a volume.
#[derive(Debug, Clone, PartialEq)]
pub struct Hierarchy {
    /// The parameters it was built with.
    pub params: HierarchyParams,
    /// Voxels (points of scale 0).
    pub voxels: usize,
    /// Attributes per voxel.
    pub channels: usize,
    /// The kNN graph of all voxels, neighbours only: its distances served the Markov chain,
    /// and the one later use (the flat t-SNE baseline) measures them again
    /// ([`Hierarchy::knn_with_distances`]), so the hierarchy does not hold them (2.1 GB at
    /// the thesis size). `knn.sq_distances` is empty.
    pub knn: KnnGraph,
    /// Its recall.
    pub knn_report: KnnReport,
    /// How the scale-0 rows were calibrated.
    pub calibration: CalibrationReport,
    /// Landmark levels 1, 2, ...
    pub levels: Vec<LandmarkLevel>,
    /// Why there are fewer levels than asked for, if there are.
    pub stopped: Option<StopReason>,
}

impl Hierarchy {
    /// Points of scale `s` (0 = voxels).
    pub fn points(&self, scale: usize) -> usize {
        if scale == 0 {
            self.voxels
        } else {
            self.levels[scale - 1].len()
        }
    }
}

impl Hierarchy {
    /// The kNN graph with its squared distances measured again from `attributes` (the ones the
    /// hierarchy was built from), bit for bit the ones the build found: every backend scores
    /// its rows with [`knn::sq_dist`] on the same (rescaled) attributes, and a squared
    /// difference does not depend on the order of its operands.
    pub fn knn_with_distances(&self, attributes: &[f32]) -> Result<KnnGraph, AttributeShapeError> {
        let d = self.channels;
        if attributes.len() != self.voxels * d {
            return Err(AttributeShapeError {
                values: attributes.len(),
                voxels: self.voxels,
                channels: d,
            });
        }
        let data = rescaled(attributes);
        let k = self.knn.k;
        let mut sq_distances = vec![0f32; self.knn.neighbours.len()];
        if k > 0 {
            sq_distances
                .par_chunks_mut(k)
                .zip(self.knn.neighbours.par_chunks(k))
                .enumerate()
                .for_each(|(p, (ds, nb))| {
                    let x = &data[p * d..(p + 1) * d];
                    for (dd, &q) in ds.iter_mut().zip(nb) {
                        *dd = sq_dist(x, &data[q as usize * d..(q as usize + 1) * d]);
                    }
                });
        }
        Ok(KnnGraph {
            sq_distances,
            ..self.knn.clone()
        })
    }
}

/// A power of two that brings the largest magnitude near 1, so squared distances neither
/// overflow (values near 1e30) nor underflow (near 1e-30) in f32. Scaling by a power of two is
/// exact, so neighbour order is unchanged.
fn exact_rescale(values: &[f32]) -> Option<f32> {
    let max = values.iter().fold(0f32, |m, v| m.max(v.abs()));
    if max == 0.0 || (1e-12..=1e12).contains(&max) {
        return None;
    }
    Some(2f32.powi(-(max.log2().round() as i32)))
}

/// `attributes` as the kNN graph measures them: scaled by [`exact_rescale`] where that applies.
fn rescaled(attributes: &[f32]) -> std::borrow::Cow<'_, [f32]> {
    match exact_rescale(attributes) {
        Some(s) => attributes.iter().map(|v| v * s).collect(),
        None => std::borrow::Cow::Borrowed(attributes),
    }
}

/// Builds the hierarchy of `attributes` (N × `channels`, voxel-major, normalised as wanted);
/// `grid` is the volume's (X, Y, Z), used to seed the kNN search with grid neighbours.
pub fn build_hierarchy(
    attributes: &[f32],
    channels: usize,
    grid: Option<[usize; 3]>,
    params: &HierarchyParams,
    progress: &dyn Progress,
) -> Result<(Hierarchy, BuildSeconds), HierarchyError> {
    build_hierarchy_with(attributes, channels, grid, params, &NoStages, progress)
}

/// Where a build keeps its finished stages, so that a stopped build resumes after them
/// ([`super::checkpoint::Checkpoints`] keeps them on disk).
pub trait StageStore: Sync {
    /// The longest prefix of finished stages kept for a build over `voxels` (empty when there
    /// is none or resuming is off).
    fn resume(&self, voxels: usize, progress: &dyn Progress) -> FinishedStages;
    /// Keeps the kNN graph; true when [`Self::knn_back`] can give it back.
    fn keep_knn(&self, graph: &KnnGraph, report: &KnnReport, progress: &dyn Progress) -> bool;
    /// The kept kNN graph over `voxels`, read back without its distances (`None` when it
    /// cannot be).
    fn knn_back(&self, voxels: usize, progress: &dyn Progress) -> Option<(KnnGraph, KnnReport)>;
    /// Keeps the scale-0 chain.
    fn keep_chain(&self, t0: &Csr, calibration: &CalibrationReport, progress: &dyn Progress);
    /// Keeps landmark level `scale` (1-based).
    fn keep_level(&self, scale: usize, level: &LandmarkLevel, progress: &dyn Progress);
}

/// Keeps nothing: every build starts from the data.
pub struct NoStages;

impl StageStore for NoStages {
    fn resume(&self, _: usize, _: &dyn Progress) -> FinishedStages {
        FinishedStages::default()
    }
    fn keep_knn(&self, _: &KnnGraph, _: &KnnReport, _: &dyn Progress) -> bool {
        false
    }
    fn knn_back(&self, _: usize, _: &dyn Progress) -> Option<(KnnGraph, KnnReport)> {
        None
    }
    fn keep_chain(&self, _: &Csr, _: &CalibrationReport, _: &dyn Progress) {}
    fn keep_level(&self, _: usize, _: &LandmarkLevel, _: &dyn Progress) {}
}

/// The chain stage as a resume finds it.
pub enum FinishedChain {
    /// The chain itself, for building level 1.
    Chain(Csr, CalibrationReport),
    /// Level 1 is resumed too: only the calibration report is needed.
    PastChain(CalibrationReport),
}

/// What a resume starts from: a prefix of the stages (a later stage is only used when every
/// one before it is there).
#[derive(Default)]
pub struct FinishedStages {
    /// The kNN graph and its report.
    pub knn: Option<(KnnGraph, KnnReport)>,
    /// The scale-0 chain, or past it.
    pub chain: Option<FinishedChain>,
    /// Landmark levels 1, 2, …
    pub levels: Vec<LandmarkLevel>,
}

/// [`build_hierarchy`], keeping each finished stage in `stages` and starting after the
/// stages it has kept. A stage that cannot be kept or read back is noted to `progress` and
/// built instead; the result is the same either way. The resumed stages' seconds are 0.
pub fn build_hierarchy_with(
    attributes: &[f32],
    channels: usize,
    grid: Option<[usize; 3]>,
    params: &HierarchyParams,
    stages: &dyn StageStore,
    progress: &dyn Progress,
) -> Result<(Hierarchy, BuildSeconds), HierarchyError> {
    let voxels = attributes.len().checked_div(channels).unwrap_or(0);
    if voxels == 0 || channels == 0 {
        return Err(HierarchyError::Empty { voxels, channels });
    }
    let bad = attributes.iter().filter(|v| !v.is_finite()).count();
    if bad > 0 {
        return Err(HierarchyError::NonFinite(bad));
    }
    if let Some(perplexity) = params.perplexity {
        // Refused before the kNN graph is built; k is the one knn::build will use.
        markov::check_perplexity(perplexity, params.knn.k.min(voxels - 1))?;
    }
    let resumed = stages.resume(voxels, progress);

    let mut seconds = BuildSeconds::default();
    let build_knn = |seconds: &mut BuildSeconds| {
        let data = rescaled(attributes);
        let clock = Instant::now();
        let (graph, report, knn_seconds) = knn::build(&data, channels, grid, &params.knn, progress);
        seconds.knn_stages = knn_seconds;
        seconds.knn += clock.elapsed().as_secs_f64();
        (graph, report)
    };
    let ((graph, report), knn_kept) = match resumed.knn {
        Some(found) => (found, true),
        None => {
            let (graph, report) = build_knn(&mut seconds);
            let kept = stages.keep_knn(&graph, &report, progress);
            ((graph, report), kept)
        }
    };

    // The levels never read the kNN graph (the chain holds what they need), so a graph the
    // store can give back is made into the chain in place and let go until the levels are
    // built: 4.3 GB at the thesis size, a quarter of the build's former peak. A graph the store
    // cannot keep stays, without the distances only the chain needed.
    // The report stays in memory: a graph read back brings its own through JSON.
    let keep = |graph: KnnGraph| {
        (!knn_kept).then_some(KnnGraph {
            sq_distances: Vec::new(),
            ..graph
        })
    };
    let (t0, calibration, held) = match resumed.chain {
        Some(FinishedChain::Chain(t0, calibration)) => (Some(t0), calibration, keep(graph)),
        Some(FinishedChain::PastChain(calibration)) => (None, calibration, keep(graph)),
        None => {
            let clock = Instant::now();
            let perplexity = params.perplexity.unwrap_or((graph.k as f64 / 3.0).max(1.0));
            progress.stage("scale 0: Markov chain", 1);
            let ((t0, calibration), held) = if knn_kept {
                (
                    markov::transition_matrix_from_owned(graph, perplexity)?,
                    None,
                )
            } else {
                (markov::transition_matrix(&graph, perplexity)?, keep(graph))
            };
            progress.finish();
            seconds.markov_chain = clock.elapsed().as_secs_f64();
            stages.keep_chain(&t0, &calibration, progress);
            (Some(t0), calibration, held)
        }
    };

    let mut finished =
        |scale: usize, level: &LandmarkLevel| stages.keep_level(scale, level, progress);
    // Resumed levels count with zero seconds, so the list still has one entry per level.
    seconds.levels = vec![LevelSeconds::default(); resumed.levels.len()];
    let built = continue_levels(t0, resumed.levels, &params.hsne, progress, &mut finished);
    seconds.levels.extend(built.seconds);
    let graph = match held {
        Some(graph) => graph,
        None => match stages.knn_back(voxels, progress) {
            Some((graph, _)) => graph,
            None => {
                // Deterministic, so the same graph: only the time is lost.
                progress.note("warning: the kNN graph could not be read back; building it again");
                KnnGraph {
                    sq_distances: Vec::new(),
                    ..build_knn(&mut seconds).0
                }
            }
        },
    };
    Ok((
        Hierarchy {
            params: *params,
            voxels,
            channels,
            knn: graph,
            knn_report: report,
            calibration,
            levels: built.levels,
            stopped: built.stopped,
        },
        seconds,
    ))
}
