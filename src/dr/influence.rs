//! Influence of a level's landmarks on every voxel: the areas of influence chained down from
//! scale 1, with the threshold and fallbacks ManiVault uses.

use super::hsne::LandmarkLevel;
use super::progress::Progress;
use super::sparse::Csr;
use crate::volume::prefetch::prefetch;
use rayon::prelude::*;

/// Landmarks with at least this influence pass it on to the next scale (thesis: 0.05).
pub const DEFAULT_THRESHOLD: f32 = 0.05;

/// Per-voxel influence of the landmarks of one level.
#[derive(Debug, Clone, PartialEq)]
pub struct InfluenceMap {
    /// N × L, every non-empty row normalised to sum 1. An empty row means no walk from that
    /// voxel reached the level (see `fallback_voxels`).
    pub rows: Csr,
    /// Voxels whose chain came out empty even after lowering the threshold three times.
    pub fallback_voxels: Vec<u32>,
}

/// Chains the areas of influence of `levels[0..level]` (level ≥ 1) for every voxel.
pub fn influence_map(levels: &[LandmarkLevel], level: usize, threshold: f32) -> InfluenceMap {
    let rows: Vec<Vec<(u32, f32)>> = chained(levels, level, |s, v| {
        chain_one(levels, level, threshold, v, s)
    });
    let fallback_voxels = rows
        .iter()
        .enumerate()
        .filter(|(_, r)| r.is_empty())
        .map(|(v, _)| v as u32)
        .collect();
    InfluenceMap {
        rows: Csr::from_rows(rows, levels[level - 1].len()),
        fallback_voxels,
    }
}

/// The max-influence landmark of every voxel on `level` (ties: the lower index), as
/// [`InfluenceMap::max_influence`] gives, without keeping the chained rows: at the thesis
/// size a level-2 influence map of 5.9 M voxels does not fit in 24 GiB beside the hierarchy.
pub fn max_influence_landmarks(
    levels: &[LandmarkLevel],
    level: usize,
    threshold: f32,
) -> Vec<Option<u32>> {
    chained(levels, level, |s, v| {
        chain_into(levels, level, threshold, v, s);
        strongest(s.row.iter().copied())
    })
}

/// Voxels [`max_influence_landmarks_in`] chains between two progress reports.
const CHAIN_CHUNK: usize = 4096;

/// The max-influence landmark of every voxel on each of levels 1 to `level` (element
/// `s − 1` for level s), as [`max_influence_landmarks`] gives them level by level, from one
/// chain per voxel: a voxel's chain to `level` passes through every level below, so the
/// levels below cost one comparison per entry more. The voxels are chained in the order
/// `order` (a permutation of the voxels, e.g. [`crate::volume::Volume::rows_by_brick`]) and
/// reported to `progress` as they are done. Each voxel's chain is its own, so the result (in
/// voxel order) does not depend on `order` or on threads.
pub fn max_influence_landmarks_in(
    levels: &[LandmarkLevel],
    level: usize,
    threshold: f32,
    order: &[u32],
    progress: &dyn Progress,
) -> Vec<Vec<Option<u32>>> {
    assert!(
        level >= 1 && level <= levels.len(),
        "level {level} out of range"
    );
    let found: Vec<Vec<Option<u32>>> = order
        .par_chunks(CHAIN_CHUNK)
        .map_init(ChainScratch::recording, |s, chunk| {
            let mut found = Vec::with_capacity(chunk.len() * level);
            for &v in chunk {
                s.strongest.clear();
                chain_into(levels, level, threshold, v as usize, s);
                s.strongest.resize(level, None);
                found.extend_from_slice(&s.strongest);
            }
            progress.advance(chunk.len() as u64);
            found
        })
        .collect();
    let mut best = vec![vec![None; levels[0].influence.nrows()]; level];
    for (&v, per_level) in order
        .iter()
        .zip(found.iter().flat_map(|f| f.chunks_exact(level)))
    {
        for (b, &f) in best.iter_mut().zip(per_level) {
            b[v as usize] = f;
        }
    }
    best
}

/// Voxels whose chained rows [`visit_chained_rows`] holds at once.
const VISIT_BLOCK: usize = 8192;

