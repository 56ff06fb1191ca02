//! Level maps: which landmark stands for each voxel at the selected level, and the nearest-neighbour backends of the full-data renderer.
//!
//! [`LandmarkSet`] holds the landmarks' attribute rows in the two layouts the searches want
//! (row-major for single distances, blocks of eight landmarks for brute-force scans), padded
//! to a multiple of eight channels so that every distance is a run of 8-lane chunks.
//! [`LevelMaps`] holds the per-voxel maps of one level (nearest landmark, max-influence
//! landmark) and the landmark kNN graph. Three [`NearestLandmark`] backends answer the
//! full-data renderer's query "which landmark is this sample?": [`ExactBackend`] (the accuracy
//! reference), [`HnswBackend`] and [`CellBackend`].
//!
//! Every backend and map computes squared distances with the same arithmetic
//! ([`sq_dist`]: eight partial sums over the channels, channel `c` going to sum `c mod 8`,
//! combined in a fixed tree) and breaks ties towards the lower landmark index, so their answers
//! can be compared bit for bit.

mod brute;
pub mod cache;
mod cell;
mod cell_exact;
mod cell_list;
mod error;
mod exact;
mod graph;
mod hnsw;
mod listed;
pub use listed::{lists_pay, two_hops_pay, LISTED_FROM, TWO_HOPS_FROM};
mod maps;
mod positions;
mod tree;
mod usearch;

pub use brute::{cell_centre_map, nearest_landmark_map};
pub use cell::{seeded_search, CellBackend, CellParams, SearchCost, MAX_BEAM};
pub use cell_exact::{CellExactBackend, CellExactParams, CellExactSets, FlatCellSets, SetLengths};
pub use cell_list::{CellListBackend, CellLists};
pub use error::MappingError;
pub use exact::ExactBackend;
pub use graph::LandmarkGraph;
pub use hnsw::{HnswBackend, HnswParams};
pub use maps::{
    chain_levels, every_nth_voxel, max_influence_map, GraphSource, LevelMaps, MapScope, MapSearch,
    MapSearchParams, MapSeconds, MapVerification, DEFAULT_GRAPH_K, DEFAULT_SEARCH_CANDIDATES,
    DEFAULT_SEARCH_K, EXACT_MAP_PAIRS, FALLBACK_EXACT_PAIRS, GRAPH_FROM_LANDMARKS,
    MAP_CELL_CENTRE_BEAM, MAP_REFINE_BEAM, MAP_SEARCH_BEAM, MAP_SEARCH_K, MAP_VERIFY_SAMPLE,
};
pub use positions::{voxel_positions, weighted_positions, PositionRule};
pub use tree::{LandmarkTree, TreeBackend, TreeClasses, TreeScan};
pub use usearch::UsearchBackend;

use crate::volume::{Foreground, Volume};

/// Lanes of every distance chunk.
pub const LANES: usize = 8;

/// `channels` rounded up to a multiple of [`LANES`]: the length of every padded attribute row
/// and of every sample handed to a backend.
pub fn padded_len(channels: usize) -> usize {
    channels.div_ceil(LANES) * LANES
}

/// The fixed combination of the eight partial sums: both distance kernels end with it, so
/// that they agree to the bit.
#[inline(always)]
fn reduce8(a: [f32; 8]) -> f32 {
    ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]))
}

/// Writes padded `row` into lane `lane` of the block that starts `block` (layout
/// `block[channel][lane]`, as [`block_distances`] reads it).
#[inline]
fn put_lane(block: &mut [[f32; LANES]], lane: usize, row: &[f32]) {
    for (chunk, &x) in block.iter_mut().zip(row) {
        chunk[lane] = x;
    }
}

/// Squared Euclidean distance between two padded rows (same length, a multiple of
/// [`LANES`]); channel `c` accumulates into partial sum `c mod 8`.
#[inline(always)]
pub fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    for (x, y) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        // As arrays, so that the compiler sees whole 8-lane vectors without bounds checks.
        let x: &[f32; LANES] = x.try_into().unwrap_or(&[0.0; LANES]);
        let y: &[f32; LANES] = y.try_into().unwrap_or(&[0.0; LANES]);
        for j in 0..LANES {
            let d = x[j] - y[j];
            acc[j] += d * d;
        }
    }
    reduce8(acc)
}

