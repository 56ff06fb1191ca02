//! The cell-exact backend: per trilinear cell, a candidate set that provably holds the exact
//! nearest landmark of every sample the renderer can take in that cell, so that a sample
//! scans only its cell's set and still gets the exact backend's answer, bit for bit.
//!
//! # Why the set is complete
//!
//! A trilinear sample `x` is a convex combination of its cell's corner rows `v₁…v_k` (the
//! inside corners of a masked volume, their weights renormalised), so `x` lies in their
//! convex hull `H`. Let `l*` be the nearest landmark of `x` and `m` any landmark.
//!
//! 1. **Corner test.** `f(y) = |y − m|² − |y − l*|² = 2y·(l* − m) + |m|² − |l*|²` is linear
//!    in `y`, and `f(x) ≥ 0` because `l*` is at least as near to `x` as `m`. A linear function
//!    takes its largest value over a convex hull at a vertex, so some corner `vᵢ` has
//!    `f(vᵢ) ≥ 0`: `|vᵢ − l*| ≤ |vᵢ − m|`. Hence for every reference landmark `m`, `l*` is at
//!    least as near as `m` to one of the corners. The set keeps the landmarks that pass this
//!    for every reference of the cell: the corners' nearest landmarks and the cell centre's
//!    (any landmarks would do; near ones make the test tight).
//! 2. **Ball test** (the cheap first filter). With `c` the corners' mean and
//!    `r = maxᵢ |vᵢ − c|`, the ball `B(c, r)` holds every corner and so all of `H`. Then
//!    `|c − l*| ≤ |c − x| + |x − l*| ≤ r + |x − m| ≤ r + (r + |c − m|)`, so
//!    `|c − l*| ≤ d + 2r` with `d = min |c − m|` over the references.
//!
//! # Rounding
//!
//! The renderer's sample is the f32 interpolation `x̃`, within `δ` of a true hull point `x`
//! (each component is a sum of at most eight products with weights that sum to 1 within a
//! few ulps: `|x̃ − x| ≤ 34u·max‖vᵢ‖`, `u = 2⁻²⁴`; the sets use `δ = 128u·max‖vᵢ‖`), and its
//! distances are f32 sums over D channels, relatively within `γ ≈ D·u`. So `l*` (the
//! computed nearest) only satisfies `|x̃ − l*|² ≤ (1 + 3γ)|x̃ − m|²`, and then
//! `f(x) ≥ −3γ(δ + Aₘ)² − 2δ|l* − m|`, with `Aₘ = maxⱼ |vⱼ − m|` and
//! `|l* − m| ≤ |vᵢ − l*| + |vᵢ − m|`. The tests below add exactly these slacks, with
//! `ε = max(10⁻⁴, 8D·u)` in place of `3γ` and an extra `ε` of the compared squares for the
//! set builder's own rounding; the builder works in f64, so no distance overflows there even
//! when f32 distances do. Slack only adds candidates, never removes the answer. The sample's
//! scan then orders by (f32 distance, index) with the same arithmetic as the exact backend
//! ([`super::sq_dist`]), so ties resolve the same way.
//!
//! # Cost
//!
//! A set costs one scan of all landmarks at the centre (f32, eight at a time) plus the
//! corner test for those inside the ball. The sets are built lazily, the first time a ray
//! reaches the cell, and kept for every later frame of the level ([`CellExactSets`]).
//! Inside a noisy class in many channels the true set is long: in high dimension the corners
//! of one cell are nearly as far from many landmarks of their class as from their own
//! nearest, and the corner test keeps all those ([`CellExactSets::length_stats`] measures
//! it).

use super::{
    block_distances, interpolate, padded_len, sq_dist, CellContext, LandmarkSet, MappingError,
    NearestLandmark, SampleGrid, LANES,
};
use crate::dr::Progress;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

/// Half an f32 ulp at 1 (the unit roundoff).
const UNIT_ROUNDOFF: f64 = f32::EPSILON as f64 / 2.0;

/// Per-cell candidate sets of one level, built on first use and kept.
pub struct CellExactSets {
    sets: Vec<OnceLock<Box<[u32]>>>,
    build_nanos: AtomicU64,
    params: CellExactParams,
    /// Sets given by [`Self::with_built`] (a store), not built here.
    given: usize,
}

impl std::fmt::Debug for CellExactSets {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CellExactSets")
            .field("cells", &self.sets.len())
            .field("built", &self.built())
            .finish()
    }
}

/// Lengths of the sets built so far.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SetLengths {
    /// Sets built (cells some ray reached).
    pub built: usize,
    /// Mean length.
    pub mean: f64,
    /// 99th percentile of the length.
    pub p99: usize,
    /// Longest set.
    pub max: usize,
    /// CPU seconds spent building them, summed over threads.
    pub build_cpu_seconds: f64,
}

impl CellExactSets {
    /// Empty sets for a grid of `cells` cells (one per grid voxel).
    pub fn new(cells: usize) -> Self {
        Self::with_params(cells, CellExactParams::default())
    }

    /// [`Self::new`] with the builder's effort `params`.
    pub fn with_params(cells: usize, params: CellExactParams) -> Self {
        Self {
            sets: (0..cells).map(|_| OnceLock::new()).collect(),
            build_nanos: AtomicU64::new(0),
            params,
            given: 0,
        }
    }

