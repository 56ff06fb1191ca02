//! The cell-list backend: the `cell` idea taken one step further. For every trilinear cell the
//! level maps precompute a short list of candidate landmarks — the nearest landmarks of the
//! 27 points of a 3 × 3 × 3 lattice over the cell (its 8 corners exactly, the 19 edge, face and
//! centre points by the `cell` search) — and a sample only measures its distance to its cell's
//! list (plus the previous sample's landmark on the ray). No graph search per sample: a few
//! distances instead of a few hundred, paid for once per level when the maps are built.
//!
//! A trilinear sample is a convex combination of its cell's corners, so its nearest landmark
//! is usually the nearest of some lattice point nearby; where it is not, the answer is the
//! best of the list, which the `--reference` agreement measures. Exact at voxel centres: a
//! corner's exact nearest landmark is always in the list, and a sample at that corner equals
//! the corner's attributes bit for bit.

use super::{
    interpolate, padded_len, seeded_search, sq_dist, CellBackend, CellContext, LandmarkGraph,
    LandmarkSet, MappingError, NearestLandmark, SampleGrid,
};
use crate::dr::Progress;
use rayon::prelude::*;

/// Per-cell candidate lists, indexed by the cell's lowest corner voxel.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CellLists {
    /// `offsets[v]..offsets[v + 1]` indexes the list of the cell whose lowest corner is `v`.
    pub offsets: Vec<u32>,
    /// Landmark ids, ascending within a list.
    pub ids: Vec<u32>,
}

impl CellLists {
    /// Builds the lists of every cell of `grid` over `attributes` (one row of `channels` per
    /// modelled voxel), answering the non-corner lattice points with `search` and the corners
    /// with `voxel_nearest` (one per row), reporting cells done to `progress` (one stage). In
    /// a masked volume only inside corners and lattice points in the foreground count; a
    /// cell with no corner inside has an empty list, and no sample asks for it.
    pub fn build(
        attributes: &[f32],
        channels: usize,
        grid: SampleGrid<'_>,
        voxel_nearest: &[u32],
        search: &CellBackend<'_>,
        progress: &dyn Progress,
    ) -> Result<Self, MappingError> {
        let dims = grid.cells.dims();
        let n: usize = dims.iter().product();
        let rows = voxel_nearest.len();
        if attributes.len() != rows * channels || (!grid.is_masked() && rows != n) {
            return Err(MappingError::LengthMismatch {
                what: "cell lists: voxels vs grid",
                expected: n,
                found: rows,
            });
        }
        let stride = padded_len(channels);
        progress.stage("per-cell candidate lists", n as u64);
        let [gx, gy, _] = dims;
        // Every voxel can be the lowest corner of a cell (cells at the far faces are the
        // clamped ones the renderer uses there too).
        let lists: Vec<Vec<u32>> = (0..n)
            .into_par_iter()
            .map_init(
                || vec![0f32; stride],
                |sample, v| {
                    let (x, y, z) = (v % gx, (v / gx) % gy, v / (gx * gy));
                    let base = grid.cells.context([x as f32, y as f32, z as f32]);
                    let mut list: Vec<u32> = base
                        .corners
                        .iter()
                        .filter_map(|&c| grid.row_of_voxel(c))
                        .map(|r| voxel_nearest[r as usize])
                        .collect();
                    if list.is_empty() {
                        progress.advance(1);
                        return list;
                    }
                    for k in 0..27 {
                        let f = [k % 3, (k / 3) % 3, k / 9].map(|i| i as f32 * 0.5);
                        if f.iter().all(|&t| t != 0.5) {
                            continue; // a corner: already exact
                        }
                        let p = [x as f32 + f[0], y as f32 + f[1], z as f32 + f[2]];
                        // Only points inside this cell (at the far faces the grid clamps)
                        // and in the foreground.
                        let Some(ctx) = grid.context(p).filter(|c| c.cell == base.cell) else {
                            continue;
                        };
                        interpolate(attributes, channels, &ctx, sample);
                        list.push(search.nearest(sample, &ctx));
                    }
                    list.sort_unstable();
                    list.dedup();
                    // A cell costs about twenty searches: one report each is cheap.
                    progress.advance(1);
                    list
                },
            )
            .collect();
        progress.finish();
        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0u32);
        let mut ids = Vec::with_capacity(lists.iter().map(Vec::len).sum());
        for l in lists {
            ids.extend_from_slice(&l);
            offsets.push(ids.len() as u32);
        }
        Ok(Self { offsets, ids })
    }

    /// Mean list length.
    pub fn mean_len(&self) -> f64 {
        self.ids.len() as f64 / (self.offsets.len().saturating_sub(1)).max(1) as f64
    }

    fn list(&self, cell: u32) -> &[u32] {
        let c = cell as usize;
        &self.ids[self.offsets[c] as usize..self.offsets[c + 1] as usize]
    }
}