/// `acc[lane] += (x[lane] − q)²` for all eight lanes.
#[inline(always)]
fn add_sq(acc: &mut [f32; LANES], x: &[f32; LANES], q: f32) {
    for lane in 0..LANES {
        let d = x[lane] - q;
        acc[lane] += d * d;
    }
}

/// `a + b` lane by lane.
#[inline(always)]
fn add8(a: [f32; LANES], b: [f32; LANES]) -> [f32; LANES] {
    std::array::from_fn(|lane| a[lane] + b[lane])
}

/// The squared distances from padded `q` to the eight landmarks of one block (layout
/// `block[channel][lane]`); lane by lane the same arithmetic as [`sq_dist`]. The eight
/// partial sums are separate variables so that they stay in vector registers.
#[inline(always)]
fn block_distances(block: &[[f32; LANES]], q: &[f32]) -> [f32; LANES] {
    let z = [0.0f32; LANES];
    let (mut a0, mut a1, mut a2, mut a3, mut a4, mut a5, mut a6, mut a7) = (z, z, z, z, z, z, z, z);
    for (xs, qs) in block.chunks_exact(LANES).zip(q.chunks_exact(LANES)) {
        add_sq(&mut a0, &xs[0], qs[0]);
        add_sq(&mut a1, &xs[1], qs[1]);
        add_sq(&mut a2, &xs[2], qs[2]);
        add_sq(&mut a3, &xs[3], qs[3]);
        add_sq(&mut a4, &xs[4], qs[4]);
        add_sq(&mut a5, &xs[5], qs[5]);
        add_sq(&mut a6, &xs[6], qs[6]);
        add_sq(&mut a7, &xs[7], qs[7]);
    }
    // `reduce8` lane by lane, as whole-vector adds.
    add8(
        add8(add8(a0, a4), add8(a1, a5)),
        add8(add8(a2, a6), add8(a3, a7)),
    )
}

/// Offers block `b`'s eight distances `d` to `best` (distance, landmark). Lanes in index
/// order with a strict comparison keep the lower index on ties.
#[inline(always)]
fn offer_block(best: &mut (f32, u32), b: usize, d: [f32; LANES]) {
    for (lane, &dl) in d.iter().enumerate() {
        if dl < best.0 {
            *best = (dl, (b * LANES + lane) as u32);
        }
    }
}

/// Row bytes above which searches prefetch candidate rows: a core's share of L2 is 1–2 MB,
/// and below this the rows stay in cache, where batching only adds work.
pub const PREFETCH_ABOVE_BYTES: usize = 1 << 20;

/// Queries per scan of [`LandmarkSet::nearest_of_many`]: their rows (4 KB at 32 channels) stay
/// in L1 while a block of landmarks is measured against each.
pub const NEAREST_BATCH: usize = 32;

/// The attribute rows of one level's landmarks.
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkSet {
    channels: usize,
    stride: usize,
    original_voxel: Vec<u32>,
    /// L × stride, zero-padded.
    rows: Vec<f32>,
    /// ⌈L/8⌉ × stride chunks of eight lanes; lanes past L are +∞ so they are never nearest.
    blocks: Vec<[f32; LANES]>,
}

impl LandmarkSet {
    /// The landmarks whose own voxels are `original_voxel`, reading their attributes from the
    /// N × `channels` voxel-major block `attributes`.
    pub fn new(
        attributes: &[f32],
        channels: usize,
        original_voxel: &[u32],
    ) -> Result<Self, MappingError> {
        if original_voxel.is_empty() {
            return Err(MappingError::NoLandmarks);
        }
        if channels == 0 || !attributes.len().is_multiple_of(channels) {
            return Err(MappingError::LengthMismatch {
                what: "attribute block vs channel count",
                expected: channels,
                found: attributes.len(),
            });
        }
        let voxels = attributes.len() / channels;
        let stride = padded_len(channels);
        let mut rows = vec![0.0f32; original_voxel.len() * stride];
        for (row, &v) in rows.chunks_exact_mut(stride).zip(original_voxel) {
            let v = v as usize;
            if v >= voxels {
                return Err(MappingError::IndexOutOfRange {
                    what: "landmark voxel",
                    index: v,
                    len: voxels,
                });
            }
            row[..channels].copy_from_slice(&attributes[v * channels..(v + 1) * channels]);
        }
        let nblocks = original_voxel.len().div_ceil(LANES);
        let mut blocks = vec![[f32::INFINITY; LANES]; nblocks * stride];
        for (l, row) in rows.chunks_exact(stride).enumerate() {
            put_lane(&mut blocks[l / LANES * stride..], l % LANES, row);
        }
        Ok(Self {
            channels,
            stride,
            original_voxel: original_voxel.to_vec(),
            rows,
            blocks,
        })
    }