    /// Sets for a grid of `cells` cells built with `params`, those of `built` (cell, set)
    /// already there, as a store gives them back. Fails on a cell out of range or given
    /// twice, or a set that is not strictly ascending; the sets' completeness is the
    /// caller's to vouch for (the store's key names the data, maps and parameters).
    pub fn with_built(
        cells: usize,
        params: CellExactParams,
        built: impl IntoIterator<Item = (u32, Box<[u32]>)>,
    ) -> Result<Self, MappingError> {
        let mut sets = Self::with_params(cells, params);
        for (cell, set) in built {
            let slot = sets
                .sets
                .get(cell as usize)
                .ok_or(MappingError::IndexOutOfRange {
                    what: "cell-exact set's cell",
                    index: cell as usize,
                    len: cells,
                })?;
            if !set.windows(2).all(|w| w[0] < w[1]) {
                return Err(MappingError::BadCellSets(format!(
                    "the cell-exact set of cell {cell} is not strictly ascending"
                )));
            }
            slot.set(set).map_err(|_| {
                MappingError::BadCellSets(format!(
                    "the cell-exact set of cell {cell} is given twice"
                ))
            })?;
            sets.given += 1;
        }
        Ok(sets)
    }

    /// The builder's parameters.
    pub fn params(&self) -> CellExactParams {
        self.params
    }

    /// Sets given by [`Self::with_built`] rather than built here.
    pub fn given(&self) -> usize {
        self.given
    }

    /// The sets built or given so far, by ascending cell.
    pub fn built_sets(&self) -> impl Iterator<Item = (u32, &[u32])> {
        self.sets
            .iter()
            .enumerate()
            .filter_map(|(c, s)| s.get().map(|set| (c as u32, &set[..])))
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.sets.len()
    }

    /// Sets built so far.
    pub fn built(&self) -> usize {
        self.sets.iter().filter(|s| s.get().is_some()).count()
    }

    /// How many of the sets built so far hold a landmark that `visible` (per landmark) marks:
    /// the skipping verdicts of every built cell under one TF, which is what a TF edit must
    /// recompute where verdicts are kept between frames. An index past `visible` counts as
    /// hidden.
    pub fn showing(&self, visible: &[bool]) -> usize {
        use rayon::prelude::*;
        self.sets
            .par_iter()
            .filter_map(|s| s.get())
            .filter(|set| {
                set.iter()
                    .any(|&l| visible.get(l as usize).copied().unwrap_or(false))
            })
            .count()
    }

    /// The length distribution of the sets built so far.
    pub fn length_stats(&self) -> SetLengths {
        let mut lens: Vec<usize> = self
            .sets
            .iter()
            .filter_map(|s| s.get())
            .map(|s| s.len())
            .collect();
        lens.sort_unstable();
        let built = lens.len();
        let mean = lens.iter().sum::<usize>() as f64 / built.max(1) as f64;
        let p99 = if built == 0 {
            0
        } else {
            lens[((built - 1) as f64 * 0.99).round() as usize]
        };
        SetLengths {
            built,
            mean,
            p99,
            max: lens.last().copied().unwrap_or(0),
            build_cpu_seconds: self.build_nanos.load(Ordering::Relaxed) as f64 * 1e-9,
        }
    }
}

/// Most entries of a [`FlatCellSets`]: its offsets are u32, and the shader steps 16 entries
/// past the last.
pub const MAX_FLAT_ENTRIES: usize = u32::MAX as usize - 16;

/// Every cell's candidate set in one flat table, the form the GPU renderer scans: cell `c`'s
/// set is `ids[offsets[c]..offsets[c + 1]]`, ascending, as [`CellExactBackend::set`] gives it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FlatCellSets {
    /// Per cell its first entry, then one past the last cell's last (cells + 1 values).
    pub offsets: Vec<u32>,
    /// The sets' landmarks, cell after cell.
    pub ids: Vec<u32>,
}

impl FlatCellSets {
    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Cell `cell`'s set.
    pub fn set(&self, cell: usize) -> &[u32] {
        &self.ids[self.offsets[cell] as usize..self.offsets[cell + 1] as usize]
    }

    /// The skipping bounds under one TF, one bit per cell, 32 a word (bit `c % 32` of word
    /// `c / 32`): set where the cell's set holds a landmark that `visible` marks, the only
    /// cells where a sample can take a colour, since each sample's nearest landmark is in its
    /// cell's set. An index past `visible` counts as hidden. This is all a TF edit recomputes.
    pub fn showing_words(&self, visible: &[bool]) -> Vec<u32> {
        use rayon::prelude::*;
        let cells = self.cells();
        (0..cells.div_ceil(32))
            .into_par_iter()
            .map(|w| {
                (0..32)
                    .filter(|b| {
                        let c = w * 32 + b;
                        c < cells
                            && self
                                .set(c)
                                .iter()
                                .any(|&l| visible.get(l as usize).copied().unwrap_or(false))
                    })
                    .fold(0u32, |word, b| word | (1 << b))
            })
            .collect()
    }

    /// Bytes of the two arrays.
    pub fn bytes(&self) -> u64 {
        4 * (self.offsets.len() + self.ids.len()) as u64
    }
}

/// The exact nearest landmark of every sample from its cell's candidate set.
#[derive(Debug, Clone, Copy)]
pub struct CellExactBackend<'a> {
    landmarks: &'a LandmarkSet,
    attributes: &'a [f32],
    grid: SampleGrid<'a>,
    voxel_nearest: &'a [u32],
    cell_nearest: &'a [u32],
    sets: &'a CellExactSets,
    /// Whether the renderer may skip cells by their sets ([`NearestLandmark::cell_candidates`]).
    skip_empty: bool,
}

