//! Drill-down (the thesis's main future work, and HSNE's way of exploring): a selection of
//! level s's landmarks opens the landmarks of level s − 1 that they influence as a new, smaller
//! embedding, in which finer structure of just that region separates.
//!
//! A landmark d of level s − 1 belongs to the drill-down when at least half of its area of
//! influence lies on the selection (Σ_{l ∈ selection} I(d, l) ≥ 0.5; `influence` rows may sum
//! to less than 1 when walks were dropped). Its embedding is t-SNE of level s − 1's transition
//! matrix restricted to those landmarks (symmetrised and normalised as for a whole level),
//! started from the PCA of their attributes, so it is deterministic for a seed.

use super::hierarchy::Hierarchy;
use super::progress::Progress;
use super::sparse::Csr;
use super::tsne::{self, Embedding, TsneError, TsneParams};

/// Share of a landmark's influence that must lie on the selection.
pub const DRILL_THRESHOLD: f64 = 0.5;

/// Why a drill-down cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum DrillError {
    /// Level s does not exist, or it is level 1 (the scale below is the voxels).
    #[error(
        "cannot drill down from level {level}: drill-down opens level s − 1 for s in 2..={levels}"
    )]
    NoLevelBelow {
        /// The level asked for.
        level: usize,
        /// Landmark levels of the hierarchy.
        levels: usize,
    },
    /// The selection is empty or names no landmark of the level.
    #[error("the selection holds no landmark of level {level} (it has {landmarks})")]
    EmptySelection {
        /// The level.
        level: usize,
        /// Its landmark count.
        landmarks: usize,
    },
    /// Fewer than two landmarks below are influenced by the selection.
    #[error("the selection influences only {0} landmark(s) of the level below; select more")]
    TooFew(usize),
    /// The embedding failed.
    #[error(transparent)]
    Tsne(#[from] TsneError),
}

/// A drill-down view: some landmarks of `level` and their own embedding.
#[derive(Debug, Clone)]
pub struct DrillDown {
    /// The level whose landmarks are shown (s − 1).
    pub level: usize,
    /// Their indices in that level, ascending.
    pub landmarks: Vec<u32>,
    /// Their own voxels.
    pub original_voxel: Vec<u32>,
    /// Their embedding, in the order of `landmarks`.
    pub embedding: Embedding,
}

/// The landmarks of level `level − 1` with at least [`DRILL_THRESHOLD`] of their influence
/// on `selected` (landmarks of `level`), ascending.
pub fn influenced_landmarks(
    hierarchy: &Hierarchy,
    level: usize,
    selected: &[u32],
) -> Result<Vec<u32>, DrillError> {
    let levels = hierarchy.levels.len();
    if level < 2 || level > levels {
        return Err(DrillError::NoLevelBelow { level, levels });
    }
    let upper = &hierarchy.levels[level - 1];
    let mut chosen = vec![false; upper.len()];
    for &l in selected {
        if let Some(c) = chosen.get_mut(l as usize) {
            *c = true;
        }
    }
    if !chosen.iter().any(|&c| c) {
        return Err(DrillError::EmptySelection {
            level,
            landmarks: upper.len(),
        });
    }
    let influence = &upper.influence;
    Ok((0..influence.nrows())
        .filter(|&d| {
            let (cols, vals) = influence.row(d);
            let on: f64 = cols
                .iter()
                .zip(vals)
                .filter(|(c, _)| chosen[**c as usize])
                .map(|(_, &v)| v as f64)
                .sum();
            on >= DRILL_THRESHOLD
        })
        .map(|d| d as u32)
        .collect())
}

/// `t` restricted to the rows and columns `keep` (ascending), renumbered in that order.
pub fn restrict(t: &Csr, keep: &[u32]) -> Csr {
    let mut index = vec![u32::MAX; t.nrows().max(t.ncols)];
    for (i, &k) in keep.iter().enumerate() {
        index[k as usize] = i as u32;
    }
    let rows = keep
        .iter()
        .map(|&r| {
            let (cols, vals) = t.row(r as usize);
            cols.iter()
                .zip(vals)
                .filter(|(c, _)| index[**c as usize] != u32::MAX)
                .map(|(c, &v)| (index[*c as usize], v))
                .collect()
        })
        .collect();
    Csr::from_rows(rows, keep.len())
}

/// Drills down from the `selected` landmarks of `level` (≥ 2) into level `level − 1`.
pub fn drill_down(
    hierarchy: &Hierarchy,
    voxel_attributes: &[f32],
    level: usize,
    selected: &[u32],
    params: &TsneParams,
    progress: &dyn Progress,
) -> Result<DrillDown, DrillError> {
    let landmarks = influenced_landmarks(hierarchy, level, selected)?;
    if landmarks.len() < 2 {
        return Err(DrillError::TooFew(landmarks.len()));
    }
    let below = &hierarchy.levels[level - 2];
    let p = tsne::affinities_from_transition(&restrict(&below.transition, &landmarks));
    let d = hierarchy.channels;
    let attributes: Vec<f32> = landmarks
        .iter()
        .flat_map(|&l| {
            let v = below.original_voxel[l as usize] as usize;
            voxel_attributes[v * d..(v + 1) * d].iter().copied()
        })
        .collect();
    let init = tsne::pca_initialisation(&attributes, d, params.seed);
    let embedding = tsne::embed(
        &p,
        &init,
        params,
        &format!("drill-down into level {}", level - 1),
        progress,
    )?;
    Ok(DrillDown {
        level: level - 1,
        original_voxel: landmarks
            .iter()
            .map(|&l| below.original_voxel[l as usize])
            .collect(),
        landmarks,
        embedding,
    })
}