    /// [`Self::new`] over a volume's attributes.
    pub fn from_volume(volume: &Volume, original_voxel: &[u32]) -> Result<Self, MappingError> {
        Self::new(
            volume.attributes_slice(),
            volume.channel_count(),
            original_voxel,
        )
    }

    /// Number of landmarks L.
    pub fn len(&self) -> usize {
        self.original_voxel.len()
    }

    /// Always false: a set has at least one landmark.
    pub fn is_empty(&self) -> bool {
        self.original_voxel.is_empty()
    }

    /// Attributes per landmark D.
    pub fn channels(&self) -> usize {
        self.channels
    }

    /// Length of a padded row, [`padded_len`]`(D)`.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Each landmark's own voxel.
    pub fn original_voxel(&self) -> &[u32] {
        &self.original_voxel
    }

    /// Landmark `l`'s padded attribute row.
    #[inline(always)]
    pub fn row(&self, l: usize) -> &[f32] {
        &self.rows[l * self.stride..(l + 1) * self.stride]
    }

    /// True when the rows outgrow a core's share of cache ([`PREFETCH_ABOVE_BYTES`]), so that
    /// searches over them prefetch candidate rows.
    #[inline(always)]
    pub(crate) fn outgrows_cache(&self) -> bool {
        self.rows.len() * std::mem::size_of::<f32>() > PREFETCH_ABOVE_BYTES
    }

    /// Hints the CPU to fetch landmark `l`'s row into cache (no effect on any result).
    #[inline(always)]
    pub(crate) fn prefetch_row(&self, l: usize) {
        crate::volume::prefetch::prefetch(&self.rows, l * self.stride, self.stride);
    }

    /// Copies the first D values of `sample` into `out` (length [`Self::stride`]) and zeroes
    /// the padding.
    pub fn pad_into(&self, sample: &[f32], out: &mut [f32]) {
        out[..self.channels].copy_from_slice(&sample[..self.channels]);
        out[self.channels..].iter_mut().for_each(|x| *x = 0.0);
    }