impl<'a> CellExactBackend<'a> {
    /// The backend over `landmarks`, reading corner rows from `attributes` (one row of the
    /// landmarks' channel count per modelled voxel) on `grid`, with the per-voxel and per-cell
    /// nearest landmarks of the level maps as references (any landmarks keep the sets
    /// complete; near ones keep them short) and `sets` to fill.
    pub fn new(
        landmarks: &'a LandmarkSet,
        attributes: &'a [f32],
        grid: SampleGrid<'a>,
        voxel_nearest: &'a [u32],
        cell_nearest: &'a [u32],
        sets: &'a CellExactSets,
    ) -> Result<Self, MappingError> {
        let rows = voxel_nearest.len();
        let cells: usize = grid.cells.dims().iter().product();
        if attributes.len() != rows * landmarks.channels() {
            return Err(MappingError::LengthMismatch {
                what: "cell-exact: attribute rows vs per-voxel nearest landmarks",
                expected: rows * landmarks.channels(),
                found: attributes.len(),
            });
        }
        if sets.cells() != cells {
            return Err(MappingError::LengthMismatch {
                what: "cell-exact: candidate sets vs grid cells",
                expected: cells,
                found: sets.cells(),
            });
        }
        if let Some(&bad) = voxel_nearest
            .iter()
            .chain(cell_nearest)
            .find(|&&n| n as usize >= landmarks.len())
        {
            return Err(MappingError::IndexOutOfRange {
                what: "cell-exact reference landmark",
                index: bad as usize,
                len: landmarks.len(),
            });
        }
        Ok(Self {
            landmarks,
            attributes,
            grid,
            voxel_nearest,
            cell_nearest,
            sets,
            skip_empty: true,
        })
    }

    /// The backend with full-data empty-space skipping on (the default) or off: a cell whose
    /// candidate set holds no landmark visible under the TF is transparent for every sample,
    /// because the set holds each sample's exact nearest landmark. Off, every sample is
    /// searched (for timing the skipping against it).
    pub fn with_skipping(mut self, on: bool) -> Self {
        self.skip_empty = on;
        self
    }

