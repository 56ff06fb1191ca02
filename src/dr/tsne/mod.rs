//! t-SNE with given sparse affinities: the 2D embedding of a landmark level (P from the
//! level's transition matrix) and the flat baseline over all voxels (P from the kNN graph at
//! perplexity 30).
//!
//! The optimiser is openTSNE's: early exaggeration, momentum, per-parameter gains. Repulsion
//! is Barnes–Hut for small embeddings and FFT-accelerated interpolation (FIt-SNE) for large
//! ones. Every sum is taken in a fixed order, so an embedding is bit-identical for the same P
//! and initialisation on any number of threads.

mod bh;
mod fft;
mod pca;

pub use pca::pca_initialisation;

use super::knn::KnnGraph;
use super::markov;
use super::progress::Progress;
use super::sparse::Csr;
use rayon::prelude::*;

/// How the repulsive forces are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Repulsion {
    /// Barnes–Hut below [`FFT_FROM_POINTS`] points, FFT interpolation from there on
    /// (openTSNE's rule).
    Auto,
    /// Barnes–Hut quadtree with opening angle θ.
    BarnesHut,
    /// FFT-accelerated interpolation on a regular grid (Linderman et al. 2019).
    Fft,
}

/// `Repulsion::Auto` switches to FFT interpolation at this many points.
pub const FFT_FROM_POINTS: usize = 10_000;

/// Parameters of the optimisation (defaults: METHOD.md section 3, openTSNE's).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TsneParams {
    /// Iterations with exaggerated attraction.
    pub exaggeration_iterations: usize,
    /// The exaggeration factor.
    pub exaggeration: f64,
    /// Momentum during exaggeration.
    pub exaggeration_momentum: f64,
    /// Iterations after exaggeration.
    pub iterations: usize,
    /// Momentum after exaggeration.
    pub momentum: f64,
    /// Learning rate; `None` = max(N / 12, 200).
    pub learning_rate: Option<f64>,
    /// Repulsion method.
    pub repulsion: Repulsion,
    /// Barnes–Hut opening angle.
    pub theta: f64,
    /// FFT interpolation: nodes per interval and dimension.
    pub interpolation_points: usize,
    /// FFT interpolation: fewest intervals per dimension.
    pub min_intervals: usize,
    /// Added to a gain each time it shrinks (keeps gains away from 0).
    pub min_gain: f64,
    /// Seed of the random initialisation used when PCA cannot spread the points.
    pub seed: u64,
}

impl Default for TsneParams {
    fn default() -> Self {
        Self {
            exaggeration_iterations: 250,
            exaggeration: 12.0,
            exaggeration_momentum: 0.5,
            iterations: 750,
            momentum: 0.8,
            learning_rate: None,
            repulsion: Repulsion::Auto,
            theta: 0.5,
            interpolation_points: 3,
            min_intervals: 50,
            min_gain: 0.01,
            seed: 1,
        }
    }
}

impl TsneParams {
    /// The learning rate used for `n` points.
    pub fn learning_rate_for(&self, n: usize) -> f64 {
        self.learning_rate.unwrap_or((n as f64 / 12.0).max(200.0))
    }

    /// Refuses settings the optimisation cannot run with: a learning rate, exaggeration or
    /// Barnes–Hut angle that is not a finite positive number (the angle may be 0, exact),
    /// momenta outside [0, 1) (1 or more makes the steps grow without bound), a negative or
    /// non-finite minimum gain, and iteration counts whose sum overflows. [`embed`] and
    /// [`super::embedding::embed_level`] call it before any work.
    pub fn validate(&self) -> Result<(), TsneError> {
        let bad = |name: &'static str, value: f64, rule: &'static str| {
            Err(TsneError::BadParameter { name, value, rule })
        };
        if let Some(lr) = self.learning_rate {
            if !(lr.is_finite() && lr > 0.0) {
                return bad("learning rate", lr, "a finite number above 0");
            }
        }
        if !(self.exaggeration.is_finite() && self.exaggeration > 0.0) {
            return bad("exaggeration", self.exaggeration, "a finite number above 0");
        }
        for (name, m) in [
            ("exaggeration momentum", self.exaggeration_momentum),
            ("momentum", self.momentum),
        ] {
            if !(0.0..1.0).contains(&m) {
                return bad(name, m, "at least 0 and below 1");
            }
        }
        if !(self.theta.is_finite() && self.theta >= 0.0) {
            return bad("Barnes–Hut angle θ", self.theta, "a finite number ≥ 0");
        }
        if !(self.min_gain.is_finite() && self.min_gain >= 0.0) {
            return bad("minimum gain", self.min_gain, "a finite number ≥ 0");
        }
        if self
            .exaggeration_iterations
            .checked_add(self.iterations)
            .is_none()
        {
            return bad(
                "iteration count",
                self.exaggeration_iterations as f64 + self.iterations as f64,
                "at most usize::MAX in all",
            );
        }
        Ok(())
    }