    /// The exact nearest landmark of padded `q` and its squared distance (ties: lower index),
    /// by a brute-force scan in blocks of eight landmarks.
    pub fn nearest(&self, q: &[f32]) -> (u32, f32) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.nearest_avx2(q) };
            }
        }
        self.nearest_generic(q)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn nearest_avx2(&self, q: &[f32]) -> (u32, f32) {
        // The same code as the generic path, compiled for 256-bit lanes; the arithmetic (no
        // fused multiply-add) and therefore every result are identical.
        self.nearest_generic(q)
    }

    #[inline(always)]
    fn nearest_generic(&self, q: &[f32]) -> (u32, f32) {
        let mut best = (f32::INFINITY, u32::MAX);
        for (b, block) in self.blocks.chunks_exact(self.stride).enumerate() {
            offer_block(&mut best, b, block_distances(block, q));
        }
        if best.1 == u32::MAX {
            // Only when every distance is NaN or +∞ (a non-finite query): any answer is as
            // good as another, take the first.
            best = (f32::INFINITY, 0);
        }
        (best.1, best.0)
    }

    /// [`Self::nearest`] of each padded query of `queries` (rows of [`Self::stride`]), the
    /// same answers, in parallel. The landmarks are scanned once per batch of
    /// [`NEAREST_BATCH`] queries rather than once per query: past the cache a scan is bound by
    /// memory, and at the thesis size's level 1 (114 MB of landmark rows) the sampled checks
    /// of the level maps streamed the rows once for each of their thousands of voxels.
    pub fn nearest_of_many(&self, queries: &[f32]) -> Vec<u32> {
        use rayon::prelude::*;
        queries
            .par_chunks(NEAREST_BATCH * self.stride)
            .flat_map_iter(|batch| self.nearest_in_batches(batch))
            .collect()
    }

    /// [`Self::nearest_of_many`] on the calling thread.
    pub(crate) fn nearest_in_batches(&self, queries: &[f32]) -> Vec<u32> {
        queries
            .chunks(NEAREST_BATCH * self.stride)
            .flat_map(|batch| {
                #[cfg(target_arch = "x86_64")]
                {
                    if std::arch::is_x86_feature_detected!("avx2") {
                        // SAFETY: the CPU supports AVX2, checked just above.
                        return unsafe { self.nearest_of_batch_avx2(batch) };
                    }
                }
                self.nearest_of_batch(batch)
            })
            .collect()
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn nearest_of_batch_avx2(&self, batch: &[f32]) -> Vec<u32> {
        // As `nearest_avx2`: the same arithmetic for wider lanes.
        self.nearest_of_batch(batch)
    }

    #[inline(always)]
    fn nearest_of_batch(&self, batch: &[f32]) -> Vec<u32> {
        let mut best = vec![(f32::INFINITY, u32::MAX); batch.len() / self.stride];
        for (b, block) in self.blocks.chunks_exact(self.stride).enumerate() {
            for (q, best) in batch.chunks_exact(self.stride).zip(best.iter_mut()) {
                // Per query exactly `nearest_generic`'s scan, block by block.
                offer_block(best, b, block_distances(block, q));
            }
        }
        // As `nearest_generic`: a query with no finite distance takes the first landmark.
        best.into_iter()
            .map(|(_, id)| if id == u32::MAX { 0 } else { id })
            .collect()
    }

    /// The `k` nearest landmarks of padded `q` other than `exclude`, nearest first (ties:
    /// lower index), by the same scan.
    pub fn k_nearest(&self, q: &[f32], k: usize, exclude: Option<u32>) -> Vec<u32> {
        if k == 0 {
            return Vec::new();
        }
        let mut top: Vec<(f32, u32)> = Vec::with_capacity(k + 1);
        for (b, block) in self.blocks.chunks_exact(self.stride).enumerate() {
            self.offer_top(&mut top, k, b, block_distances(block, q), exclude);
        }
        top.into_iter().map(|e| e.1).collect()
    }

    /// [`Self::k_nearest`] of each landmark in `of` (itself excluded), scanning the
    /// landmarks once per [`NEAREST_BATCH`] of them: the same answers for a fraction of the
    /// memory traffic.
    pub fn k_nearest_of_landmarks(&self, of: &[u32], k: usize) -> Vec<Vec<u32>> {
        use rayon::prelude::*;
        if k == 0 {
            return vec![Vec::new(); of.len()];
        }
        of.par_chunks(NEAREST_BATCH)
            .flat_map_iter(|batch| {
                let mut tops: Vec<Vec<(f32, u32)>> =
                    batch.iter().map(|_| Vec::with_capacity(k + 1)).collect();
                for (b, block) in self.blocks.chunks_exact(self.stride).enumerate() {
                    for (&l, top) in batch.iter().zip(tops.iter_mut()) {
                        let d = block_distances(block, self.row(l as usize));
                        self.offer_top(top, k, b, d, Some(l));
                    }
                }
                tops.into_iter()
                    .map(|top| top.into_iter().map(|e| e.1).collect::<Vec<u32>>())
            })
            .collect()
    }

    /// Offers block `b`'s distances `d` to `top` (at most `k`, sorted by (distance, index)).
    #[inline(always)]
    fn offer_top(
        &self,
        top: &mut Vec<(f32, u32)>,
        k: usize,
        b: usize,
        d: [f32; LANES],
        exclude: Option<u32>,
    ) {
        for (lane, &dl) in d.iter().enumerate() {
            let id = (b * LANES + lane) as u32;
            if id as usize >= self.len() || Some(id) == exclude {
                continue;
            }
            if top.len() == k && top.last().is_some_and(|&worst| (dl, id) >= worst) {
                continue;
            }
            let at = top.partition_point(|e| *e < (dl, id));
            top.insert(at, (dl, id));
            top.truncate(k);
        }
    }
}

