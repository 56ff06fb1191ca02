//! The cell backend: candidates from the precomputed nearest landmarks of the eight voxels
//! around the sample, refined by greedy descent on the landmark kNN graph.
//!
//! It needs no search structure, only a per-voxel landmark id, the landmark rows and the
//! landmark neighbour lists, which is why the GPU renderer can run it from three buffers. At a
//! voxel centre its answer is exact: the sample then equals that voxel's attributes, whose
//! exact nearest landmark is a candidate, and every comparison orders by (distance, index)
//! exactly as the exact backend does.
//!
//! The uniform-cell shortcut: a Voronoi cell of the landmarks is convex, and a trilinear
//! sample is a convex combination of the corners with non-zero weight, so when all those
//! corners share one nearest landmark the sample's nearest landmark is that one too, and
//! neither interpolation nor distances are needed. Only rounding at a Voronoi boundary (a tie
//! to within a few ulps) can make the exact backend disagree there; [`CellParams`] switches
//! the shortcut off for a search that always runs the descent.

use super::{sq_dist, CellContext, LandmarkGraph, LandmarkSet, MappingError, NearestLandmark};

/// Options of the cell backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CellParams {
    /// Answer uniform cells without interpolating (see the module documentation).
    pub uniform_shortcut: bool,
}

impl Default for CellParams {
    fn default() -> Self {
        Self {
            uniform_shortcut: true,
        }
    }
}

/// Nearest landmark by corner candidates and greedy descent on the landmark kNN graph.
#[derive(Debug, Clone, Copy)]
pub struct CellBackend<'a> {
    landmarks: &'a LandmarkSet,
    voxel_nearest: &'a [u32],
    graph: &'a LandmarkGraph,
    params: CellParams,
}

impl<'a> CellBackend<'a> {
    /// The backend over `landmarks`, the per-voxel nearest landmark `voxel_nearest` and the
    /// landmark graph `graph`, checking that they belong together.
    pub fn new(
        landmarks: &'a LandmarkSet,
        voxel_nearest: &'a [u32],
        graph: &'a LandmarkGraph,
        params: CellParams,
    ) -> Result<Self, MappingError> {
        let l = landmarks.len();
        if graph.len() != l {
            return Err(MappingError::LengthMismatch {
                what: "landmark graph rows vs landmarks",
                expected: l,
                found: graph.len(),
            });
        }
        if let Some(&bad) = voxel_nearest.iter().find(|&&n| n as usize >= l) {
            return Err(MappingError::IndexOutOfRange {
                what: "per-voxel nearest landmark",
                index: bad as usize,
                len: l,
            });
        }
        Ok(Self {
            landmarks,
            voxel_nearest,
            graph,
            params,
        })
    }

    /// The one nearest landmark shared by every corner with non-zero weight, if there is one.
    #[inline(always)]
    fn uniform(&self, ctx: &CellContext) -> Option<u32> {
        let mut id = u32::MAX;
        for (&c, &w) in ctx.corners.iter().zip(&ctx.weights) {
            if w > 0.0 {
                let n = self.voxel_nearest[c as usize];
                if id == u32::MAX {
                    id = n;
                } else if id != n {
                    return None;
                }
            }
        }
        (id != u32::MAX).then_some(id)
    }

    #[inline(always)]
    fn search(&self, sample: &[f32], ctx: &CellContext) -> u32 {
        if self.params.uniform_shortcut {
            if let Some(l) = self.uniform(ctx) {
                return l;
            }
        }
        let mut best = (f32::INFINITY, u32::MAX);
        let mut seen = [u32::MAX; 8];
        for (i, &c) in ctx.corners.iter().enumerate() {
            let cand = self.voxel_nearest[c as usize];
            // Neighbouring corners usually share candidates: measure each once.
            if seen[..i].contains(&cand) {
                continue;
            }
            seen[i] = cand;
            let d = (sq_dist(self.landmarks.row(cand as usize), sample), cand);
            if d < best {
                best = d;
            }
        }
        // Steepest descent: move to the closest neighbour while one is closer; (distance,
        // index) falls strictly at every move, so this ends.
        loop {
            let at = best.1;
            for &nb in self.graph.neighbours(at as usize) {
                let d = (sq_dist(self.landmarks.row(nb as usize), sample), nb);
                if d < best {
                    best = d;
                }
            }
            if best.1 == at {
                return at;
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn batch_avx2(&self, samples: &[f32], ctxs: &[CellContext], out: &mut [u32]) {
        // The generic loop compiled for 256-bit lanes: identical arithmetic, so identical ids.
        self.batch_generic(samples, ctxs, out)
    }

    #[inline(always)]
    fn batch_generic(&self, samples: &[f32], ctxs: &[CellContext], out: &mut [u32]) {
        let stride = self.landmarks.stride();
        for ((s, ctx), o) in samples.chunks_exact(stride).zip(ctxs).zip(out.iter_mut()) {
            *o = self.search(s, ctx);
        }
    }
}

impl NearestLandmark for CellBackend<'_> {
    fn name(&self) -> &'static str {
        "cell"
    }

    fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    fn channels(&self) -> usize {
        self.landmarks.channels()
    }

    fn voxel_count(&self) -> Option<usize> {
        Some(self.voxel_nearest.len())
    }

    fn needs_sample(&self, ctx: &CellContext) -> bool {
        !(self.params.uniform_shortcut && self.uniform(ctx).is_some())
    }

    fn nearest(&self, sample: &[f32], ctx: &CellContext) -> u32 {
        self.search(sample, ctx)
    }

    fn nearest_batch(&self, samples: &[f32], ctxs: &[CellContext], out: &mut [u32]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { self.batch_avx2(samples, ctxs, out) };
                return;
            }
        }
        self.batch_generic(samples, ctxs, out)
    }
}