/// Calls `visit(voxel, row)` with every voxel's chained, normalised influence row on `level`
/// (the rows of [`influence_map`]), in voxel order, holding the rows of only
/// [`VISIT_BLOCK`] voxels at a time (made in parallel): for summaries of a coarse level,
/// whose whole map is many times the hierarchy's size (a 751,168-voxel brick's level-3 map
/// took 14 GB).
pub fn visit_chained_rows(
    levels: &[LandmarkLevel],
    level: usize,
    threshold: f32,
    mut visit: impl FnMut(usize, Vec<(u32, f32)>),
) {
    assert!(
        level >= 1 && level <= levels.len(),
        "level {level} out of range"
    );
    let n = levels[0].influence.nrows();
    for start in (0..n).step_by(VISIT_BLOCK) {
        let rows: Vec<Vec<(u32, f32)>> = (start..(start + VISIT_BLOCK).min(n))
            .into_par_iter()
            .map_init(ChainScratch::default, |scratch, v| {
                chain_one(levels, level, threshold, v, scratch)
            })
            .collect();
        for (i, row) in rows.into_iter().enumerate() {
            visit(start + i, row);
        }
    }
}

/// `per_voxel(scratch, voxel)` of every voxel, in parallel, for a chain to `level` (checked
/// to be ≥ 1 and in range), each thread with its own [`ChainScratch`].
fn chained<R: Send>(
    levels: &[LandmarkLevel],
    level: usize,
    per_voxel: impl Fn(&mut ChainScratch, usize) -> R + Sync,
) -> Vec<R> {
    assert!(
        level >= 1 && level <= levels.len(),
        "level {level} out of range"
    );
    (0..levels[0].influence.nrows())
        .into_par_iter()
        .map_init(ChainScratch::default, |scratch, v| per_voxel(scratch, v))
        .collect()
}

/// The entry of largest weight, the lower landmark index on ties.
fn strongest(row: impl Iterator<Item = (u32, f32)>) -> Option<u32> {
    row.min_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)))
        .map(|e| e.0)
}

/// Buffers [`chain_into`] reuses from voxel to voxel.
#[derive(Default)]
struct ChainScratch {
    /// Dense accumulator over the next level's landmarks, zero between uses.
    acc: Vec<f32>,
    /// Landmarks of the next level the current step reached, in the order first reached.
    touched: Vec<u32>,
    /// The current level's normalised row.
    row: Vec<(u32, f32)>,
    /// When [`max_influence_landmarks_in`] asks for them, the strongest landmark on each
    /// level the chain has reached so far.
    strongest: Vec<Option<u32>>,
    /// Whether to record [`Self::strongest`].
    record: bool,
}

/// Chains `voxel`'s influence row up to `level` into `s.row` (normalised; empty when no walk
/// reached the level), with the threshold and fallbacks ManiVault uses: at each step the
/// landmarks whose share passes `threshold` pass on their own areas of influence, and a step
/// that reaches nothing retries with a tenth of the threshold, three times. A row's entries
/// stay in the order they were first reached, which fixes the order of every sum (so the
/// result does not depend on threads) without sorting each step: sorting and allocating per
/// step were a third of the chain's time on the 64³ phantom.
fn chain_into(
    levels: &[LandmarkLevel],
    level: usize,
    threshold: f32,
    voxel: usize,
    s: &mut ChainScratch,
) {
    let (c, w) = levels[0].influence.row(voxel);
    s.row.clear();
    s.row.extend(c.iter().copied().zip(w.iter().copied()));
    normalise(&mut s.row);
    s.record_strongest();
    for next in &levels[1..level] {
        if s.row.is_empty() {
            return;
        }
        if s.acc.len() < next.len() {
            s.acc.resize(next.len(), 0.0);
        }
        let mut theta = threshold;
        for _attempt in 0..4 {
            s.touched.clear();
            let acc = &mut s.acc[..];
            let mut passing = s.row.iter().filter(|e| e.1 >= theta).peekable();
            while let Some(&(l, wl)) = passing.next() {
                // The next passing landmark's area of influence is asked for while this one's
                // products are summed: rows sit at random in a matrix far larger than the
                // cache (at 128³ this took the chain to level 2 from 25.6 to 16.9 s).
                if let Some(&&(following, _)) = passing.peek() {
                    let (ks, iks) = next.influence.row(following as usize);
                    prefetch(ks, 0, ks.len());
                    prefetch(iks, 0, iks.len());
                }
                let (ks, iks) = next.influence.row(l as usize);
                // Every key is written and kept only when it is new: a branch on "new" is
                // taken about half the time at random, and its mispredictions were most of
                // the chain's time.
                let mut n = s.touched.len();
                s.touched.resize(n + ks.len(), 0);
                let touched = &mut s.touched[..];
                for (&k, &ik) in ks.iter().zip(iks) {
                    let a = &mut acc[k as usize];
                    touched[n] = k;
                    n += (*a == 0.0) as usize;
                    *a += wl * ik;
                }
                s.touched.truncate(n);
            }
            if !s.touched.is_empty() {
                break;
            }
            theta *= 0.1;
        }
        // Taken as read, so that a landmark listed twice (first reached by a zero product)
        // counts once.
        s.row.clear();
        for &k in &s.touched {
            s.row.push((k, std::mem::take(&mut s.acc[k as usize])));
        }
        normalise(&mut s.row);
        s.record_strongest();
    }
}