/// The eight voxels around a ray sample and their trilinear weights: what a backend may use
/// besides the interpolated attributes.
///
/// Corner `c` (bit 0 = +x, bit 1 = +y, bit 2 = +z) is voxel `corners[c]`; weights are ≥ 0
/// and sum to 1. At the volume's faces (and for a one-voxel-thick axis) corners repeat.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CellContext {
    /// Attribute row of each corner: its voxel index, or its foreground row in a masked
    /// volume ([`SampleGrid`]).
    pub corners: [u32; 8],
    /// Trilinear weight of each corner.
    pub weights: [f32; 8],
    /// Grid voxel of the cell's lowest corner: the cell's index in per-cell maps.
    pub cell: u32,
}

/// The voxel grid in voxel coordinates (voxel `(x, y, z)`'s centre at `(x, y, z)`): the
/// trilinear cells the renderer samples and the per-cell maps are built on, in one place so
/// that both agree on corners and weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VoxelGrid {
    dims: [usize; 3],
    strides: [usize; 3],
}

impl VoxelGrid {
    /// The grid of a volume of `dims` voxels (each ≥ 1).
    pub fn new(dims: [usize; 3]) -> Self {
        let dims = dims.map(|d| d.max(1));
        Self {
            dims,
            strides: [1, dims[0], dims[0] * dims[1]],
        }
    }

    /// Grid size.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Corner voxels and trilinear weights at voxel-coordinate point `p`, clamp-to-edge: a
    /// point outside the centres' range takes the face's values, and an axis one voxel thick
    /// has both corners on its one voxel. At a voxel centre one weight is exactly 1.
    #[inline(always)]
    pub fn context(&self, p: [f32; 3]) -> CellContext {
        let mut base = 0usize;
        let mut off = [0usize; 3];
        let mut f = [0.0f32; 3];
        for a in 0..3 {
            let hi = self.dims[a] - 1;
            if hi == 0 {
                continue;
            }
            let x = p[a].clamp(0.0, hi as f32);
            let i = (x as usize).min(hi - 1);
            f[a] = x - i as f32;
            base += i * self.strides[a];
            off[a] = self.strides[a];
        }
        let wx = [1.0 - f[0], f[0]];
        let wy = [1.0 - f[1], f[1]];
        let wz = [1.0 - f[2], f[2]];
        let mut ctx = CellContext::default();
        for c in 0..8 {
            let (bx, by, bz) = (c & 1, (c >> 1) & 1, (c >> 2) & 1);
            ctx.corners[c] = (base + bx * off[0] + by * off[1] + bz * off[2]) as u32;
            ctx.weights[c] = wx[bx] * wy[by] * wz[bz];
        }
        ctx.cell = base as u32;
        ctx
    }

    /// The voxel whose centre is nearest to `p` (per-axis rounding, which is nearest in any
    /// axis-scaled metric, so anisotropic spacing changes nothing).
    #[inline(always)]
    pub fn nearest_voxel(&self, p: [f32; 3]) -> u32 {
        let mut v = 0usize;
        for ((&x, &dim), &stride) in p.iter().zip(&self.dims).zip(&self.strides) {
            let hi = dim - 1;
            v += ((x.clamp(0.0, hi as f32) + 0.5) as usize).min(hi) * stride;
        }
        v as u32
    }
}

/// The grid as the renderers and the per-cell maps sample it: [`VoxelGrid`]'s cells, with
/// corners translated to attribute rows when the volume is masked.
///
/// The rule for a masked volume: a sample whose nearest voxel is outside the mask is empty
/// space (no context). Otherwise it interpolates over its inside corners only, their
/// trilinear weights renormalised to sum to 1 (a convex combination of inside voxels, so at
/// a voxel centre it reproduces that voxel exactly); outside corners get weight 0 and the
/// nearest voxel's row, so that every corner names a valid row.
#[derive(Debug, Clone, Copy)]
pub struct SampleGrid<'a> {
    /// The cells.
    pub cells: VoxelGrid,
    rows: Option<&'a [u32]>,
}

