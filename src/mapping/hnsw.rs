//! The hnsw backend: an HNSW index (hnsw_rs, Euclidean) over the landmarks, the thesis's
//! choice.

use super::{CellContext, LandmarkSet, MappingError, NearestLandmark};
use hnsw_rs::prelude::{DistL2, Hnsw};

/// HNSW index parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct HnswParams {
    /// Links per node and layer (hnsw_rs needs 2..=255).
    pub m: usize,
    /// Candidate list size while building.
    pub ef_construction: usize,
    /// Candidate list size while searching (k = 1).
    pub ef: usize,
    /// Insert in parallel: faster, but hnsw_rs's thread races make the index (and so the
    /// answers) vary slightly between runs. Off by default for reproducible renders.
    pub parallel_insert: bool,
}

impl Default for HnswParams {
    /// M = 16 and ef_construction = 200 (ManiVault's HSNE index settings); ef = 16, twice
    /// Snellenberg's 8, since a landmark level is much coarser than all voxels.
    fn default() -> Self {
        Self {
            m: 16,
            ef_construction: 200,
            ef: 16,
            parallel_insert: false,
        }
    }
}

/// Refuses an M outside 2..=255 (hnsw_rs's range, also used for usearch) and a zero
/// ef_construction or ef.
pub(super) fn check_params(params: HnswParams) -> Result<(), MappingError> {
    if !(2..=255).contains(&params.m) {
        return Err(MappingError::BadParameter {
            name: "M",
            value: params.m,
            allowed: "2..=255",
        });
    }
    for (name, value) in [
        ("ef_construction", params.ef_construction),
        ("ef", params.ef),
    ] {
        if value == 0 {
            return Err(MappingError::BadParameter {
                name,
                value,
                allowed: "at least 1",
            });
        }
    }
    Ok(())
}

/// Approximate nearest landmark from an HNSW index over the landmarks' attributes.
pub struct HnswBackend<'a> {
    landmarks: &'a LandmarkSet,
    index: Hnsw<'static, f32, DistL2>,
    ef: usize,
}

impl<'a> HnswBackend<'a> {
    /// Builds the index over `landmarks`.
    pub fn build(landmarks: &'a LandmarkSet, params: HnswParams) -> Result<Self, MappingError> {
        check_params(params)?;
        let l = landmarks.len();
        let d = landmarks.channels();
        // hnsw_rs's usual layer cap; its level draws come from a fixed seed, so a serial build
        // is reproducible.
        let index = Hnsw::new(params.m, l, 16, params.ef_construction, DistL2 {});
        if params.parallel_insert {
            let batch: Vec<(&[f32], usize)> = (0..l).map(|i| (&landmarks.row(i)[..d], i)).collect();
            index.parallel_insert_slice(&batch);
        } else {
            for i in 0..l {
                index.insert_slice((&landmarks.row(i)[..d], i));
            }
        }
        Ok(Self {
            landmarks,
            index,
            ef: params.ef,
        })
    }
}

impl HnswBackend<'_> {
    /// Sets the search beam width (at least 1), so one index serves several ef values.
    pub fn set_ef(&mut self, ef: usize) {
        self.ef = ef.max(1);
    }
}

impl NearestLandmark for HnswBackend<'_> {
    fn name(&self) -> &'static str {
        "hnsw"
    }

    fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    fn channels(&self) -> usize {
        self.landmarks.channels()
    }

    fn nearest(&self, sample: &[f32], _ctx: &CellContext) -> u32 {
        let d = self.landmarks.channels();
        match self.index.search(&sample[..d], 1, self.ef).first() {
            Some(n) if n.d_id < self.landmarks.len() => n.d_id as u32,
            // An empty answer (hnsw_rs on degenerate input): fall back to the exact scan.
            _ => self.landmarks.nearest(sample).0,
        }
    }
}
