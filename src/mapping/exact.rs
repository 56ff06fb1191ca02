//! The exact backend: brute force over all landmarks, the accuracy reference.

use super::{CellContext, LandmarkSet, NearestLandmark};

/// Brute-force nearest landmark over all L landmarks in blocks of eight (O(L·D) per sample).
#[derive(Debug, Clone, Copy)]
pub struct ExactBackend<'a> {
    landmarks: &'a LandmarkSet,
}

impl<'a> ExactBackend<'a> {
    /// The exact backend over `landmarks`.
    pub fn new(landmarks: &'a LandmarkSet) -> Self {
        Self { landmarks }
    }
}

impl NearestLandmark for ExactBackend<'_> {
    fn name(&self) -> &'static str {
        "exact"
    }

    fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    fn channels(&self) -> usize {
        self.landmarks.channels()
    }

    fn nearest(&self, sample: &[f32], _ctx: &CellContext) -> u32 {
        self.landmarks.nearest(sample).0
    }
}