impl<'a> SampleGrid<'a> {
    /// The grid of `volume` (its row table when masked).
    pub fn of(volume: &'a Volume) -> Self {
        Self {
            cells: VoxelGrid::new(volume.dims()),
            rows: volume.row_table(),
        }
    }

    /// Is the volume masked?
    pub fn is_masked(&self) -> bool {
        self.rows.is_some()
    }

    /// The row table of a masked volume: per grid voxel its attribute row, or
    /// [`Foreground::OUTSIDE`].
    pub fn rows(&self) -> Option<&'a [u32]> {
        self.rows
    }

    /// The context of a sample at voxel-coordinate point `p`, `None` in empty space.
    #[inline(always)]
    pub fn context(&self, p: [f32; 3]) -> Option<CellContext> {
        let ctx = self.cells.context(p);
        let Some(rows) = self.rows else {
            return Some(ctx);
        };
        let nearest = rows[self.cells.nearest_voxel(p) as usize];
        (nearest != Foreground::OUTSIDE).then(|| to_rows(ctx, rows, nearest))
    }

    /// The context of cell `ctx`'s centre for the per-cell maps: any inside corner counts
    /// (the centre is equidistant from all eight); `None` when every corner is outside.
    pub fn cell_centre(&self, ctx: CellContext) -> Option<CellContext> {
        let Some(rows) = self.rows else {
            return Some(ctx);
        };
        let inside = ctx
            .corners
            .iter()
            .map(|&v| rows[v as usize])
            .find(|&r| r != Foreground::OUTSIDE)?;
        Some(to_rows(ctx, rows, inside))
    }

    /// The attribute row of grid voxel `v`, `None` outside the mask.
    #[inline(always)]
    pub fn row_of_voxel(&self, v: u32) -> Option<u32> {
        match self.rows {
            None => Some(v),
            Some(rows) => Some(rows[v as usize]).filter(|&r| r != Foreground::OUTSIDE),
        }
    }

    /// The attribute row of the voxel nearest to `p`, `None` outside the mask.
    #[inline(always)]
    pub fn nearest_row(&self, p: [f32; 3]) -> Option<u32> {
        self.row_of_voxel(self.cells.nearest_voxel(p))
    }
}

/// `ctx`'s corners as rows through `rows`, outside corners at weight 0 on row `fallback`,
/// the rest renormalised.
#[inline(always)]
fn to_rows(mut ctx: CellContext, rows: &[u32], fallback: u32) -> CellContext {
    let mut total = 0.0f32;
    for (c, w) in ctx.corners.iter_mut().zip(&mut ctx.weights) {
        let r = rows[*c as usize];
        if r == Foreground::OUTSIDE {
            *c = fallback;
            *w = 0.0;
        } else {
            *c = r;
            total += *w;
        }
    }
    if total > 0.0 && total != 1.0 {
        for w in &mut ctx.weights {
            *w /= total;
        }
    }
    ctx
}

/// Σ wᵢ · row(cornerᵢ) over the corners of `ctx` with non-zero weight, from the N × `channels`
/// block `attrs` into `out[..channels]`. A weight of exactly 1 at a voxel centre reproduces
/// that voxel's attributes bit for bit.
#[inline(always)]
pub fn interpolate(attrs: &[f32], channels: usize, ctx: &CellContext, out: &mut [f32]) {
    let out = &mut out[..channels];
    out.fill(0.0);
    for (&c, &w) in ctx.corners.iter().zip(&ctx.weights) {
        if w != 0.0 {
            let at = c as usize * channels;
            for (o, &a) in out.iter_mut().zip(&attrs[at..at + channels]) {
                *o += w * a;
            }
        }
    }
}

