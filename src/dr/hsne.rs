//! The HSNE hierarchy (Pezzotti et al. 2016) as HDILib/ManiVault run it, made reproducible:
//! landmark selection by Monte-Carlo random walks, areas of influence, next-scale transition
//! matrices and landmark weights, for any number of scales.

use super::progress::Progress;
use super::sparse::Csr;
use super::walk::{Sampler, WalkRng};
use crate::volume::prefetch::prefetch;
use rayon::prelude::*;

/// Random-walk parameters of the hierarchy (METHOD.md section 2 defaults).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HsneParams {
    /// Total scales including scale 0 (the voxels): 4 gives landmark levels 1..3.
    pub scales: usize,
    /// Landmark-selection walks per point.
    pub walks: usize,
    /// Steps per landmark-selection walk (exactly this many; HDILib takes one more).
    pub walk_length: usize,
    /// A point is a landmark when more than ⌊walks × threshold⌋ walks end on it.
    pub landmark_threshold: f64,
    /// Area-of-influence walks per point.
    pub aoi_walks: usize,
    /// An area-of-influence walk that reaches no landmark in this many steps is dropped.
    pub aoi_max_steps: usize,
    /// Entries of a next-scale transition row at or below this (after normalising) are
    /// dropped.
    pub prune: f32,
    /// Seed of every random walk.
    pub seed: u64,
}

impl Default for HsneParams {
    fn default() -> Self {
        Self {
            scales: 4,
            walks: 15,
            walk_length: 15,
            landmark_threshold: 1.5,
            aoi_walks: 100,
            aoi_max_steps: 200,
            prune: 0.001,
            seed: 1,
        }
    }
}

/// One landmark level of the hierarchy (scale s ≥ 1).
#[derive(Debug, Clone, PartialEq)]
pub struct LandmarkLevel {
    /// Index of each landmark among the points of scale s − 1.
    pub previous_index: Vec<u32>,
    /// Index of each landmark's own voxel.
    pub original_voxel: Vec<u32>,
    /// How many voxels each landmark stands for: wˢ(l) = Σ_d I(d, l) · wˢ⁻¹(d).
    pub weights: Vec<f32>,
    /// Area of influence: rows = points of scale s − 1, columns = landmarks of scale s,
    /// I(d, l) = share of d's walks that first reached l. Rows may sum to less than 1.
    pub influence: Csr,
    /// Tˢ, row-stochastic over the landmarks.
    pub transition: Csr,
    /// Share of the previous scale's weight whose walks reached no landmark.
    pub unreached_share: f64,
}

impl LandmarkLevel {
    /// Number of landmarks.
    pub fn len(&self) -> usize {
        self.original_voxel.len()
    }

    /// True when the level has no landmarks (never stored: building stops instead).
    pub fn is_empty(&self) -> bool {
        self.original_voxel.is_empty()
    }
}

/// Why the hierarchy has fewer levels than asked for, if it has.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum StopReason {
    /// No point of scale `scale` − 1 was visited often enough to become a landmark.
    NoLandmarks {
        /// The scale that came out empty.
        scale: usize,
    },
    /// Scale `scale` has a single landmark: no further level is possible.
    SingleLandmark {
        /// The scale with one landmark.
        scale: usize,
    },
    /// Scale 0 has fewer than two points: there is nothing to walk on.
    TooFewPoints,
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoLandmarks { scale } => write!(
                f,
                "scale {scale} would have no landmarks (no point was visited often enough); \
                 stopped at {} level(s)",
                scale - 1
            ),
            Self::SingleLandmark { scale } => write!(
                f,
                "scale {scale} has a single landmark; no coarser level is possible"
            ),
            Self::TooFewPoints => write!(f, "fewer than two voxels: no landmark levels"),
        }
    }
}

/// Landmark levels built on top of scale 0.
#[derive(Debug, Clone, PartialEq)]
pub struct Levels {
    /// Levels 1, 2, ...
    pub levels: Vec<LandmarkLevel>,
    /// Set when fewer levels were built than asked for.
    pub stopped: Option<StopReason>,
    /// Seconds per stage of each level built (not part of the result's identity).
    pub seconds: Vec<LevelSeconds>,
}

