//! Empty-space skipping in 2D-position mode: which trilinear cells can show anything under the
//! current transfer function, so that rays pass the others without interpolating or looking
//! the raster up.
//!
//! # Why skipping changes no pixel
//!
//! A position-mode sample in cell `c` interpolates the 2D positions of `c`'s corners (its
//! inside corners in a masked volume, weights renormalised), a convex combination, so it lies
//! in their bounding box `B(c)`; its colour is the raster texel (nearest) or the 2×2 texels
//! (bilinear) at that point, transparent outside the raster's box. The texel index along each
//! axis, `⌊(e − min) / size · texels⌋`, is monotone in `e`, so every texel a sample of `c` can
//! read lies in the index range of `B(c)` (one more each side for bilinear). If no texel of
//! that range has a non-zero opacity, every sample of `c` is transparent: `(0, 0, 0, 0)`
//! premultiplied, which front-to-back compositing adds as exactly nothing. Rounding: the f32
//! interpolation may leave the exact box by a few ulps, so the boxes are widened by
//! `64 ε · max|e|` before they are turned into texel ranges, and a sample within the raster
//! box's own rounding slack of it reads its edge texel ([`crate::tf::Bounds::snap`]), so a
//! box that near counts as touching it.
//!
//! # Cost
//!
//! [`PositionFootprints`] (per level, TF-independent): one pass over the cells, 8 bytes per
//! cell. [`Occupancy`] (per TF): a summed-area table of the raster's visible texels, then four
//! table reads per cell, one bit per cell and per brick of [`BRICK`]³ cells.

use super::RenderError;
use crate::mapping::SampleGrid;
use crate::tf::{Bounds, RasterFilter, TfRaster};
use crate::volume::mask::Foreground;
use rayon::prelude::*;

/// Cells per brick edge: rays jump over bricks none of whose cells is occupied.
pub const BRICK: usize = 8;

/// Per cell, the range of raster texels (nearest filter) its samples can read, for one
/// level's positions and one raster geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct PositionFootprints {
    /// Grid voxels per axis (the cells are indexed like them, by their lowest corner).
    dims: [usize; 3],
    /// Raster texels along x and y, and its box (min x, min y, max x, max y).
    raster: (usize, usize, [f32; 4]),
    /// Per cell: lowest and highest texel column and row, `[i0, j0, i1, j1]`; `i0 > i1` when
    /// no sample of the cell falls in the raster's box (or the cell has no inside corner).
    texels: Vec<[u16; 4]>,
}

/// A cell that no sample can colour.
const NOWHERE: [u16; 4] = [1, 1, 0, 0];

impl PositionFootprints {
    /// The footprints of `positions` (one per attribute row of `grid`'s volume) on the raster
    /// geometry of `raster`.
    pub fn new(
        grid: SampleGrid<'_>,
        positions: &[[f32; 2]],
        raster: &TfRaster,
    ) -> Result<Self, RenderError> {
        let dims = grid.cells.dims();
        let cells: usize = dims.iter().product();
        if raster.width > u16::MAX as usize || raster.height > u16::MAX as usize {
            return Err(RenderError::BadSettings(format!(
                "a raster of {}×{} texels is too large for empty-space skipping",
                raster.width, raster.height
            )));
        }
        let b = raster.bounds;
        let geometry = (
            raster.width,
            raster.height,
            [b.min[0], b.min[1], b.max[0], b.max[1]],
        );
        let rows = grid.rows();
        let texels = (0..cells)
            .into_par_iter()
            .map(|cell| {
                let [x, y, z] = [
                    cell % dims[0],
                    (cell / dims[0]) % dims[1],
                    cell / (dims[0] * dims[1]),
                ];
                let ctx = grid
                    .cells
                    .context([x as f32 + 0.5, y as f32 + 0.5, z as f32 + 0.5]);
                let mut lo = [f32::INFINITY; 2];
                let mut hi = [f32::NEG_INFINITY; 2];
                for &v in &ctx.corners {
                    let row = match rows {
                        Some(r) if r[v as usize] == Foreground::OUTSIDE => continue,
                        Some(r) => r[v as usize],
                        None => v,
                    };
                    let Some(p) = positions.get(row as usize) else {
                        continue;
                    };
                    for a in 0..2 {
                        lo[a] = lo[a].min(p[a]);
                        hi[a] = hi[a].max(p[a]);
                    }
                }
                texel_range(lo, hi, geometry)
            })
            .collect();
        Ok(Self {
            dims,
            raster: geometry,
            texels,
        })
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.texels.len()
    }

    /// Whether `raster` has the geometry these footprints were made for.
    pub fn fits(&self, raster: &TfRaster) -> bool {
        let b = raster.bounds;
        self.raster
            == (
                raster.width,
                raster.height,
                [b.min[0], b.min[1], b.max[0], b.max[1]],
            )
    }
}