/// A nearest-landmark search for the full-data renderer.
///
/// `sample` is the interpolated attribute vector padded with zeros to
/// [`padded_len`]`(D)`; `ctx` names the voxels it was interpolated from. A backend that can
/// answer from `ctx` alone says so through [`Self::needs_sample`], and the renderer then skips
/// the interpolation and passes an unspecified `sample`.
pub trait NearestLandmark: Send + Sync {
    /// Short name for reports (`exact`, `hnsw`, `cell`).
    fn name(&self) -> &'static str;

    /// Number of landmarks; every answer is below it.
    fn landmark_count(&self) -> usize;

    /// Attributes per voxel the backend was built for.
    fn channels(&self) -> usize;

    /// Voxels of the volume the backend's per-voxel maps index, when it has any (the renderer
    /// refuses a volume of another size).
    fn voxel_count(&self) -> Option<usize> {
        None
    }

    /// Cells of the grid the backend's per-cell maps index (one per grid voxel), when it has
    /// any (the renderer refuses a grid of another size).
    fn cell_count(&self) -> Option<usize> {
        None
    }

    /// A set of landmarks that holds the nearest landmark of every sample the renderer can
    /// take in `cell` (its lowest corner's grid voxel), when the backend knows one: the
    /// renderer then skips the cell's samples when no landmark of the set shows under the
    /// transfer function (full-data empty-space skipping). `None`: no such set, no skipping.
    fn cell_candidates(&self, cell: u32) -> Option<&[u32]> {
        let _ = cell;
        None
    }

    /// Whether [`Self::cell_candidates`] can answer at all.
    fn has_cell_candidates(&self) -> bool {
        false
    }

    /// The landmarks and ball tree the renderer may settle whole cells with
    /// ([`LandmarkTree::settles`]: every sample of the cell has its exact answer in one class
    /// of identically coloured landmarks), when the backend offers them.
    fn settling_tree(&self) -> Option<(&LandmarkSet, &LandmarkTree)> {
        None
    }

    /// Whether [`Self::nearest`] reads `sample` for this cell.
    fn needs_sample(&self, ctx: &CellContext) -> bool {
        let _ = ctx;
        true
    }

    /// The landmark of one sample.
    fn nearest(&self, sample: &[f32], ctx: &CellContext) -> u32;

    /// The landmarks of a batch of consecutive samples along one ray: `samples` holds
    /// `ctxs.len()` padded samples back to back, and `previous` is the landmark of the ray's
    /// sample just before the batch, if any (a backend may use it as a starting point). One
    /// dynamic call per batch instead of per sample; backends override it to compile their
    /// inner loop once for the batch.
    fn nearest_batch(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        previous: Option<u32>,
    ) {
        let _ = previous;
        let stride = padded_len(self.channels());
        for ((s, ctx), o) in samples.chunks_exact(stride).zip(ctxs).zip(out.iter_mut()) {
            *o = self.nearest(s, ctx);
        }
    }
}