/// Wall-clock seconds of the stages of one level.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LevelSeconds {
    /// Landmark-selection walks.
    pub landmark_walks: f64,
    /// Area-of-influence walks.
    pub influence_walks: f64,
    /// Next transition matrix and weights.
    pub transition: f64,
}

const STREAM_SELECTION: u64 = 0;
const STREAM_INFLUENCE: u64 = 1;

/// How many landmark-selection walks end on each point of a scale.
fn walk_end_counts(
    sampler: &Sampler,
    scale: usize,
    p: &HsneParams,
    progress: &dyn Progress,
) -> Vec<u32> {
    let n = sampler.nrows();
    const CHUNK: usize = 4096;
    let counts = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .fold(
            || vec![0u32; n],
            |mut counts, chunk| {
                let mut walks: Vec<(usize, WalkRng)> = Vec::with_capacity(p.walks);
                let (mut slots, mut moved) = (Vec::new(), Vec::new());
                for start in chunk * CHUNK..((chunk + 1) * CHUNK).min(n) {
                    // All walks of a point advance together: their memory reads are
                    // independent, so their cache misses overlap (Sampler::step_all).
                    walks.clear();
                    walks.extend((0..p.walks).map(|w| {
                        let rng = WalkRng::new(
                            p.seed,
                            STREAM_SELECTION,
                            scale as u64,
                            start as u64,
                            w as u64,
                        );
                        (start, rng)
                    }));
                    for _ in 0..p.walk_length {
                        sampler.step_all(&mut walks, &mut slots, &mut moved);
                    }
                    for &(a, _) in &walks {
                        counts[a] += 1;
                    }
                }
                progress.advance(((chunk + 1) * CHUNK).min(n) as u64 - (chunk * CHUNK) as u64);
                counts
            },
        )
        .reduce(
            || vec![0u32; n],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        );
    counts
}

/// Area of influence of the landmarks on every point of the scale below, and the number of
/// walks per point that reached no landmark.
fn areas_of_influence(
    sampler: &Sampler,
    landmark_of: &[u32],
    landmarks: usize,
    scale: usize,
    p: &HsneParams,
    progress: &dyn Progress,
) -> (Csr, Vec<u32>) {
    let n = sampler.nrows();
    Csr::from_row_fn(
        n,
        landmarks,
        || (Vec::new(), Vec::new()),
        |(slots, moved), d| {
            let mut hits: Vec<(u32, f32)> = Vec::new();
            let share = 1.0 / p.aoi_walks as f32;
            // Walks advance together (see walk_end_counts); `active` holds the walks still
            // looking for a landmark.
            let mut active: Vec<(usize, WalkRng)> = (0..p.aoi_walks)
                .map(|w| {
                    let rng =
                        WalkRng::new(p.seed, STREAM_INFLUENCE, scale as u64, d as u64, w as u64);
                    (d, rng)
                })
                .collect();
            for _ in 0..p.aoi_max_steps {
                if active.is_empty() {
                    break;
                }
                sampler.step_all(&mut active, slots, moved);
                let mut w = 0;
                active.retain(|&(at, _)| {
                    let keep = moved[w] && {
                        let landmark = landmark_of[at];
                        if landmark != u32::MAX {
                            hits.push((landmark, share));
                        }
                        landmark == u32::MAX
                    };
                    w += 1;
                    keep
                });
            }
            let dropped = (p.aoi_walks - hits.len()) as u32;
            // Merge repeated hits now: 100 entries per point would not fit for millions.
            hits.sort_unstable_by_key(|h| h.0);
            hits.dedup_by(|later, first| {
                let same = later.0 == first.0;
                if same {
                    first.1 += later.1;
                }
                same
            });
            hits.shrink_to_fit();
            if d % 8192 == 0 {
                progress.advance(8192.min(n as u64));
            }
            (hits, dropped)
        },
    )
}

/// Tˢ[l][k] = Σ_d I(d,l)·I(d,k)·w(d) for l ≠ k, row-normalised, pruned at `prune`, normalised
/// again (`by_landmark` is `influence` transposed). Each row accumulates in a fixed order, so
/// the result does not depend on threads.
fn next_transition(influence: &Csr, by_landmark: &Csr, weights: &[f32], prune: f32) -> Csr {
    let landmarks = influence.ncols;
    Csr::from_row_fn(
        landmarks,
        landmarks,
        || (vec![0f64; landmarks], Vec::<u32>::new()),
        |(acc, touched), l| {
            accumulate_product_row(l, (influence, by_landmark), weights, acc, touched);
            (finish_product_row(acc, touched, prune), ())
        },
    )
    .0
}

