//! The whole hierarchy: kNN graph → scale-0 Markov chain → landmark levels.

use super::hsne::{build_levels, HsneParams, LandmarkLevel, LevelSeconds, StopReason};
use super::knn::{self, KnnGraph, KnnParams, KnnReport, KnnSeconds};
use super::markov::{self, CalibrationError, CalibrationReport};
use super::progress::Progress;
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
    /// The kNN graph of all voxels (also the input of the flat t-SNE baseline).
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

/// Builds the hierarchy of `attributes` (N × `channels`, voxel-major, normalised as wanted);
/// `grid` is the volume's (X, Y, Z), used to seed the kNN search with grid neighbours.
pub fn build_hierarchy(
    attributes: &[f32],
    channels: usize,
    grid: Option<[usize; 3]>,
    params: &HierarchyParams,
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
    let rescaled: Option<Vec<f32>> =
        exact_rescale(attributes).map(|s| attributes.iter().map(|v| v * s).collect());
    let data = rescaled.as_deref().unwrap_or(attributes);

    let mut seconds = BuildSeconds::default();
    let clock = Instant::now();
    let (graph, knn_report, knn_stages) = knn::build(data, channels, grid, &params.knn, progress);
    seconds.knn_stages = knn_stages;
    seconds.knn = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    let perplexity = params.perplexity.unwrap_or((graph.k as f64 / 3.0).max(1.0));
    progress.stage("scale 0: Markov chain", 1);
    let (t0, calibration) = markov::transition_matrix(&graph, perplexity)?;
    progress.finish();
    seconds.markov_chain = clock.elapsed().as_secs_f64();

    let built = build_levels(&t0, &params.hsne, progress);
    seconds.levels = built.seconds;
    Ok((
        Hierarchy {
            params: *params,
            voxels,
            channels,
            knn: graph,
            knn_report,
            calibration,
            levels: built.levels,
            stopped: built.stopped,
        },
        seconds,
    ))
}