/// A borrowed backend is a backend: factories hand out boxes that may borrow an index
/// they keep.
impl<T: NearestLandmark + ?Sized> NearestLandmark for &T {
    fn name(&self) -> &'static str {
        (**self).name()
    }

    fn landmark_count(&self) -> usize {
        (**self).landmark_count()
    }

    fn channels(&self) -> usize {
        (**self).channels()
    }

    fn voxel_count(&self) -> Option<usize> {
        (**self).voxel_count()
    }

    fn cell_count(&self) -> Option<usize> {
        (**self).cell_count()
    }

    fn needs_sample(&self, ctx: &CellContext) -> bool {
        (**self).needs_sample(ctx)
    }

    fn cell_candidates(&self, cell: u32) -> Option<&[u32]> {
        (**self).cell_candidates(cell)
    }

    fn has_cell_candidates(&self) -> bool {
        (**self).has_cell_candidates()
    }

    fn settling_tree(&self) -> Option<(&LandmarkSet, &LandmarkTree)> {
        (**self).settling_tree()
    }

    fn nearest(&self, sample: &[f32], ctx: &CellContext) -> u32 {
        (**self).nearest(sample, ctx)
    }

    fn nearest_batch(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        previous: Option<u32>,
    ) {
        (**self).nearest_batch(samples, ctxs, out, previous)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_scan_agrees_with_single_distances_to_the_bit() {
        let d = 13;
        let n = 37;
        let attrs: Vec<f32> = (0..n * d)
            .map(|i| ((i * 7919 % 1000) as f32 / 997.0).sin())
            .collect();
        let ids: Vec<u32> = (0..n as u32).step_by(2).collect();
        let set = LandmarkSet::new(&attrs, d, &ids).unwrap();
        assert_eq!(set.stride(), 16);
        let mut q = vec![0.0; set.stride()];
        for v in 0..n {
            set.pad_into(&attrs[v * d..(v + 1) * d], &mut q);
            let (l, dist) = set.nearest(&q);
            let brute = (0..set.len())
                .map(|l| (sq_dist(set.row(l), &q), l as u32))
                .fold((f32::INFINITY, 0), |a, b| if b < a { b } else { a });
            assert_eq!((dist.to_bits(), l), (brute.0.to_bits(), brute.1));
            let knn = set.k_nearest(&q, 3, Some(l));
            assert_eq!(knn.len(), 3);
            assert!(!knn.contains(&l));
        }
        assert!(LandmarkSet::new(&attrs, d, &[]).is_err());
        assert!(LandmarkSet::new(&attrs, d, &[n as u32]).is_err());
    }

    /// Batched brute force answers every query as one query at a time does: ties (duplicate
    /// landmarks and queries), a partial last batch, non-finite queries, none at all.
    #[test]
    fn batched_brute_force_is_one_query_at_a_time() {
        let d = 5;
        let n = 3 * NEAREST_BATCH + 7;
        let mut attrs: Vec<f32> = (0..n * d)
            .map(|i| ((i * 7919 % 1000) as f32 / 997.0).cos())
            .collect();
        // Rows 1 and 2 repeat row 0, so landmarks 0, 1 and 2 tie.
        let (first, rest) = attrs.split_at_mut(d);
        rest[..d].copy_from_slice(first);
        rest[d..2 * d].copy_from_slice(first);
        let ids: Vec<u32> = (0..n as u32).step_by(3).chain([1, 2]).collect();
        let set = LandmarkSet::new(&attrs, d, &ids).unwrap();
        let mut queries = vec![0.0f32; n * set.stride()];
        for (v, q) in queries.chunks_exact_mut(set.stride()).enumerate() {
            set.pad_into(&attrs[v * d..(v + 1) * d], q);
        }
        queries[set.stride()] = f32::NAN;
        queries[2 * set.stride() + 1] = f32::INFINITY;
        let one: Vec<u32> = queries
            .chunks_exact(set.stride())
            .map(|q| set.nearest(q).0)
            .collect();
        assert_eq!(set.nearest_of_many(&queries), one);
        assert_eq!(one[0], 0, "ties go to the lower index");
        assert_eq!(one[1], 0, "a non-finite query takes the first landmark");
        assert!(set.nearest_of_many(&[]).is_empty());
    }

    #[test]
    fn batched_k_nearest_is_one_landmark_at_a_time() {
        let d = 3;
        let n = 2 * NEAREST_BATCH + 5;
        let mut attrs: Vec<f32> = (0..n * d)
            .map(|i| ((i * 104_729 % 977) as f32 / 331.0).sin())
            .collect();
        // Row 1 repeats row 0: landmarks 0 and 1 tie for each other and for the rest.
        let (first, rest) = attrs.split_at_mut(d);
        rest[..d].copy_from_slice(first);
        let ids: Vec<u32> = (0..n as u32).collect();
        let set = LandmarkSet::new(&attrs, d, &ids).unwrap();
        let of: Vec<u32> = (0..n as u32).rev().step_by(2).chain([0, 1]).collect();
        for k in [0, 1, 7, n - 1, n + 3] {
            let batched = set.k_nearest_of_landmarks(&of, k);
            assert_eq!(batched.len(), of.len());
            for (&l, got) in of.iter().zip(&batched) {
                assert_eq!(
                    *got,
                    set.k_nearest(set.row(l as usize), k, Some(l)),
                    "k {k}"
                );
                assert!(!got.contains(&l), "a landmark is not its own neighbour");
            }
        }
        assert_eq!(set.k_nearest_of_landmarks(&[0], 1), vec![vec![1]]);
    }
}