/// The texel range of the box `lo..hi` (widened for rounding) on a raster of `width` ×
/// `height` texels over `bounds`, as [`TfRaster::taps`] indexes it.
fn texel_range(lo: [f32; 2], hi: [f32; 2], (w, h, b): (usize, usize, [f32; 4])) -> [u16; 4] {
    if !(lo[0] <= hi[0] && lo[1] <= hi[1]) {
        return NOWHERE;
    }
    let mut out = [0u16; 4];
    for (a, n) in [w, h].into_iter().enumerate() {
        let (min, max) = (b[a], b[a + 2]);
        let slack = 64.0 * f32::EPSILON * lo[a].abs().max(hi[a].abs()) + f32::MIN_POSITIVE;
        let (l, u) = (lo[a] - slack, hi[a] + slack);
        // Samples this close outside the raster's box read its edge texel (Bounds::snap).
        let edge = Bounds {
            min: [b[0], b[1]],
            max: [b[2], b[3]],
        }
        .rounding_slack()[a];
        if u < min - edge || l > max + edge {
            return NOWHERE;
        }
        let size = max - min;
        let index = |e: f32| ((e.clamp(min, max) - min) / size * n as f32) as usize;
        out[a] = index(l).min(n - 1) as u16;
        out[a + 2] = index(u).min(n - 1) as u16;
    }
    out
}

/// Which cells and bricks can show a sample under one raster's colours.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Occupancy {
    dims: [usize; 3],
    bricks: [usize; 3],
    cells: Vec<u64>,
    brick_bits: Vec<u64>,
}

impl Occupancy {
    /// The occupancy of `footprints` under `raster` sampled with `filter`: a cell is occupied
    /// when a texel its samples can read has a non-zero opacity.
    pub fn new(
        footprints: &PositionFootprints,
        raster: &TfRaster,
        filter: RasterFilter,
    ) -> Result<Self, RenderError> {
        if !footprints.fits(raster) {
            return Err(RenderError::BadSettings(
                "the raster's size or box differs from the one the skipping footprints were \
                 made for"
                    .into(),
            ));
        }
        let (w, h) = (raster.width, raster.height);
        // Summed-area table of visible texels, (w + 1) × (h + 1), zero first row and column.
        let mut sat = vec![0u32; (w + 1) * (h + 1)];
        for j in 0..h {
            let mut row = 0u32;
            for i in 0..w {
                row += u32::from(raster.texels[j * w + i][3] > 0.0);
                sat[(j + 1) * (w + 1) + i + 1] = sat[j * (w + 1) + i + 1] + row;
            }
        }
        let grow = u16::from(filter == RasterFilter::Bilinear);
        let any = |[i0, j0, i1, j1]: [u16; 4]| {
            if i0 > i1 || j0 > j1 {
                return false;
            }
            let (i0, j0) = (
                i0.saturating_sub(grow) as usize,
                j0.saturating_sub(grow) as usize,
            );
            let i1 = (i1 as usize + grow as usize).min(w - 1) + 1;
            let j1 = (j1 as usize + grow as usize).min(h - 1) + 1;
            let s = |i: usize, j: usize| sat[j * (w + 1) + i];
            s(i1, j1) + s(i0, j0) > s(i0, j1) + s(i1, j0)
        };
        let cells: Vec<u64> = footprints
            .texels
            .par_chunks(64)
            .map(|chunk| {
                chunk
                    .iter()
                    .enumerate()
                    .fold(0u64, |bits, (i, &r)| bits | (u64::from(any(r)) << i))
            })
            .collect();
        let dims = footprints.dims;
        let bricks = dims.map(|d| d.div_ceil(BRICK));
        let mut brick_bits = vec![0u64; bricks.iter().product::<usize>().div_ceil(64)];
        for (word, &bits) in cells.iter().enumerate() {
            let mut bits = bits;
            while bits != 0 {
                let cell = word * 64 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let [x, y, z] = [
                    cell % dims[0],
                    (cell / dims[0]) % dims[1],
                    cell / (dims[0] * dims[1]),
                ];
                let b = x / BRICK + bricks[0] * (y / BRICK + bricks[1] * (z / BRICK));
                brick_bits[b / 64] |= 1 << (b % 64);
            }
        }
        Ok(Self {
            dims,
            bricks,
            cells,
            brick_bits,
        })
    }

    /// Whether cell `cell` (its lowest corner's grid voxel) can show a sample.
    #[inline(always)]
    pub fn cell(&self, cell: u32) -> bool {
        let c = cell as usize;
        self.cells[c / 64] >> (c % 64) & 1 == 1
    }

    /// Whether the brick at brick coordinates `b` holds an occupied cell.
    #[inline(always)]
    pub fn brick(&self, b: [usize; 3]) -> bool {
        let i = b[0] + self.bricks[0] * (b[1] + self.bricks[1] * b[2]);
        self.brick_bits[i / 64] >> (i % 64) & 1 == 1
    }

    /// Grid voxels per axis.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The share of cells that are occupied.
    pub fn occupied_share(&self) -> f64 {
        let n: usize = self.dims.iter().product();
        let set: u32 = self.cells.iter().map(|w| w.count_ones()).sum();
        set as f64 / n.max(1) as f64
    }

    /// The share of bricks that are occupied.
    pub fn occupied_brick_share(&self) -> f64 {
        let n: usize = self.bricks.iter().product();
        let set: u32 = self.brick_bits.iter().map(|w| w.count_ones()).sum();
        set as f64 / n.max(1) as f64
    }

    /// The per-cell bits, 32 cells a word, as the GPU reads them.
    pub fn cell_words(&self) -> Vec<u32> {
        self.cells
            .iter()
            .flat_map(|&w| [w as u32, (w >> 32) as u32])
            .collect()
    }
}
