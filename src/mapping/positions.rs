//! Each voxel's 2D position for the 2D-position renderer, from a level's embedding.

use super::MappingError;
use crate::dr::influence::InfluenceMap;
use rayon::prelude::*;

/// How a voxel gets its 2D position for the 2D-position renderer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PositionRule {
    /// The embedding position of its max-influence landmark (the thesis's renderer).
    #[default]
    MaxInfluence,
    /// Σ influence × position over its influence row (the thesis's discussed alternative).
    WeightedAverage,
}

pub(super) fn check_embedding(
    embedding: &[[f32; 2]],
    landmarks: usize,
) -> Result<(), MappingError> {
    if embedding.len() != landmarks {
        return Err(MappingError::LengthMismatch {
            what: "embedding positions vs landmarks",
            expected: landmarks,
            found: embedding.len(),
        });
    }
    Ok(())
}

/// Each voxel at the embedding position of its landmark `landmark_of[v]`.
pub fn voxel_positions(
    landmark_of: &[u32],
    embedding: &[[f32; 2]],
) -> Result<Vec<[f32; 2]>, MappingError> {
    landmark_of
        .par_iter()
        .map(|&l| {
            embedding
                .get(l as usize)
                .copied()
                .ok_or(MappingError::IndexOutOfRange {
                    what: "voxel's landmark in the embedding",
                    index: l as usize,
                    len: embedding.len(),
                })
        })
        .collect()
}

/// Each voxel at Σ influence × position over its (normalised) influence row; voxels with an
/// empty row sit at their nearest landmark's position.
pub fn weighted_positions(
    influence: &InfluenceMap,
    nearest: &[u32],
    embedding: &[[f32; 2]],
) -> Result<Vec<[f32; 2]>, MappingError> {
    check_embedding(embedding, influence.rows.ncols)?;
    if influence.rows.nrows() != nearest.len() {
        return Err(MappingError::LengthMismatch {
            what: "influence rows vs voxels",
            expected: nearest.len(),
            found: influence.rows.nrows(),
        });
    }
    let fallback = voxel_positions(nearest, embedding)?;
    Ok((0..nearest.len())
        .into_par_iter()
        .map(|v| {
            let (cols, vals) = influence.rows.row(v);
            let sum: f64 = vals.iter().map(|&w| w as f64).sum();
            if sum <= 0.0 {
                return fallback[v];
            }
            let mut p = [0.0f64; 2];
            for (&l, &w) in cols.iter().zip(vals) {
                let e = embedding[l as usize];
                p[0] += w as f64 * e[0] as f64;
                p[1] += w as f64 * e[1] as f64;
            }
            // Rows are normalised already; dividing again only absorbs rounding.
            [(p[0] / sum) as f32, (p[1] / sum) as f32]
        })
        .collect())
}
