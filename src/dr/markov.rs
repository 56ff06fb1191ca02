//! Scale 0 of the hierarchy: the finite Markov chain over all voxels, one row per voxel with a
//! Gaussian kernel over its k nearest neighbours, calibrated to a perplexity.

use super::knn::KnnGraph;
use super::sparse::Csr;
use rayon::prelude::*;

/// How the calibration of each row went.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct CalibrationReport {
    /// Rows whose binary search met the entropy tolerance.
    pub converged: usize,
    /// Rows that fell back to uniform weights 1/k (e.g. all neighbours at one distance).
    pub uniform_fallback: usize,
}

const MAX_ITERATIONS: usize = 200;
const TOLERANCE: f64 = 1e-5;

/// Gaussian weights over `sq_distances` whose entropy is ln(perplexity); `None` when the
/// binary search on the precision β does not reach it.
pub fn calibrate_row(sq_distances: &[f32], perplexity: f64, out: &mut [f64]) -> bool {
    let k = sq_distances.len();
    let target = perplexity.max(1.0).min(k as f64).ln();
    let d_min = sq_distances.iter().copied().fold(f32::INFINITY, f32::min) as f64;
    let (mut beta, mut lo, mut hi) = (1.0f64, 0.0f64, f64::INFINITY);
    // Distances relative to the nearest keep exp() in range for any data scale.
    let scale = sq_distances
        .iter()
        .map(|&d| d as f64 - d_min)
        .fold(0.0f64, f64::max);
    // NaN-safe: a range that is not positive (or not a number) cannot be calibrated.
    if scale.is_nan() || scale <= 0.0 {
        return false;
    }
    for _ in 0..MAX_ITERATIONS {
        let mut sum = 0.0;
        let mut weighted = 0.0;
        for (o, &d) in out.iter_mut().zip(sq_distances) {
            let x = (d as f64 - d_min) / scale;
            *o = (-beta * x).exp();
            sum += *o;
            weighted += *o * x;
        }
        // H = ln Σ + β Σ p x / Σ, the entropy of the normalised row.
        let entropy = sum.ln() + beta * weighted / sum;
        if (entropy - target).abs() < TOLERANCE {
            out.iter_mut().for_each(|o| *o /= sum);
            return true;
        }
        if entropy > target {
            lo = beta;
            beta = if hi.is_finite() {
                (beta + hi) / 2.0
            } else {
                beta * 2.0
            };
        } else {
            hi = beta;
            beta = (beta + lo) / 2.0;
        }
    }
    false
}

/// T⁰: row-stochastic, not symmetrised, perplexity `perplexity` (k/3 by default).
pub fn transition_matrix(graph: &KnnGraph, perplexity: f64) -> (Csr, CalibrationReport) {
    let k = graph.k;
    let rows: Vec<(Vec<(u32, f32)>, bool)> = (0..graph.n)
        .into_par_iter()
        .map_init(
            || vec![0f64; k],
            |buf, i| {
                let (nbrs, dist) = graph.row(i);
                if nbrs.is_empty() {
                    return (Vec::new(), true);
                }
                let w = &mut buf[..nbrs.len()];
                let ok = calibrate_row(dist, perplexity, w);
                if !ok {
                    w.iter_mut().for_each(|x| *x = 1.0 / nbrs.len() as f64);
                }
                let row = nbrs
                    .iter()
                    .zip(w.iter())
                    .map(|(&j, &p)| (j, p as f32))
                    .collect();
                (row, ok)
            },
        )
        .collect();
    let converged = rows.iter().filter(|r| r.1).count();
    let report = CalibrationReport {
        converged,
        uniform_fallback: graph.n - converged,
    };
    (
        Csr::from_rows(rows.into_iter().map(|r| r.0).collect(), graph.n),
        report,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entropy(p: &[f64]) -> f64 {
        -p.iter()
            .filter(|&&x| x > 0.0)
            .map(|x| x * x.ln())
            .sum::<f64>()
    }

    #[test]
    fn calibrated_rows_hit_the_perplexity_at_any_scale() {
        for scale in [1e-30f32, 1e-6, 1.0, 1e6, 1e30] {
            let d: Vec<f32> = (1..=30).map(|i| (i as f32) * scale).collect();
            let mut p = vec![0.0; 30];
            assert!(calibrate_row(&d, 10.0, &mut p), "scale {scale}");
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            assert!((entropy(&p) - 10f64.ln()).abs() < 1e-4, "scale {scale}");
        }
    }

    #[test]
    fn equal_distances_fall_back() {
        let mut p = vec![0.0; 5];
        assert!(!calibrate_row(&[0.0; 5], 2.0, &mut p));
        assert!(!calibrate_row(&[3.0; 5], 2.0, &mut p));
    }
}