    /// The candidate set of `cell` (built now if no ray reached it before).
    pub fn set(&self, cell: u32) -> &'a [u32] {
        self.sets.sets[cell as usize].get_or_init(|| {
            let clock = std::time::Instant::now();
            let set = self.build_set(cell);
            self.sets
                .build_nanos
                .fetch_add(clock.elapsed().as_nanos() as u64, Ordering::Relaxed);
            set
        })
    }

    /// Builds the set of every cell that has none yet (in parallel, reporting to `progress`)
    /// and flattens all of them, for a renderer that cannot build sets as its rays go (the
    /// GPU's). Fails as soon as the table would hold more than `max_entries` entries (at most
    /// [`MAX_FLAT_ENTRIES`]): first from an estimate over a strided sample of 1,024 cells,
    /// within seconds, then from the running total. The sets built before the failure stay.
    pub fn flatten_all(
        &self,
        max_entries: usize,
        progress: &dyn Progress,
    ) -> Result<FlatCellSets, MappingError> {
        use rayon::prelude::*;
        use std::sync::atomic::AtomicUsize;
        let cells = self.sets.cells();
        let limit = max_entries.min(MAX_FLAT_ENTRIES);
        let sample: Vec<u32> = (0..cells as u32).step_by((cells / 1024).max(1)).collect();
        let sampled: usize = sample.par_iter().map(|&c| self.set(c).len()).sum();
        let estimate = sampled as f64 / sample.len().max(1) as f64 * cells as f64;
        if estimate > limit as f64 {
            return Err(MappingError::TableTooLarge {
                what: "cell-exact candidate sets, estimated from 1,024 cells",
                entries: estimate as usize,
                limit,
            });
        }
        progress.stage("cell-exact candidate sets", cells as u64);
        // Chunks of cells so that progress is reported a few thousand times, not per cell.
        const CHUNK: usize = 256;
        let total = AtomicUsize::new(0);
        (0..cells.div_ceil(CHUNK))
            .into_par_iter()
            .for_each(|chunk| {
                let end = ((chunk + 1) * CHUNK).min(cells);
                if total.load(Ordering::Relaxed) <= limit {
                    let len: usize = (chunk * CHUNK..end).map(|c| self.set(c as u32).len()).sum();
                    total.fetch_add(len, Ordering::Relaxed);
                }
                progress.advance((end - chunk * CHUNK) as u64);
            });
        progress.finish();
        let total = total.into_inner();
        if total > limit {
            return Err(MappingError::TableTooLarge {
                what: "cell-exact candidate sets (stopped there)",
                entries: total,
                limit,
            });
        }
        let mut offsets = Vec::with_capacity(cells + 1);
        let mut ids = Vec::with_capacity(total);
        offsets.push(0);
        for c in 0..cells {
            ids.extend_from_slice(self.set(c as u32));
            offsets.push(ids.len() as u32);
        }
        Ok(FlatCellSets { offsets, ids })
    }

    /// The inside corner rows of `cell`, distinct, ascending; none for a cell on a far face
    /// (index n − 1 of an axis of n > 1 voxels), which no sample is in: the sample's cell is
    /// its lowest corner, at most n − 2 ([`crate::mapping::VoxelGrid::context`]).
    fn corner_rows(&self, cell: u32) -> Vec<u32> {
        let dims = self.grid.cells.dims();
        let [gx, gy, _] = dims;
        let c = cell as usize;
        let at = [c % gx, (c / gx) % gy, c / (gx * gy)];
        if at.iter().zip(dims).any(|(&i, n)| n > 1 && i == n - 1) {
            return Vec::new();
        }
        let p = at.map(|i| i as f32);
        let ctx = self.grid.cells.context(p);
        let mut rows: Vec<u32> = ctx
            .corners
            .iter()
            .filter_map(|&v| self.grid.row_of_voxel(v))
            .collect();
        rows.sort_unstable();
        rows.dedup();
        rows
    }

    fn build_set(&self, cell: u32) -> Box<[u32]> {
        let rows = self.corner_rows(cell);
        if rows.is_empty() {
            return Box::new([]);
        }
        let d = self.landmarks.channels();
        let stride = self.landmarks.stride();
        let corners: Vec<Vec<f64>> = rows
            .iter()
            .map(|&r| {
                let at = r as usize * d;
                self.attributes[at..at + d]
                    .iter()
                    .map(|&x| x as f64)
                    .collect()
            })
            .collect();
        let mut refs: Vec<u32> = rows
            .iter()
            .map(|&r| self.voxel_nearest[r as usize])
            .chain(self.cell_nearest.get(cell as usize).copied())
            .collect();
        refs.sort_unstable();
        refs.dedup();
        let landmark = |l: u32| &self.landmarks.row(l as usize)[..d];
        let padded: Vec<Vec<f32>> = rows
            .iter()
            .map(|&r| {
                let mut row = vec![0.0f32; stride];
                let at = r as usize * d;
                row[..d].copy_from_slice(&self.attributes[at..at + d]);
                row
            })
            .collect();
        // Distances from the corners to landmark l: f32 (8 lanes, within ε), f64 where f32
        // overflows.
        let corner_distances = |l: u32| -> [f64; 8] {
            let row = self.landmarks.row(l as usize);
            let mut di = [0.0f64; 8];
            for ((o, v32), v) in di.iter_mut().zip(&padded).zip(&corners) {
                let sq = sq_dist(v32, row);
                *o = if sq.is_finite() {
                    (sq as f64).sqrt()
                } else {
                    dist64(v, &row[..d])
                };
            }
            di
        };
        let k = corners.len() as f64;
        let centre: Vec<f64> = (0..d)
            .map(|j| corners.iter().map(|v| v[j]).sum::<f64>() / k)
            .collect();
        let radius = corners
            .iter()
            .map(|v| dist64_64(v, &centre))
            .fold(0.0, f64::max);
        let to_centre = refs
            .iter()
            .map(|&m| dist64(&centre, landmark(m)))
            .fold(f64::INFINITY, f64::min);
        let norm = corners
            .iter()
            .map(|v| v.iter().map(|x| x * x).sum::<f64>().sqrt())
            .fold(0.0, f64::max);
        let slack = Slack {
            delta: 128.0 * UNIT_ROUNDOFF * norm,
            eps: (1e-4f64).max(8.0 * d as f64 * UNIT_ROUNDOFF),
        };
        // The ball test's bound, loosened for rounding and compared with the f32 scan's
        // squared distances (themselves within ε).
        let bound = (to_centre + 2.0 * radius + 2.0 * slack.delta) * (1.0 + slack.eps);
        let bound_sq = bound * bound * (1.0 + slack.eps);
        let CellExactParams {
            refine_rounds,
            max_references,
            certificate_iterations: iterations,
        } = self.sets.params;
        let first = References::new(&corners, refs.iter().map(|&m| landmark(m)));
        let mut centre32 = vec![0.0f32; stride];
        for (o, &c) in centre32.iter_mut().zip(&centre) {
            *o = c as f32;
        }
        let total = self.landmarks.len();
        // (centre distance, landmark, distances to the corners) of the survivors.
        let mut kept: Vec<(f32, u32, [f64; 8])> = Vec::new();
        for (b, block) in self.landmarks.blocks.chunks_exact(stride).enumerate() {
            let dists = block_distances(block, &centre32);
            for (lane, &dl) in dists.iter().enumerate() {
                let l = b * LANES + lane;
                // A non-finite f32 distance (overflow) says nothing: the f64 test decides.
                if l >= total || (dl.is_finite() && dl as f64 > bound_sq) {
                    continue;
                }
                let di = corner_distances(l as u32);
                if !first.exclude(&di[..corners.len()], slack, iterations) {
                    kept.push((dl, l as u32, di));
                }
            }
        }
        // Every landmark is a valid reference: the survivors nearest the centre, which win
        // inside the hull where the corners' references do not, exclude most of the rest.
        for _ in 0..refine_rounds {
            if kept.len() <= 1 {
                break;
            }
            let mut by_centre: Vec<usize> = (0..kept.len()).collect();
            by_centre.sort_by(|&x, &y| {
                kept[x]
                    .0
                    .total_cmp(&kept[y].0)
                    .then(kept[x].1.cmp(&kept[y].1))
            });
            by_centre.truncate(max_references);
            let refs = References::new(&corners, by_centre.iter().map(|&x| landmark(kept[x].1)));
            let before = kept.len();
            kept.retain(|(_, _, di)| !refs.exclude(&di[..corners.len()], slack, iterations));
            if kept.len() == before {
                break;
            }
        }
        // A sample's f32 distance to a landmark is at most its farthest corner's (the norm is
        // convex), plus rounding. When every survivor has a corner this far, every distance a
        // sample measures may overflow, and then the scan answers landmark 0 as the exact
        // backend does: 0 joins the set, so that it answers so from the set and the
        // renderer's empty-space test sees it. Otherwise the set's own best is finite.
        let overflow_from = (f32::MAX as f64 / 2.0).sqrt();
        let may_overflow = kept
            .iter()
            .all(|(_, _, di)| di[..corners.len()].iter().any(|&x| x >= overflow_from));
        let mut set: Vec<u32> = kept.into_iter().map(|(_, l, _)| l).collect();
        if may_overflow && !set.contains(&0) && total > 0 {
            set.push(0);
        }
        set.sort_unstable();
        set.into_boxed_slice()
    }

    #[inline(always)]
    fn best(&self, sample: &[f32], ctx: &CellContext) -> u32 {
        let set = self.set(ctx.cell);
        if let [only] = set {
            return *only;
        }
        // The exact backend's rule: ascending index, strictly smaller distance wins, so the
        // lower index keeps a tie and a non-finite distance never wins.
        let mut best = (f32::INFINITY, u32::MAX);
        if self.landmarks.outgrows_cache() {
            for &l in set {
                self.landmarks.prefetch_row(l as usize);
            }
        }
        for &l in set {
            let dl = sq_dist(self.landmarks.row(l as usize), sample);
            if dl < best.0 {
                best = (dl, l);
            }
        }
        if best.1 == u32::MAX {
            0
        } else {
            best.1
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
            *o = self.best(s, ctx);
        }
    }

    /// The answer for one context, interpolating the sample itself (for tests and tools that
    /// hold contexts rather than samples).
    pub fn nearest_at(&self, ctx: &CellContext) -> u32 {
        let mut sample = vec![0.0f32; padded_len(self.landmarks.channels())];
        interpolate(self.attributes, self.landmarks.channels(), ctx, &mut sample);
        self.best(&sample, ctx)
    }
}