/// Nearest landmark among the sample's cell list (and the previous sample's landmark),
/// optionally refined by a greedy descent on a landmark graph.
#[derive(Debug, Clone, Copy)]
pub struct CellListBackend<'a> {
    landmarks: &'a LandmarkSet,
    lists: &'a CellLists,
    descent: Option<(&'a LandmarkGraph, usize)>,
}

impl<'a> CellListBackend<'a> {
    /// The backend over `landmarks` with the lists `lists` (one per voxel of the grid).
    pub fn new(landmarks: &'a LandmarkSet, lists: &'a CellLists) -> Result<Self, MappingError> {
        if let Some(&bad) = lists.ids.iter().find(|&&l| l as usize >= landmarks.len()) {
            return Err(MappingError::IndexOutOfRange {
                what: "cell list landmark",
                index: bad as usize,
                len: landmarks.len(),
            });
        }
        Ok(Self {
            landmarks,
            lists,
            descent: None,
        })
    }

    /// The backend that, after measuring the list, runs the `cell` backend's best-first
    /// search on `graph` from it with a list of `beam` entries (1: move to a closer neighbour
    /// until none is closer). The list's best is usually next to the answer, so a short
    /// list reads a few graph rows per sample where `cell` reads eight or more.
    pub fn with_descent(self, graph: &'a LandmarkGraph, beam: usize) -> Result<Self, MappingError> {
        if graph.len() != self.landmarks.len() {
            return Err(MappingError::LengthMismatch {
                what: "landmark graph rows vs landmarks",
                expected: self.landmarks.len(),
                found: graph.len(),
            });
        }
        Ok(Self {
            descent: Some((graph, beam)),
            ..self
        })
    }

    #[inline(always)]
    fn best(&self, sample: &[f32], ctx: &CellContext, previous: Option<u32>) -> u32 {
        let list = self.lists.list(ctx.cell);
        if let Some((graph, beam)) = self.descent {
            let seeds = list.iter().copied().chain(previous);
            return seeded_search(self.landmarks, graph, sample, seeds, beam).unwrap_or(0);
        }
        let mut best = (f32::INFINITY, u32::MAX);
        let mut consider = |l: u32| {
            let d = sq_dist(self.landmarks.row(l as usize), sample);
            if (d, l) < best {
                best = (d, l);
            }
        };
        // The list's rows lie anywhere in a large level: ask for all before measuring any.
        if self.landmarks.outgrows_cache() {
            for &l in list {
                self.landmarks.prefetch_row(l as usize);
            }
        }
        for &l in list {
            consider(l);
        }
        if let Some(p) = previous.filter(|&p| (p as usize) < self.landmarks.len()) {
            consider(p);
        }
        if best.1 == u32::MAX {
            0
        } else {
            best.1
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn batch_avx2(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        previous: Option<u32>,
    ) {
        // The generic loop compiled for 256-bit lanes: identical arithmetic, so identical ids.
        self.batch_generic(samples, ctxs, out, previous)
    }

    #[inline(always)]
    fn batch_generic(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        mut previous: Option<u32>,
    ) {
        let stride = self.landmarks.stride();
        for ((s, ctx), o) in samples.chunks_exact(stride).zip(ctxs).zip(out.iter_mut()) {
            *o = self.best(s, ctx, previous);
            previous = Some(*o);
        }
    }
}

impl NearestLandmark for CellListBackend<'_> {
    fn name(&self) -> &'static str {
        "cell-list"
    }

    fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    fn channels(&self) -> usize {
        self.landmarks.channels()
    }

    fn cell_count(&self) -> Option<usize> {
        Some(self.lists.offsets.len().saturating_sub(1))
    }

    fn nearest(&self, sample: &[f32], ctx: &CellContext) -> u32 {
        self.best(sample, ctx, None)
    }

    fn nearest_batch(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        previous: Option<u32>,
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                unsafe { self.batch_avx2(samples, ctxs, out, previous) };
                return;
            }
        }
        self.batch_generic(samples, ctxs, out, previous)
    }
}