/// Adds row `l` of Iᵀ·diag(w)·I without its diagonal, over the points that `by_landmark`
/// (`influence` transposed) lists for `l`, to `acc` (one f64 per landmark, zero where
/// untouched), and appends each landmark it touches first to `touched`. The first half of
/// [`next_transition`]'s row; public so that a product split by bricks of points can be
/// measured against it (`examples/brick_transition_probe`).
pub fn accumulate_product_row(
    l: usize,
    (influence, by_landmark): (&Csr, &Csr),
    weights: &[f32],
    acc: &mut [f64],
    touched: &mut Vec<u32>,
) {
    let (points, i_l) = by_landmark.row(l);
    // The points' influence rows lie anywhere in a matrix of gigabytes: ask for each row's
    // bounds two lookahead distances early and its entries one early, so the loads overlap
    // with the sums (which keep their order).
    const AHEAD: usize = 8;
    let ask = |i: usize| {
        if let Some(&d) = points.get(i + 2 * AHEAD) {
            prefetch(&influence.row_ptr, d as usize, 2);
        }
        if let Some(&d) = points.get(i + AHEAD) {
            let (lo, hi) = (
                influence.row_ptr[d as usize],
                influence.row_ptr[d as usize + 1],
            );
            prefetch(&influence.cols, lo, hi - lo);
            prefetch(&influence.vals, lo, hi - lo);
        }
    };
    for &d in points.iter().take(2 * AHEAD) {
        prefetch(&influence.row_ptr, d as usize, 2);
    }
    for (i, (&d, &idl)) in points.iter().zip(i_l).enumerate() {
        ask(i);
        let (ks, iks) = influence.row(d as usize);
        let f = idl as f64 * weights[d as usize] as f64;
        for (&k, &idk) in ks.iter().zip(iks) {
            if k as usize == l {
                continue;
            }
            if acc[k as usize] == 0.0 {
                touched.push(k);
            }
            acc[k as usize] += f * idk as f64;
        }
    }
}

/// The row that [`accumulate_product_row`] summed into `acc`, normalised, pruned at `prune`
/// (entries of at most that share dropped) and normalised again; clears `acc` and `touched`.
pub fn finish_product_row(acc: &mut [f64], touched: &mut Vec<u32>, prune: f32) -> Vec<(u32, f32)> {
    // `touched` is in first-touch order, fixed by the loops that filled it, so the sums
    // below do not depend on threads; only the few survivors of the pruning are sorted (by
    // from_rows).
    let total: f64 = touched.iter().map(|&k| acc[k as usize]).sum();
    finish_product_row_of(acc, touched, total, prune)
}

/// [`finish_product_row`] with the row's total given instead of summed over `touched`: a row
/// gathered only in part (`examples/brick_transition_probe`'s two-phase reduce) is still
/// normalised by its whole total.
pub fn finish_product_row_of(
    acc: &mut [f64],
    touched: &mut Vec<u32>,
    total: f64,
    prune: f32,
) -> Vec<(u32, f32)> {
    let mut row: Vec<(u32, f32)> = Vec::new();
    if total > 0.0 {
        for &k in touched.iter() {
            let v = acc[k as usize] / total;
            if v > prune as f64 {
                row.push((k, v as f32));
            }
        }
    }
    for &k in touched.iter() {
        acc[k as usize] = 0.0;
    }
    touched.clear();
    let kept: f64 = row.iter().map(|e| e.1 as f64).sum();
    for e in &mut row {
        e.1 = (e.1 as f64 / kept) as f32;
    }
    row
}

/// Builds landmark levels 1.. on top of scale 0 (`t0`, every voxel of weight 1).
pub fn build_levels(t0: Csr, params: &HsneParams, progress: &dyn Progress) -> Levels {
    continue_levels(Some(t0), Vec::new(), params, progress, &mut |_, _| {})
}