/// How hard the set builder works to shorten the sets (never affecting their completeness).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CellExactParams {
    /// Passes that use the builder's own survivors as references.
    pub refine_rounds: usize,
    /// Most references of one refinement pass (the survivors nearest the cell's centre).
    pub max_references: usize,
    /// Most simplex pivots of the certificate search ([`References::exclude`]); 0 tries
    /// single references only.
    pub certificate_iterations: usize,
}

impl Default for CellExactParams {
    fn default() -> Self {
        // The certificate search and refinement passes shorten the sets (by 1.6x and 2.4x on
        // the 24³ phantom) but cost 3x and 11x the build, and a one-frame render is dominated
        // by the build (benches/results/2026-12-17-cell-exact).
        Self {
            refine_rounds: 0,
            max_references: 48,
            certificate_iterations: 0,
        }
    }
}

/// Rounding allowances of the set tests (module documentation, "Rounding").
#[derive(Debug, Clone, Copy)]
struct Slack {
    /// Bound on the distance of the renderer's f32 sample from the true hull point.
    delta: f64,
    /// Relative error allowed for every squared distance.
    eps: f64,
}

/// Reference landmarks of one cell: their squared distances to the cell's corners.
struct References {
    /// `sq[m][i] = |vᵢ − m|²`.
    sq: Vec<Vec<f64>>,
    /// `dist[m][i] = |vᵢ − m|`.
    dist: Vec<Vec<f64>>,
    /// `span[m] = maxᵢ |vᵢ − m|`.
    span: Vec<f64>,
}

impl References {
    fn new<'r>(corners: &[Vec<f64>], refs: impl Iterator<Item = &'r [f32]>) -> Self {
        let dist: Vec<Vec<f64>> = refs
            .map(|m| corners.iter().map(|v| dist64(v, m)).collect())
            .collect();
        Self {
            sq: dist
                .iter()
                .map(|am| am.iter().map(|a| a * a).collect())
                .collect(),
            span: dist
                .iter()
                .map(|am| am.iter().copied().fold(0.0, f64::max))
                .collect(),
            dist,
        }
    }

    /// Whether a landmark at distances `di` from the corners is provably never the nearest
    /// in the hull.
    ///
    /// For weights λ ≥ 0 over the references, `Σ λₘ(|y − l|² − |y − m|²)` is linear in `y`;
    /// if it exceeds the rounding allowance at every corner, it does so on the whole hull,
    /// so at every hull point some reference is nearer than `l`. Any λ is a valid
    /// certificate, and the best is the optimal strategy of a small matrix game, found by the
    /// simplex method; the certificate is checked on the matrix itself, so the solver's
    /// rounding cannot drop an answer. A single reference (λ one-hot) is the corner test of
    /// the module documentation.
    fn exclude(&self, di: &[f64], slack: Slack, iterations: usize) -> bool {
        let k = di.len();
        // h[m][i]: the margin by which reference m beats l at corner i, less the allowance.
        let margins = |m: usize| -> [f64; 8] {
            let (am, span) = (&self.sq[m], self.span[m]);
            let mut near = f64::INFINITY;
            let mut big = 0.0f64;
            for ((&dl, &a2), &a) in di.iter().zip(am).zip(&self.dist[m]) {
                near = near.min(dl + a);
                big = big.max(dl * dl + a2);
            }
            let allowance = slack.eps * (slack.delta + span).powi(2)
                + 2.0 * slack.delta * near
                + slack.eps * big;
            let mut row = [f64::INFINITY; 8];
            for ((o, &dl), &a2) in row.iter_mut().zip(di).zip(am) {
                *o = dl * dl - a2 - allowance;
            }
            row
        };
        // One reference alone excludes l, or some corner where l is within the allowance of
        // every reference makes exclusion impossible (no λ helps there).
        let mut open = [true; 8];
        for m in 0..self.sq.len() {
            let row = margins(m);
            if row[..k].iter().all(|&x| x > 0.0) {
                return true;
            }
            for (o, &x) in open.iter_mut().zip(&row[..k]) {
                *o &= x <= 0.0;
            }
        }
        if open[..k].iter().any(|&o| o) {
            return false;
        }
        let h: Vec<Vec<f64>> = (0..self.sq.len())
            .map(|m| margins(m)[..k].to_vec())
            .collect();
        if iterations == 0 {
            return false;
        }
        // The matrix game's optimal λ (rows maximise min over corners), from the simplex
        // method on the shifted, all-positive matrix; then checked on h itself.
        let shift = 1.0 - h.iter().flatten().fold(0.0f64, |s, &x| s.min(x));
        let positive: Vec<Vec<f64>> = h
            .iter()
            .map(|row| row.iter().map(|&x| x + shift).collect())
            .collect();
        let Some(lambda) = game_strategy(&positive, iterations) else {
            return false;
        };
        (0..k).all(|i| {
            lambda
                .iter()
                .zip(&h)
                .map(|(w, row)| w * row[i])
                .sum::<f64>()
                > 0.0
        })
    }
}

