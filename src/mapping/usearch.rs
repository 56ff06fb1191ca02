//! The usearch backend: an HNSW index from USearch (C++, built by its crate) over the
//! landmarks, squared Euclidean. Same graph parameters as [`super::HnswBackend`]; measured
//! side by side on the same points it builds and searches several times faster than hnsw_rs
//! (`examples/hnsw_side_by_side.rs`, report benches/results/2026-12-22-usearch).

use super::{CellContext, HnswParams, LandmarkSet, MappingError, NearestLandmark};
use rayon::prelude::*;
use usearch::{Index, IndexOptions, MetricKind, ScalarKind};

/// Approximate nearest landmark from a USearch HNSW index over the landmarks' attributes.
pub struct UsearchBackend<'a> {
    landmarks: &'a LandmarkSet,
    index: Index,
}

impl std::fmt::Debug for UsearchBackend<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UsearchBackend")
            .field("landmarks", &self.landmarks.len())
            .field("ef", &self.index.expansion_search())
            .finish()
    }
}

fn library_error(what: &'static str, e: impl std::fmt::Display) -> MappingError {
    MappingError::Index(format!("usearch: {what}: {e}"))
}

impl<'a> UsearchBackend<'a> {
    /// Builds the index over `landmarks` (M = `params.m`, ef_construction, ef). A serial
    /// build inserts in landmark order with USearch's fixed-seed level draws, so it is the same
    /// index every time; a parallel one (`params.parallel_insert`) is not.
    pub fn build(landmarks: &'a LandmarkSet, params: HnswParams) -> Result<Self, MappingError> {
        super::hnsw::check_params(params)?;
        let options = IndexOptions {
            dimensions: landmarks.channels(),
            metric: MetricKind::L2sq,
            quantization: ScalarKind::F32,
            connectivity: params.m,
            expansion_add: params.ef_construction,
            expansion_search: params.ef,
            multi: false,
        };
        let index = Index::new(&options).map_err(|e| library_error("new index", e))?;
        // Each concurrent search needs a thread slot of its own (one without a free slot
        // fails, and the exact scan answers it): room for the renderer's pool and then some.
        let threads = rayon::current_num_threads()
            .max(std::thread::available_parallelism().map_or(1, |n| n.get()))
            + 1;
        index
            .reserve_capacity_and_threads(landmarks.len(), threads)
            .map_err(|e| library_error("reserve", e))?;
        let d = landmarks.channels();
        let add = |l: usize| {
            index
                .add(l as u64, &landmarks.row(l)[..d])
                .map_err(|e| library_error("add", e))
        };
        if params.parallel_insert {
            (0..landmarks.len()).into_par_iter().try_for_each(add)?;
        } else {
            (0..landmarks.len()).try_for_each(add)?;
        }
        Ok(Self { landmarks, index })
    }

    /// Sets the search beam width (at least 1), so one index serves several ef values.
    pub fn set_ef(&mut self, ef: usize) {
        self.index.change_expansion_search(ef.max(1));
    }
}

impl NearestLandmark for UsearchBackend<'_> {
    fn name(&self) -> &'static str {
        "usearch"
    }

    fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    fn channels(&self) -> usize {
        self.landmarks.channels()
    }

    fn nearest(&self, sample: &[f32], _ctx: &CellContext) -> u32 {
        let d = self.landmarks.channels();
        match self.index.search(&sample[..d], 1) {
            Ok(m) => match m.keys.first() {
                Some(&k) if (k as usize) < self.landmarks.len() => k as u32,
                _ => self.landmarks.nearest(sample).0,
            },
            // A failed search (no free thread slot, say): the exact scan answers instead.
            Err(_) => self.landmarks.nearest(sample).0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mapping::CellContext;

    fn answer(backend: &UsearchBackend<'_>, set: &LandmarkSet, row: &[f32]) -> u32 {
        let mut q = vec![0.0; set.stride()];
        set.pad_into(row, &mut q);
        backend.nearest(&q, &CellContext::default())
    }

    #[test]
    fn extremes_one_landmark_duplicates_and_magnitudes() {
        // One landmark: every query answers it.
        let attrs = [1.0f32, 2.0, 3.0];
        let set = LandmarkSet::new(&attrs, 3, &[0]).unwrap();
        let b = UsearchBackend::build(&set, HnswParams::default()).unwrap();
        assert_eq!(answer(&b, &set, &[9.0, 9.0, 9.0]), 0);
        // Duplicate points and huge and tiny magnitudes (as far as squared distances stay
        // normal f32, which USearch computes them in): the answer is a landmark at the
        // query's own position, never past the end.
        for scale in [1e-15f32, 1.0, 1e15] {
            let rows: Vec<f32> = (0..64)
                .flat_map(|i| [(i / 2) as f32 * scale, 0.5 * scale])
                .collect();
            let ids: Vec<u32> = (0..64).collect();
            let set = LandmarkSet::new(&rows, 2, &ids).unwrap();
            let b = UsearchBackend::build(&set, HnswParams::default()).unwrap();
            for i in 0..64 {
                let l = answer(&b, &set, &rows[i * 2..i * 2 + 2]) as usize;
                assert!(l < 64);
                assert_eq!(rows[l * 2], rows[i * 2], "scale {scale}, query {i}");
            }
        }
    }
}