    /// The repulsion method used for `n` points.
    pub fn repulsion_for(&self, n: usize) -> Repulsion {
        match self.repulsion {
            Repulsion::Auto if n >= FFT_FROM_POINTS => Repulsion::Fft,
            Repulsion::Auto => Repulsion::BarnesHut,
            r => r,
        }
    }
}

/// Errors of the optimisation.
#[derive(Debug, thiserror::Error)]
pub enum TsneError {
    /// P and the initialisation disagree in size.
    #[error("the affinity matrix is {rows}×{cols} but the initialisation has {points} points")]
    Shape {
        /// Rows of P.
        rows: usize,
        /// Columns of P.
        cols: usize,
        /// Initial positions.
        points: usize,
    },
    /// P has a negative or non-finite entry.
    #[error("affinity ({row}, {col}) is {value}; affinities must be finite and non-negative")]
    BadAffinity {
        /// Row.
        row: usize,
        /// Column.
        col: u32,
        /// Value.
        value: f32,
    },
    /// An initial position is NaN or infinite.
    #[error("initial position {point} is not finite")]
    BadInitialisation {
        /// The point.
        point: usize,
    },
    /// The hierarchy has no such level.
    #[error("level {level} does not exist: the hierarchy has levels 0 (flat) to {levels}")]
    NoSuchLevel {
        /// Asked for.
        level: usize,
        /// Highest level.
        levels: usize,
    },
    /// A parameter the optimisation cannot run with (see [`TsneParams::validate`]).
    #[error("the t-SNE {name} is {value}; it must be {rule}")]
    BadParameter {
        /// Which parameter.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must be.
        rule: &'static str,
    },
    /// The flat baseline's distances were asked of attributes of another shape.
    #[error("the flat t-SNE distances: {0}")]
    Attributes(#[from] crate::dr::hierarchy::AttributeShapeError),
    /// The flat baseline's affinities could not be calibrated.
    #[error("the flat t-SNE affinities: {0}")]
    Calibration(#[from] markov::CalibrationError),
    /// The optimisation diverged (typically a learning rate far too large): positions became
    /// NaN or infinite, or spread beyond `DIVERGED_SPREAD` (6.7e7), where every similarity
    /// has vanished. Checked after every iteration, in release builds too.
    #[error(
        "the t-SNE optimisation diverged by iteration {iteration}: the positions became NaN, \
         infinite or so far apart that every similarity vanished (try a smaller learning rate)"
    )]
    Diverged {
        /// Iterations done when it was noticed.
        iteration: usize,
    },
}

/// A 2D embedding and how it was reached.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Embedding {
    /// One position per point.
    pub positions: Vec<[f32; 2]>,
    /// KL(P‖Q) after the last iteration.
    pub kl_divergence: f64,
    /// KL divergence every [`KL_EVERY`] iterations (iteration, value), exaggeration excluded.
    pub kl_trace: Vec<(usize, f64)>,
    /// The repulsion method that was used.
    pub repulsion: Repulsion,
    /// Iterations run.
    pub iterations: usize,
}

/// The KL divergence is evaluated (and shown) every this many iterations.
pub const KL_EVERY: usize = 50;