/// An optimal strategy of the row player (who maximises) of the matrix game `a`, every entry
/// positive, by the simplex method on `max Σy s.t. a·y ≤ 1, y ≥ 0` (its dual values, scaled
/// to sum to 1), with at most `pivots` pivots. `None` when it does not finish.
fn game_strategy(a: &[Vec<f64>], pivots: usize) -> Option<Vec<f64>> {
    let rows = a.len();
    let cols = a.first()?.len();
    let width = cols + rows + 1;
    let rhs = width - 1;
    let mut t = vec![0.0f64; (rows + 1) * width];
    for (m, row) in a.iter().enumerate() {
        t[m * width..m * width + cols].copy_from_slice(row);
        t[m * width + cols + m] = 1.0;
        t[m * width + rhs] = 1.0;
    }
    let obj = rows * width;
    t[obj..obj + cols].iter_mut().for_each(|x| *x = -1.0);
    let mut done = false;
    for _ in 0..pivots {
        // Entering: the most negative reduced cost.
        let (enter, &cost) = t[obj..obj + cols + rows]
            .iter()
            .enumerate()
            .min_by(|x, y| x.1.total_cmp(y.1))?;
        if cost >= -1e-12 {
            done = true;
            break;
        }
        let mut leave = None;
        let mut ratio = f64::INFINITY;
        for m in 0..rows {
            let p = t[m * width + enter];
            if p > 1e-12 && t[m * width + rhs] / p < ratio {
                ratio = t[m * width + rhs] / p;
                leave = Some(m);
            }
        }
        let r = leave?;
        let p = t[r * width + enter];
        for x in &mut t[r * width..(r + 1) * width] {
            *x /= p;
        }
        let pivot_row: Vec<f64> = t[r * width..(r + 1) * width].to_vec();
        for m in 0..=rows {
            if m == r {
                continue;
            }
            let f = t[m * width + enter];
            if f != 0.0 {
                for (x, &y) in t[m * width..(m + 1) * width].iter_mut().zip(&pivot_row) {
                    *x -= f * y;
                }
            }
        }
    }
    if !done {
        return None;
    }
    let x: Vec<f64> = (0..rows).map(|m| t[obj + cols + m].max(0.0)).collect();
    let total: f64 = x.iter().sum();
    (total > 0.0).then(|| x.iter().map(|v| v / total).collect())
}

/// Euclidean distance between an f64 row and an f32 row (the first `v.len()` values).
fn dist64(v: &[f64], w: &[f32]) -> f64 {
    v.iter()
        .zip(w)
        .map(|(&x, &y)| (x - y as f64) * (x - y as f64))
        .sum::<f64>()
        .sqrt()
}

