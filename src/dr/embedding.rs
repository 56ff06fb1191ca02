//! Embeddings of a hierarchy's scales: each landmark level, and the flat t-SNE baseline over
//! all voxels ("level 0"), so every later tool can treat them alike.

use super::hierarchy::Hierarchy;
use super::progress::Progress;
use super::sparse::Csr;
use super::tsne::{self, Embedding, TsneError, TsneParams};
use std::time::Instant;

/// Perplexity of the flat baseline (the thesis's comparison); k instead when the kNN graph
/// has fewer than 30 neighbours per voxel (a row cannot spread over more than k).
pub const FLAT_PERPLEXITY: f64 = 30.0;

/// The points of one scale as a level: level 0 is every voxel, level s ≥ 1 its landmarks.
#[derive(Debug, Clone, Copy)]
pub struct LevelView<'a> {
    hierarchy: &'a Hierarchy,
    level: usize,
}

impl<'a> LevelView<'a> {
    /// Level `level` of `hierarchy` (0 = all voxels), if it exists.
    pub fn new(hierarchy: &'a Hierarchy, level: usize) -> Option<Self> {
        (level <= hierarchy.levels.len()).then_some(Self { hierarchy, level })
    }

    /// Points of the level.
    pub fn len(&self) -> usize {
        self.hierarchy.points(self.level)
    }

    /// True when the level has no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The original voxel of point `i`.
    pub fn original_voxel(&self, i: usize) -> u32 {
        if self.level == 0 {
            i as u32
        } else {
            self.hierarchy.levels[self.level - 1].original_voxel[i]
        }
    }

    /// How many voxels each point stands for (1 for every voxel at level 0).
    pub fn weights(&self) -> Vec<f32> {
        if self.level == 0 {
            vec![1.0; self.len()]
        } else {
            self.hierarchy.levels[self.level - 1].weights.clone()
        }
    }

    /// The attributes of the level's points (their original voxels'), point-major.
    pub fn attributes(&self, voxel_attributes: &[f32]) -> Vec<f32> {
        let d = self.hierarchy.channels;
        if self.level == 0 {
            return voxel_attributes.to_vec();
        }
        (0..self.len())
            .flat_map(|i| {
                let v = self.original_voxel(i) as usize;
                voxel_attributes[v * d..(v + 1) * d].iter().copied()
            })
            .collect()
    }
}

/// P of `level`: the level's transition matrix symmetrised (METHOD.md section 3), or at level
/// 0 the kNN graph's Gaussian rows at perplexity 30 (or k, when k < 30), its distances
/// measured from `voxel_attributes` (the attributes the hierarchy was built from).
pub fn level_affinities(
    hierarchy: &Hierarchy,
    voxel_attributes: &[f32],
    level: usize,
) -> Result<Csr, TsneError> {
    LevelView::new(hierarchy, level).ok_or(TsneError::NoSuchLevel {
        level,
        levels: hierarchy.levels.len(),
    })?;
    Ok(if level == 0 {
        let k = hierarchy.knn.k as f64;
        let graph = hierarchy.knn_with_distances(voxel_attributes)?;
        tsne::affinities_from_owned_knn(graph, FLAT_PERPLEXITY.min(k).max(1.0))?
    } else {
        tsne::affinities_from_transition(&hierarchy.levels[level - 1].transition)
    })
}

/// The PCA initialisation of `level` from the points' attributes (`voxel_attributes` are the
/// normalised attributes the hierarchy was built from).
pub fn level_initialisation(
    hierarchy: &Hierarchy,
    voxel_attributes: &[f32],
    level: usize,
    seed: u64,
) -> Result<Vec<[f32; 2]>, TsneError> {
    let view = LevelView::new(hierarchy, level).ok_or(TsneError::NoSuchLevel {
        level,
        levels: hierarchy.levels.len(),
    })?;
    Ok(tsne::pca_initialisation(
        &view.attributes(voxel_attributes),
        hierarchy.channels,
        seed,
    ))
}

/// Seconds of the two parts of embedding a level.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct EmbedSeconds {
    /// P and the initialisation.
    pub affinities: f64,
    /// The gradient descent.
    pub optimisation: f64,
}

/// Embeds `level` of `hierarchy` in 2D from [`level_affinities`] and [`level_initialisation`].
pub fn embed_level(
    hierarchy: &Hierarchy,
    voxel_attributes: &[f32],
    level: usize,
    params: &TsneParams,
    progress: &dyn Progress,
) -> Result<(Embedding, EmbedSeconds), TsneError> {
    params.validate()?;
    let clock = Instant::now();
    progress.stage(&format!("level {level}: affinities"), 1);
    let p = level_affinities(hierarchy, voxel_attributes, level)?;
    let init = level_initialisation(hierarchy, voxel_attributes, level, params.seed)?;
    progress.finish();
    let affinities = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let e = tsne::embed(
        &p,
        &init,
        params,
        &format!("level {level}: t-SNE"),
        progress,
    )?;
    Ok((
        e,
        EmbedSeconds {
            affinities,
            optimisation: clock.elapsed().as_secs_f64(),
        },
    ))
}

/// Leave-one-out accuracy of a k-nearest-neighbour classifier (majority vote, ties to the
/// smallest label) over `points` (n × `dims`, point-major) with the given `labels`: the
/// measure of how well an embedding keeps classes apart. Neighbours are exact up to 20,000
/// points and from NN-descent above (recall ≈ 0.99).
pub fn knn_classifier_accuracy(points: &[f32], dims: usize, labels: &[u32], k: usize) -> f64 {
    use super::knn::{self, KnnBackend, KnnParams};
    let n = labels.len();
    if n < 2 || dims == 0 {
        return f64::NAN;
    }
    // The pull rounds, with which that recall was measured (the local join's sets are capped
    // at k members, 10 + 10 here).
    let params = KnnParams {
        k,
        backend: KnnBackend::Descent,
        descent: super::descent::DescentParams::pull(),
        exact_up_to: 20_000,
        recall_sample: 0,
        ..KnnParams::default()
    };
    let (graph, _, _) = knn::build(points, dims, None, &params, &super::NoProgress);
    // Votes from the k neighbours' labels only, so time and memory do not grow with the
    // label values (a label may be 2³¹).
    let mut votes: Vec<u32> = Vec::with_capacity(k);
    let correct = (0..n)
        .filter(|&i| {
            votes.clear();
            votes.extend(graph.row(i).0.iter().map(|&j| labels[j as usize]));
            votes.sort_unstable();
            // The most frequent label, ties to the smallest (and 0 without neighbours).
            let mut best = (0usize, 0u32);
            let mut run = 0usize;
            for (t, &l) in votes.iter().enumerate() {
                run = if t > 0 && votes[t - 1] == l {
                    run + 1
                } else {
                    1
                };
                if run > best.0 {
                    best = (run, l);
                }
            }
            best.1 == labels[i]
        })
        .count();
    correct as f64 / n as f64
}