/// P = (T + Tᵀ) / (2L): a row-stochastic transition matrix symmetrised and normalised to sum 1
/// (METHOD.md section 3). Rows that are empty in both T and Tᵀ stay empty.
///
/// Memory: besides T and P it holds only Tᵀ's pattern (4 bytes per entry); Tᵀ's values are
/// read from T's sorted rows, and P is written in place in two passes (lengths, then
/// entries), never as per-row lists. At the thesis size's flat baseline (531 M entries) the
/// transpose and the row lists had cost 13 GB more, and the build was killed at 24 GB.
pub fn affinities_from_transition(t: &Csr) -> Csr {
    let n = t.nrows();
    let (rev_ptr, rev_rows) = t.transpose_pattern();
    let total: f64 = (0..n).map(|r| t.row_sum(r)).sum::<f64>() * 2.0;
    let scale = if total > 0.0 { 1.0 / total } else { 0.0 };
    // T's value at (j, c), an entry the pattern took from T: found by bisection in T's
    // canonical (sorted) rows, and by a scan in a row built otherwise.
    let at = |j: u32, c: u32| -> f32 {
        let (cs, vs) = t.row(j as usize);
        cs.binary_search(&c)
            .ok()
            .or_else(|| cs.iter().position(|&x| x == c))
            .map_or(0.0, |i| vs[i])
    };
    // Row r of P: T's row r and Tᵀ's row r (the rows j that reach r) merged by column, the
    // diagonal dropped. Both are sorted, so the merge keeps P's row sorted.
    let merge = |r: usize, with_values: bool, emit: &mut dyn FnMut(u32, f32)| {
        let (c1, v1) = t.row(r);
        let c2 = &rev_rows[rev_ptr[r]..rev_ptr[r + 1]];
        let (mut i, mut j) = (0, 0);
        while i < c1.len() || j < c2.len() {
            let c;
            let mut v = 0.0f64;
            if j == c2.len() || (i < c1.len() && c1[i] < c2[j]) {
                c = c1[i];
                if with_values {
                    v = v1[i] as f64;
                }
                i += 1;
            } else if i == c1.len() || c2[j] < c1[i] {
                c = c2[j];
                if with_values {
                    v = at(c, r as u32) as f64;
                }
                j += 1;
            } else {
                c = c1[i];
                if with_values {
                    // Summed in f64 before the one rounding to f32.
                    v = v1[i] as f64 + at(c2[j], r as u32) as f64;
                }
                i += 1;
                j += 1;
            }
            if c as usize != r {
                emit(c, (v * scale) as f32);
            }
        }
    };
    let lengths: Vec<usize> = (0..n)
        .into_par_iter()
        .map(|r| {
            let mut len = 0;
            merge(r, false, &mut |_, _| len += 1);
            len
        })
        .collect();
    let mut row_ptr = Vec::with_capacity(n + 1);
    row_ptr.push(0usize);
    for len in lengths {
        row_ptr.push(row_ptr.last().copied().unwrap_or(0) + len);
    }
    let nnz = row_ptr[n];
    let mut cols = vec![0u32; nnz];
    let mut vals = vec![0f32; nnz];
    // Disjoint slices of P, a block of rows each, filled in parallel.
    const ROWS_PER_BLOCK: usize = 1 << 14;
    let mut blocks = Vec::with_capacity(n.div_ceil(ROWS_PER_BLOCK));
    let (mut rest_c, mut rest_v) = (&mut cols[..], &mut vals[..]);
    for first in (0..n).step_by(ROWS_PER_BLOCK) {
        let last = (first + ROWS_PER_BLOCK).min(n);
        let len = row_ptr[last] - row_ptr[first];
        let (bc, rc) = std::mem::take(&mut rest_c).split_at_mut(len);
        let (bv, rv) = std::mem::take(&mut rest_v).split_at_mut(len);
        (rest_c, rest_v) = (rc, rv);
        blocks.push((first..last, bc, bv));
    }
    blocks.into_par_iter().for_each(|(rows, bc, bv)| {
        let mut at = 0;
        for r in rows {
            merge(r, true, &mut |c, v| {
                bc[at] = c;
                bv[at] = v;
                at += 1;
            });
        }
    });
    Csr {
        row_ptr,
        cols,
        vals,
        ncols: n,
    }
}

/// The flat baseline's P over all voxels: Gaussian rows over the kNN graph calibrated to
/// `perplexity` (the thesis compares with perplexity 30), symmetrised and normalised.
pub fn affinities_from_knn(graph: &KnnGraph, perplexity: f64) -> Result<Csr, TsneError> {
    let (t, _) = markov::transition_matrix(graph, perplexity)?;
    Ok(affinities_from_transition(&t))
}