impl ChainScratch {
    fn recording() -> Self {
        Self {
            record: true,
            ..Self::default()
        }
    }

    fn record_strongest(&mut self) {
        if self.record {
            self.strongest.push(strongest(self.row.iter().copied()));
        }
    }
}

/// Scales `row` to sum 1, or empties it when its sum is not positive.
fn normalise(row: &mut Vec<(u32, f32)>) {
    let sum: f64 = row.iter().map(|e| e.1 as f64).sum();
    if sum > 0.0 {
        row.iter_mut().for_each(|e| e.1 = (e.1 as f64 / sum) as f32);
    } else {
        row.clear();
    }
}

/// `voxel`'s chained, normalised row on `level`, sorted by landmark.
fn chain_one(
    levels: &[LandmarkLevel],
    level: usize,
    threshold: f32,
    voxel: usize,
    s: &mut ChainScratch,
) -> Vec<(u32, f32)> {
    chain_into(levels, level, threshold, voxel, s);
    let mut row = s.row.clone();
    row.sort_unstable_by_key(|e| e.0);
    row
}

impl InfluenceMap {
    /// The `top` most influential landmarks of voxel `v`, strongest first (ties: lower index).
    pub fn top(&self, v: usize, top: usize) -> Vec<(u32, f32)> {
        let (c, w) = self.rows.row(v);
        let mut all: Vec<(u32, f32)> = c.iter().copied().zip(w.iter().copied()).collect();
        all.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        all.truncate(top);
        all
    }

    /// The max-influence landmark of every voxel; `None` where the chain was empty.
    pub fn max_influence(&self) -> Vec<Option<u32>> {
        (0..self.rows.nrows())
            .into_par_iter()
            .map(|v| {
                let (c, w) = self.rows.row(v);
                strongest(c.iter().copied().zip(w.iter().copied()))
            })
            .collect()
    }
}

/// Nearest landmark (Euclidean, in attribute space) of each listed voxel, by brute force: the
/// last fallback for voxels no walk connected to the level.
pub fn nearest_landmarks(
    attributes: &[f32],
    channels: usize,
    landmark_voxels: &[u32],
    voxels: &[u32],
) -> Vec<u32> {
    voxels
        .par_iter()
        .map(|&v| {
            let x = &attributes[v as usize * channels..(v as usize + 1) * channels];
            let mut best = (f32::INFINITY, 0u32);
            for (l, &lv) in landmark_voxels.iter().enumerate() {
                let y = &attributes[lv as usize * channels..(lv as usize + 1) * channels];
                let d: f32 = x.iter().zip(y).map(|(a, b)| (a - b) * (a - b)).sum();
                if d < best.0 {
                    best = (d, l as u32);
                }
            }
            best.1
        })
        .collect()
}