fn dist64_64(v: &[f64], w: &[f64]) -> f64 {
    v.iter()
        .zip(w)
        .map(|(&x, &y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

impl NearestLandmark for CellExactBackend<'_> {
    fn name(&self) -> &'static str {
        "cell-exact"
    }

    fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    fn channels(&self) -> usize {
        self.landmarks.channels()
    }

    fn cell_count(&self) -> Option<usize> {
        Some(self.sets.cells())
    }

    fn needs_sample(&self, ctx: &CellContext) -> bool {
        self.set(ctx.cell).len() != 1
    }

    fn cell_candidates(&self, cell: u32) -> Option<&[u32]> {
        self.skip_empty.then(|| self.set(cell))
    }

    fn has_cell_candidates(&self) -> bool {
        self.skip_empty
    }

    fn nearest(&self, sample: &[f32], ctx: &CellContext) -> u32 {
        self.best(sample, ctx)
    }

    fn nearest_batch(
        &self,
        samples: &[f32],
        ctxs: &[CellContext],
        out: &mut [u32],
        _previous: Option<u32>,
    ) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mapping::{nearest_landmark_map, VoxelGrid};
    use rand::{Rng, SeedableRng};

    /// Agreement with the exact scan on random samples of every cell of a `dims` grid whose
    /// voxel rows are `attrs`, with landmarks `ids`; returns the mean set length.
    fn check_exact(dims: [usize; 3], attrs: &[f32], d: usize, ids: &[u32], samples: usize) -> f64 {
        let landmarks = LandmarkSet::new(attrs, d, ids).unwrap();
        let cells = VoxelGrid::new(dims);
        let grid = SampleGrid { cells, rows: None };
        let voxel_nearest = nearest_landmark_map(attrs, &landmarks);
        // The references are any landmarks: without the cell centres' the sets only grow.
        let cell_nearest: Vec<u32> = Vec::new();
        let sets = CellExactSets::new(dims.iter().product());
        let backend = CellExactBackend::new(
            &landmarks,
            attrs,
            grid,
            &voxel_nearest,
            &cell_nearest,
            &sets,
        )
        .unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let mut sample = vec![0.0f32; landmarks.stride()];
        for s in 0..samples {
            let p = [0, 1, 2].map(|a| rng.random::<f32>() * (dims[a] as f32 - 1.0));
            // Also voxel centres and cell faces, where ties sit.
            let p = match s % 4 {
                0 => p.map(f32::round),
                1 => [p[0].round(), p[1], p[2]],
                _ => p,
            };
            let ctx = cells.context(p);
            interpolate(attrs, d, &ctx, &mut sample);
            let exact = landmarks.nearest(&sample).0;
            assert_eq!(backend.nearest(&sample, &ctx), exact, "sample {s} at {p:?}");
            assert!(backend.set(ctx.cell).contains(&exact));
        }
        sets.length_stats().mean
    }

    fn noisy(n: usize, d: usize, classes: usize, seed: u64, scale: f32, offset: f32) -> Vec<f32> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let centres: Vec<f32> = (0..classes * d).map(|_| rng.random::<f32>()).collect();
        (0..n)
            .flat_map(|v| {
                let c = (v / 7) % classes;
                let noise: Vec<f32> = (0..d).map(|_| rng.random::<f32>() * 0.3).collect();
                (0..d)
                    .map(|j| offset + scale * (centres[c * d + j] + noise[j]))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    #[test]
    fn showing_counts_the_built_sets_that_hold_a_visible_landmark() {
        let dims = [6, 5, 4];
        let n = dims.iter().product::<usize>();
        let d = 3;
        let attrs = noisy(n, d, 3, 11, 1.0, 0.0);
        let ids: Vec<u32> = (0..n as u32).step_by(4).collect();
        let landmarks = LandmarkSet::new(&attrs, d, &ids).unwrap();
        let cells = VoxelGrid::new(dims);
        let grid = SampleGrid { cells, rows: None };
        let voxel_nearest = nearest_landmark_map(&attrs, &landmarks);
        let sets = CellExactSets::new(n);
        let backend =
            CellExactBackend::new(&landmarks, &attrs, grid, &voxel_nearest, &[], &sets).unwrap();
        let none = vec![false; ids.len()];
        assert_eq!(sets.showing(&vec![true; ids.len()]), 0, "nothing built yet");
        let built: Vec<u32> = (0..n as u32).step_by(3).collect();
        for &c in &built {
            backend.set(c);
        }
        // Far-face cells hold no sample, so their sets are empty and show nothing.
        let non_empty = built
            .iter()
            .filter(|&&c| !backend.set(c).is_empty())
            .count();
        assert!(non_empty > 0 && non_empty < built.len());
        assert_eq!(sets.showing(&vec![true; ids.len()]), non_empty);
        assert_eq!(sets.showing(&none), 0);
        // An index past the table counts as hidden.
        assert_eq!(sets.showing(&[]), 0);
        for l in [0, ids.len() / 2, ids.len() - 1] {
            let mut one = none.clone();
            one[l] = true;
            let naive = built
                .iter()
                .filter(|&&c| backend.set(c).contains(&(l as u32)))
                .count();
            assert_eq!(sets.showing(&one), naive, "landmark {l}");
        }
    }

    #[test]
    fn the_flat_table_holds_every_cells_set_and_its_bits_say_which_show() {
        let dims = [7, 5, 3];
        let n = dims.iter().product::<usize>();
        let d = 4;
        let attrs = noisy(n, d, 3, 5, 1.0, 0.0);
        let ids: Vec<u32> = (0..n as u32).step_by(6).collect();
        let landmarks = LandmarkSet::new(&attrs, d, &ids).unwrap();
        let grid = SampleGrid {
            cells: VoxelGrid::new(dims),
            rows: None,
        };
        let voxel_nearest = nearest_landmark_map(&attrs, &landmarks);
        let sets = CellExactSets::new(n);
        let backend =
            CellExactBackend::new(&landmarks, &attrs, grid, &voxel_nearest, &[], &sets).unwrap();
        // One set built before, as a ray would have: it is kept, not rebuilt differently.
        let early = backend.set(9).to_vec();
        let flat = backend
            .flatten_all(usize::MAX, &crate::dr::NoProgress)
            .unwrap();
        assert_eq!(flat.cells(), n);
        assert_eq!(sets.built(), n);
        assert_eq!(flat.set(9), &early[..]);
        for c in 0..n {
            assert_eq!(flat.set(c), backend.set(c as u32), "cell {c}");
        }
        assert_eq!(flat.bytes(), 4 * (n as u64 + 1 + flat.ids.len() as u64));
        let bit = |words: &[u32], c: usize| (words[c / 32] >> (c % 32)) & 1 == 1;
        let mut visible = vec![false; ids.len()];
        assert!(flat.showing_words(&visible).iter().all(|&w| w == 0));
        visible[ids.len() / 3] = true;
        let words = flat.showing_words(&visible);
        assert_eq!(words.len(), n.div_ceil(32));
        let showing = (0..n).filter(|&c| bit(&words, c)).count();
        assert_eq!(showing, sets.showing(&visible));
        for c in 0..n {
            assert_eq!(
                bit(&words, c),
                flat.set(c).contains(&(ids.len() as u32 / 3))
            );
        }
        // No bit past the last cell.
        assert_eq!(words[n / 32] >> (n % 32), 0);
        // Every landmark visible: every non-empty set shows.
        let all = flat.showing_words(&vec![true; ids.len()]);
        assert!((0..n).all(|c| bit(&all, c) != flat.set(c).is_empty()));
        // No sample is in a far-face cell (its cell is its lowest corner): those are empty,
        // the others are not.
        for c in 0..n {
            let at = [c % 7, (c / 7) % 5, c / 35];
            let far = at.iter().zip(dims).any(|(&i, d)| i == d - 1);
            assert_eq!(flat.set(c).is_empty(), far, "cell {c} at {at:?}");
        }
        // A table over the limit is refused (from the estimate: here every cell is sampled),
        // one at the limit is not.
        let total = flat.ids.len();
        let again = CellExactSets::new(n);
        let backend =
            CellExactBackend::new(&landmarks, &attrs, grid, &voxel_nearest, &[], &again).unwrap();
        let e = backend
            .flatten_all(total - 1, &crate::dr::NoProgress)
            .unwrap_err();
        assert!(
            matches!(e, MappingError::TableTooLarge { entries, .. } if entries == total),
            "{e}"
        );
        assert_eq!(
            backend.flatten_all(total, &crate::dr::NoProgress).unwrap(),
            flat
        );
    }

    #[test]
    fn given_sets_are_checked_and_counted_apart_from_built_ones() {
        let params = CellExactParams::default();
        let given = |sets: Vec<(u32, Vec<u32>)>| {
            CellExactSets::with_built(
                4,
                params,
                sets.into_iter().map(|(c, s)| (c, s.into_boxed_slice())),
            )
        };
        let sets = given(vec![(1, vec![0, 3]), (3, vec![2])]).unwrap();
        assert_eq!((sets.built(), sets.given(), sets.cells()), (2, 2, 4));
        let back: Vec<(u32, Vec<u32>)> = sets.built_sets().map(|(c, s)| (c, s.to_vec())).collect();
        assert_eq!(back, vec![(1, vec![0, 3]), (3, vec![2])]);
        assert_eq!(sets.length_stats().build_cpu_seconds, 0.0);
        for bad in [
            vec![(4, vec![0])],
            vec![(1, vec![0]), (1, vec![0])],
            vec![(0, vec![3, 1])],
            vec![(0, vec![1, 1])],
        ] {
            assert!(given(bad.clone()).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn every_sample_gets_the_exact_nearest_landmark() {
        let dims = [9, 8, 7];
        let n = dims.iter().product::<usize>();
        for d in [1, 3, 13] {
            let attrs = noisy(n, d, 4, d as u64, 1.0, 0.0);
            let ids: Vec<u32> = (0..n as u32).step_by(5).collect();
            let mean = check_exact(dims, &attrs, d, &ids, 4000);
            assert!(mean >= 1.0, "D {d}: mean set length {mean}");
        }
    }

    #[test]
    fn extremes_keep_the_sets_complete() {
        let dims = [6, 5, 4];
        let n = dims.iter().product::<usize>();
        let d = 5;
        // Huge and tiny magnitudes (at 1e20 most f32 distances overflow, and a sample whose
        // every distance does gets landmark 0, which its set must then hold), a large offset
        // (interpolation rounding dominates), and every voxel a landmark.
        for (scale, offset) in [(1e18f32, 0.0), (1e20, 0.0), (1e-18, 0.0), (1.0, 3e4)] {
            let attrs = noisy(n, d, 3, 11, scale, offset);
            let ids: Vec<u32> = (0..n as u32).collect();
            check_exact(dims, &attrs, d, &ids, 2000);
        }
        // Duplicates and constant channels: ties everywhere, the lower index must win.
        let attrs: Vec<f32> = (0..n * d)
            .map(|i| ((i / d) % 3) as f32 * (i % 2) as f32)
            .collect();
        let ids: Vec<u32> = (0..n as u32).rev().step_by(2).collect();
        check_exact(dims, &attrs, d, &ids, 2000);
        // One landmark: every set is that landmark alone.
        let attrs = noisy(n, d, 2, 3, 1.0, 0.0);
        assert_eq!(check_exact(dims, &attrs, d, &[17], 500), 1.0);
    }

    #[test]
    fn a_flat_axis_and_a_single_voxel_work() {
        for dims in [[7, 1, 5], [1, 1, 1]] {
            let n = dims.iter().product::<usize>();
            let attrs = noisy(n, 4, 2, 5, 1.0, 0.0);
            let ids: Vec<u32> = (0..n as u32).step_by(2).collect();
            check_exact(dims, &attrs, 4, &ids, 500);
        }
    }

    #[test]
    fn mismatched_inputs_are_refused() {
        let attrs = noisy(8, 2, 2, 1, 1.0, 0.0);
        let landmarks = LandmarkSet::new(&attrs, 2, &[0, 3]).unwrap();
        let grid = SampleGrid {
            cells: VoxelGrid::new([2, 2, 2]),
            rows: None,
        };
        let near = vec![0u32; 8];
        let sets = CellExactSets::new(8);
        assert!(CellExactBackend::new(&landmarks, &attrs[..6], grid, &near, &near, &sets).is_err());
        assert!(CellExactBackend::new(
            &landmarks,
            &attrs,
            grid,
            &near,
            &near,
            &CellExactSets::new(7)
        )
        .is_err());
        assert!(CellExactBackend::new(&landmarks, &attrs, grid, &near, &[5], &sets).is_err());
        assert!(CellExactBackend::new(&landmarks, &attrs, grid, &near, &near, &sets).is_ok());
    }
}