/// [`affinities_from_knn`] of a graph needed for nothing else: the graph becomes the chain in
/// place ([`markov::transition_matrix_from_owned`]), so the two are never held at once. The
/// same P, bit for bit.
pub fn affinities_from_owned_knn(graph: KnnGraph, perplexity: f64) -> Result<Csr, TsneError> {
    let (t, _) = markov::transition_matrix_from_owned(graph, perplexity)?;
    Ok(affinities_from_transition(&t))
}

fn check(p: &Csr, init: &[[f32; 2]]) -> Result<(), TsneError> {
    if p.nrows() != init.len() || p.ncols != init.len() {
        return Err(TsneError::Shape {
            rows: p.nrows(),
            cols: p.ncols,
            points: init.len(),
        });
    }
    if let Some(point) = init
        .iter()
        .position(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(TsneError::BadInitialisation { point });
    }
    for r in 0..p.nrows() {
        let (cs, vs) = p.row(r);
        if let Some((&c, &v)) = cs
            .iter()
            .zip(vs)
            .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
        {
            return Err(TsneError::BadAffinity {
                row: r,
                col: c,
                value: v,
            });
        }
    }
    Ok(())
}

/// Repulsive forces Σⱼ qᵢⱼ²(yᵢ − yⱼ) per point and the normalisation Z = Σᵢ≠ⱼ qᵢⱼ (with
/// qᵢⱼ = 1 / (1 + ‖yᵢ − yⱼ‖²)).
pub(crate) struct RepulsiveForces {
    pub forces: Vec<[f64; 2]>,
    pub z: f64,
}

/// Σⱼ pᵢⱼ qᵢⱼ (yᵢ − yⱼ) per point; rows are independent, so the parallel result does not
/// depend on the thread count.
fn attractive_forces(p: &Csr, y: &[[f64; 2]], out: &mut [[f64; 2]]) {
    out.par_iter_mut().enumerate().for_each(|(i, f)| {
        let (cs, vs) = p.row(i);
        let yi = y[i];
        let mut acc = [0.0f64; 2];
        for (&j, &pij) in cs.iter().zip(vs) {
            let yj = y[j as usize];
            let d = [yi[0] - yj[0], yi[1] - yj[1]];
            let q = 1.0 / (1.0 + d[0] * d[0] + d[1] * d[1]);
            let w = pij as f64 * q;
            acc[0] += w * d[0];
            acc[1] += w * d[1];
        }
        *f = acc;
    });
}

/// KL(P‖Q) = Σ pᵢⱼ log(pᵢⱼ Z / q̃ᵢⱼ), over the stored entries of P (which sum to 1).
fn kl_divergence(p: &Csr, y: &[[f64; 2]], z: f64) -> f64 {
    let per_row: Vec<f64> = (0..p.nrows())
        .into_par_iter()
        .map(|i| {
            let (cs, vs) = p.row(i);
            let mut acc = 0.0;
            for (&j, &pij) in cs.iter().zip(vs) {
                if pij <= 0.0 {
                    continue;
                }
                let yj = y[j as usize];
                let d2 = (y[i][0] - yj[0]).powi(2) + (y[i][1] - yj[1]).powi(2);
                let q = 1.0 / (1.0 + d2) / z;
                acc += pij as f64 * ((pij as f64).ln() - q.max(f64::MIN_POSITIVE).ln());
            }
            acc
        })
        .collect();
    // Not clamped at 0: with exact Z this is ≥ 0 (Gibbs), but Z comes from the approximate
    // repulsion (about 1 % relative error at the defaults), so a near-perfect embedding may
    // come out slightly negative, by about ln(1 − that error). It is reported as it is.
    per_row.iter().sum::<f64>()
}

/// Spread (RMS distance from the centre) above which an embedding has diverged: at d² = 1/ε
/// the 1 in the Student-t kernel 1 / (1 + d²) is down to the last bit of f64, the kernel has
/// lost its unit scale (a sane embedding of 10⁷ points spans about 10³). A learning rate far too large throws the points
/// there in one step; they stay finite but frozen and meaningless.
const DIVERGED_SPREAD: f64 = 6.7e7; // ≈ 1 / √ε(f64)

/// True when positions with this mean and mean squared norm are NaN, infinite or spread
/// beyond [`DIVERGED_SPREAD`] (checked every iteration, in release builds too: O(N)).
fn diverged(mean: [f64; 2], mean_square: f64) -> bool {
    let variance = mean_square - mean[0] * mean[0] - mean[1] * mean[1];
    !(mean[0].is_finite() && mean[1].is_finite() && variance.is_finite())
        || variance > DIVERGED_SPREAD * DIVERGED_SPREAD
}