/// [`build_levels`] after the levels `resumed` (1, 2, … as an earlier build made them, e.g.
/// from its checkpoints): the walks of a scale draw only from (seed, scale, point, walk), so
/// the levels built on are those an uninterrupted build makes. `t0` is needed only when
/// nothing is resumed, and is let go once level 1's walks are done (the walks take its values
/// over as their cumulative sums). `finished` sees each level built here as soon as it is whole.
pub fn continue_levels(
    mut t0: Option<Csr>,
    resumed: Vec<LandmarkLevel>,
    params: &HsneParams,
    progress: &dyn Progress,
    finished: &mut dyn FnMut(usize, &LandmarkLevel),
) -> Levels {
    let mut levels = resumed;
    let mut seconds: Vec<LevelSeconds> = Vec::new();
    let t0_rows = t0.as_ref().map_or(0, Csr::nrows);
    if levels.is_empty() && t0_rows < 2 {
        return Levels {
            levels,
            stopped: (params.scales > 1).then_some(StopReason::TooFewPoints),
            seconds,
        };
    }
    let ones = vec![1f32; if levels.is_empty() { t0_rows } else { 0 }];
    let threshold = (params.walks as f64 * params.landmark_threshold).floor() as u32;
    for scale in levels.len() + 1..params.scales {
        // One landmark has no coarser level (an uninterrupted build stops right after it).
        if levels.last().is_some_and(|l| l.len() == 1) {
            return Levels {
                levels,
                stopped: Some(StopReason::SingleLandmark { scale: scale - 1 }),
                seconds,
            };
        }
        let (sampler, weights, originals): (Sampler, &[f32], Option<&[u32]>) = match levels.last() {
            None => (
                Sampler::from_owned(t0.take().expect("scale 0's chain when no level is resumed")),
                &ones,
                None,
            ),
            Some(l) => (
                Sampler::new(&l.transition),
                &l.weights,
                Some(&l.original_voxel),
            ),
        };
        let n = sampler.nrows();
        let clock = std::time::Instant::now();
        let mut times = LevelSeconds::default();
        progress.stage(&format!("level {scale}: landmark walks"), n as u64);
        let counts = walk_end_counts(&sampler, scale, params, progress);
        progress.finish();
        let chosen: Vec<u32> = (0..n as u32)
            .filter(|&i| counts[i as usize] > threshold)
            .collect();
        times.landmark_walks = clock.elapsed().as_secs_f64();
        if chosen.is_empty() {
            return Levels {
                levels,
                stopped: Some(StopReason::NoLandmarks { scale }),
                seconds,
            };
        }
        let mut landmark_of = vec![u32::MAX; n];
        for (l, &i) in chosen.iter().enumerate() {
            landmark_of[i as usize] = l as u32;
        }
        progress.stage(&format!("level {scale}: influence walks"), n as u64);
        let (influence, dropped) = areas_of_influence(
            &sampler,
            &landmark_of,
            chosen.len(),
            scale,
            params,
            progress,
        );
        // The walks are over: at scale 1 this lets go of the scale-0 chain before the next
        // transition matrix, the build's largest, is made.
        drop(sampler);
        progress.finish();
        times.influence_walks = clock.elapsed().as_secs_f64() - times.landmark_walks;
        let by_landmark = influence.transpose();
        let next_weights: Vec<f32> = (0..chosen.len())
            .map(|l| {
                let (ds, is) = by_landmark.row(l);
                ds.iter()
                    .zip(is)
                    .map(|(&d, &i)| i as f64 * weights[d as usize] as f64)
                    .sum::<f64>() as f32
            })
            .collect();
        let total_weight: f64 = weights.iter().map(|&w| w as f64).sum();
        let unreached: f64 = dropped
            .iter()
            .zip(weights)
            .map(|(&k, &w)| k as f64 / params.aoi_walks as f64 * w as f64)
            .sum();
        let transition = next_transition(&influence, &by_landmark, weights, params.prune);
        let original_voxel = chosen
            .iter()
            .map(|&i| originals.map_or(i, |o| o[i as usize]))
            .collect();
        times.transition =
            clock.elapsed().as_secs_f64() - times.landmark_walks - times.influence_walks;
        seconds.push(times);
        levels.push(LandmarkLevel {
            previous_index: chosen,
            original_voxel,
            weights: next_weights,
            influence,
            transition,
            unreached_share: unreached / total_weight,
        });
        finished(scale, levels.last().expect("just pushed"));
    }
    Levels {
        levels,
        stopped: None,
        seconds,
    }
}