fn sign(x: f64) -> i8 {
    (x > 0.0) as i8 - (x < 0.0) as i8
}

fn repulsion(method: Repulsion, y: &[[f64; 2]], params: &TsneParams) -> RepulsiveForces {
    match method {
        Repulsion::Fft => fft::repulsive_forces(
            y,
            params.interpolation_points.max(1),
            params.min_intervals.max(1),
        ),
        _ => bh::repulsive_forces(y, params.theta),
    }
}

/// Optimises the embedding of P from `init` (see [`pca_initialisation`]); the progress bar,
/// titled `name`, shows the iteration and, every [`KL_EVERY`] iterations, the KL divergence.
pub fn embed(
    p: &Csr,
    init: &[[f32; 2]],
    params: &TsneParams,
    name: &str,
    progress: &dyn Progress,
) -> Result<Embedding, TsneError> {
    params.validate()?;
    check(p, init)?;
    let n = init.len();
    let method = params.repulsion_for(n);
    let total = params.exaggeration_iterations + params.iterations;
    let mut y: Vec<[f64; 2]> = init.iter().map(|p| [p[0] as f64, p[1] as f64]).collect();
    let mut kl_trace = Vec::new();
    let mut kl = 0.0;
    if n >= 2 {
        let lr = params.learning_rate_for(n);
        let mut update = vec![[0.0f64; 2]; n];
        let mut gains = vec![[1.0f64; 2]; n];
        let mut attraction = vec![[0.0f64; 2]; n];
        progress.stage(name, total as u64);
        for it in 0..total {
            let exaggerating = it < params.exaggeration_iterations;
            let (exaggeration, momentum) = if exaggerating {
                (params.exaggeration, params.exaggeration_momentum)
            } else {
                (1.0, params.momentum)
            };
            attractive_forces(p, &y, &mut attraction);
            let rep = repulsion(method, &y, params);
            let z = rep.z.max(f64::MIN_POSITIVE);
            let last = it + 1 == total;
            if !exaggerating && ((it + 1) % KL_EVERY == 0 || last) {
                kl = kl_divergence(p, &y, z);
                kl_trace.push((it + 1, kl));
                progress.message(&format!("{name} · KL {kl:.4}"));
            }
            // The gradient of KL(P‖Q) is 4 × this; like bhtsne, FIt-SNE and openTSNE we fold
            // the 4 into the learning rate, so their learning rates carry over unchanged.
            update
                .par_iter_mut()
                .zip(gains.par_iter_mut())
                .zip(y.par_iter_mut())
                .zip(attraction.par_iter().zip(rep.forces.par_iter()))
                .for_each(|(((u, g), yi), (a, r))| {
                    for d in 0..2 {
                        let grad = exaggeration * a[d] - r[d] / z;
                        // openTSNE 1.0's rule, including sign(0) = 0 on the first step.
                        g[d] = if sign(grad) != sign(u[d]) {
                            g[d] + 0.2
                        } else {
                            g[d] * 0.8 + params.min_gain
                        };
                        u[d] = momentum * u[d] - lr * g[d] * grad;
                        yi[d] += u[d];
                    }
                });
            // Re-centre in a fixed order so the result does not depend on the thread count.
            let [sx, sy, squares] = y.iter().fold([0.0f64; 3], |m, p| {
                [m[0] + p[0], m[1] + p[1], m[2] + p[0] * p[0] + p[1] * p[1]]
            });
            let mean = [sx / n as f64, sy / n as f64];
            if diverged(mean, squares / n as f64) {
                return Err(TsneError::Diverged { iteration: it + 1 });
            }
            y.par_iter_mut().for_each(|p| {
                p[0] -= mean[0];
                p[1] -= mean[1];
            });
            progress.advance(1);
        }
        progress.finish();
    }
    let positions: Vec<[f32; 2]> = y.iter().map(|p| [p[0] as f32, p[1] as f32]).collect();
    if positions
        .iter()
        .any(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(TsneError::Diverged { iteration: total });
    }
    Ok(Embedding {
        positions,
        kl_divergence: kl,
        kl_trace,
        repulsion: method,
        iterations: if n >= 2 { total } else { 0 },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The symmetrisation as it was before it stopped holding Tᵀ's values and per-row lists:
    /// the in-place one must give the same matrix, bit for bit.
    fn affinities_with_transpose(t: &Csr) -> Csr {
        let n = t.nrows();
        let tt = t.transpose();
        let total: f64 = (0..n).map(|r| t.row_sum(r)).sum::<f64>() * 2.0;
        let scale = if total > 0.0 { 1.0 / total } else { 0.0 };
        let rows: Vec<Vec<(u32, f32)>> = (0..n)
            .map(|r| {
                let (c1, v1) = t.row(r);
                let (c2, v2) = tt.row(r);
                let mut out = Vec::new();
                let (mut i, mut j) = (0, 0);
                while i < c1.len() || j < c2.len() {
                    let (c, v) = if j == c2.len() || (i < c1.len() && c1[i] < c2[j]) {
                        i += 1;
                        (c1[i - 1], v1[i - 1] as f64)
                    } else if i == c1.len() || c2[j] < c1[i] {
                        j += 1;
                        (c2[j - 1], v2[j - 1] as f64)
                    } else {
                        i += 1;
                        j += 1;
                        (c1[i - 1], v1[i - 1] as f64 + v2[j - 1] as f64)
                    };
                    if c as usize != r {
                        out.push((c, (v * scale) as f32));
                    }
                }
                out
            })
            .collect();
        Csr::from_rows(rows, n)
    }

    #[test]
    fn symmetrisation_of_a_hand_built_unsorted_row_reads_every_value() {
        // Row 0 lists its columns out of order; Tᵀ's values are still found.
        let t = Csr {
            row_ptr: vec![0, 2, 3, 3],
            cols: vec![2, 1, 0],
            vals: vec![0.25, 0.75, 1.0],
            ncols: 3,
        };
        let p = affinities_from_transition(&t);
        let total: f32 = p.vals.iter().sum();
        assert!((total - 1.0).abs() < 1e-6, "P sums to {total}");
        assert!(p.vals.iter().all(|&v| v > 0.0), "{p:?}");
    }

    #[test]
    fn symmetrisation_in_place_keeps_the_bits_of_the_transposing_one() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        // Over one block of rows and under it; empty rows, diagonal entries, one-way and
        // two-way links, and values from 1e-30 to 1.
        for n in [0, 1, 2, 7, 300, (1 << 14) + 5] {
            let rows: Vec<Vec<(u32, f32)>> = (0..n)
                .map(|r| {
                    let len = if r % 5 == 0 {
                        0
                    } else {
                        rng.random_range(1..12)
                    };
                    (0..len)
                        .map(|_| {
                            let c = if rng.random_bool(0.1) {
                                r
                            } else {
                                rng.random_range(0..n)
                            };
                            (c as u32, 10f32.powf(-rng.random_range(0.0..30.0f32)))
                        })
                        .collect()
                })
                .collect();
            let t = Csr::from_rows(rows, n);
            let p = affinities_from_transition(&t);
            assert_eq!(p, affinities_with_transpose(&t), "n = {n}");
            for r in 0..n {
                assert!(!p.row(r).0.contains(&(r as u32)), "diagonal kept at {r}");
            }
        }
    }

    fn two_clusters(n: usize) -> (Csr, Vec<[f32; 2]>) {
        // Two groups: every point is tied to the others of its group.
        let half = n / 2;
        let rows = (0..n)
            .map(|i| {
                let group = if i < half { 0..half } else { half..n };
                group
                    .filter(|&j| j != i)
                    .map(|j| (j as u32, 1.0))
                    .collect::<Vec<_>>()
            })
            .collect::<Vec<_>>();
        let rows = rows
            .into_iter()
            .map(|r| {
                let len = r.len() as f32;
                r.into_iter().map(|(j, v)| (j, v / len)).collect()
            })
            .collect();
        let t = Csr::from_rows(rows, n);
        let init = (0..n)
            .map(|i| {
                let a = i as f32 * 2.399;
                [1e-4 * a.cos(), 1e-4 * a.sin()]
            })
            .collect();
        (affinities_from_transition(&t), init)
    }

    #[test]
    fn affinities_are_symmetric_and_sum_to_one() {
        let (p, _) = two_clusters(10);
        let total: f64 = (0..10).map(|r| p.row_sum(r)).sum();
        assert!((total - 1.0).abs() < 1e-6);
        assert_eq!(p, p.transpose());
    }

    #[test]
    fn separates_two_groups_with_both_repulsions() {
        for repulsion in [Repulsion::BarnesHut, Repulsion::Fft] {
            let (p, init) = two_clusters(60);
            let params = TsneParams {
                repulsion,
                ..Default::default()
            };
            let e = embed(&p, &init, &params, "test", &super::super::NoProgress).unwrap();
            let centre = |r: std::ops::Range<usize>| {
                let c = r.clone().fold([0.0, 0.0], |m, i| {
                    [m[0] + e.positions[i][0], m[1] + e.positions[i][1]]
                });
                [c[0] / r.len() as f32, c[1] / r.len() as f32]
            };
            let (a, b) = (centre(0..30), centre(30..60));
            let gap = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            let spread = (0..30)
                .map(|i| {
                    ((e.positions[i][0] - a[0]).powi(2) + (e.positions[i][1] - a[1]).powi(2)).sqrt()
                })
                .fold(0f32, f32::max);
            assert!(
                gap > 2.0 * spread,
                "{repulsion:?}: gap {gap}, spread {spread}"
            );
            // Not clamped: Z's error (< 1 %, next test) may move it below 0 by ln 0.99.
            assert!(
                e.kl_divergence.is_finite() && e.kl_divergence >= 0.99f64.ln(),
                "{repulsion:?}: KL {}",
                e.kl_divergence
            );
        }
    }

    #[test]
    fn kl_divergence_is_reported_as_it_is_even_when_negative() {
        // Two points: P = Q = ½ each way with the exact Z = 2 q̃, so KL = 0. A Z that is 1 %
        // too small (the size of the approximate repulsion's error) makes every q 1 % too
        // large and the estimate ln 0.99 < 0: reported, not clamped to 0.
        let p = Csr::from_rows(vec![vec![(1, 0.5)], vec![(0, 0.5)]], 2);
        let y = [[0.0, 0.0], [0.3, -0.4]];
        let exact_z = 2.0 / (1.0 + 0.25);
        let kl = kl_divergence(&p, &y, exact_z);
        assert!(kl.abs() < 1e-12, "exact Z: {kl}");
        let kl = kl_divergence(&p, &y, exact_z * 0.99);
        assert!((kl - 0.99f64.ln()).abs() < 1e-12, "Z 1 % low: {kl}");
        assert!(kl < 0.0);
    }

    #[test]
    fn fft_and_barnes_hut_agree_on_forces() {
        let y: Vec<[f64; 2]> = (0..500)
            .map(|i| {
                let a = i as f64 * 2.399;
                let r = (i as f64).sqrt();
                [r * a.cos(), r * a.sin() * 0.7]
            })
            .collect();
        let exact = bh::repulsive_forces(&y, 0.0);
        let approx = fft::repulsive_forces(&y, 3, 50);
        let fine = fft::repulsive_forces(&y, 5, 100);
        let tree = bh::repulsive_forces(&y, 0.5);
        // openTSNE's defaults (3 nodes, ≥ 50 boxes) are accurate to about 1 %; finer grids
        // converge to the exact sum.
        let rel = |a: f64| (a - exact.z).abs() / exact.z;
        assert!(rel(approx.z) < 1e-2, "{} {}", approx.z, exact.z);
        assert!(rel(fine.z) < 1e-4, "{} {}", fine.z, exact.z);
        assert!(
            (tree.z - exact.z).abs() / exact.z < 1e-2,
            "{} {}",
            tree.z,
            exact.z
        );
        let norm: f64 = exact.forces.iter().map(|f| f[0].abs() + f[1].abs()).sum();
        let err = |f: &RepulsiveForces| {
            f.forces
                .iter()
                .zip(&exact.forces)
                .map(|(a, b)| (a[0] - b[0]).abs() + (a[1] - b[1]).abs())
                .sum::<f64>()
                / norm
        };
        eprintln!(
            "fft error {} fine {} bh {}",
            err(&approx),
            err(&fine),
            err(&tree)
        );
        assert!(err(&approx) < 5e-2, "fft error {}", err(&approx));
        assert!(err(&fine) < 1e-3, "fine fft error {}", err(&fine));
        assert!(err(&tree) < 5e-2, "bh error {}", err(&tree));
    }
}
