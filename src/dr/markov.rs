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

/// Why rows cannot be calibrated.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// The perplexity is not a number between 1 and k: a row's Gaussian can spread over at
    /// least one and at most all of its k neighbours (entropy 0 to ln k).
    #[error(
        "perplexity {perplexity} is not between 1 and k = {k}, the neighbours per point \
         (a row's Gaussian can spread over at most its k neighbours)"
    )]
    Perplexity {
        /// Asked for.
        perplexity: f64,
        /// Neighbours per point.
        k: usize,
    },
    /// A squared distance is NaN, infinite or negative.
    #[error(
        "the squared distance to neighbour {neighbour}{} is {value}; distances must be finite \
         and non-negative",
        .point.map(|p| format!(" of point {p}")).unwrap_or_default()
    )]
    Distance {
        /// The point whose row it is (`None` for a row given on its own).
        point: Option<usize>,
        /// Its place in the row.
        neighbour: usize,
        /// The value.
        value: f32,
    },
}

/// Refuses a perplexity that is not in [1, k] (any finite one ≥ 1 when k = 0: there is
/// nothing to calibrate).
pub fn check_perplexity(perplexity: f64, k: usize) -> Result<(), CalibrationError> {
    if perplexity.is_finite() && perplexity >= 1.0 && (k == 0 || perplexity <= k as f64) {
        Ok(())
    } else {
        Err(CalibrationError::Perplexity { perplexity, k })
    }
}

const MAX_ITERATIONS: usize = 200;
const TOLERANCE: f64 = 1e-5;

/// Gaussian weights over `sq_distances` whose entropy is ln(perplexity); `Ok(false)` when the
/// binary search on the precision β does not reach it. A perplexity outside [1, k] or a
/// distance that is not finite and non-negative is an error, never a silent fallback.
pub fn calibrate_row(
    sq_distances: &[f32],
    perplexity: f64,
    out: &mut [f64],
) -> Result<bool, CalibrationError> {
    let k = sq_distances.len();
    check_perplexity(perplexity, k)?;
    if let Some((neighbour, &value)) = sq_distances
        .iter()
        .enumerate()
        .find(|(_, d)| !(d.is_finite() && **d >= 0.0))
    {
        return Err(CalibrationError::Distance {
            point: None,
            neighbour,
            value,
        });
    }
    let target = perplexity.ln();
    let d_min = sq_distances.iter().copied().fold(f32::INFINITY, f32::min) as f64;
    let (mut beta, mut lo, mut hi) = (1.0f64, 0.0f64, f64::INFINITY);
    // Distances relative to the nearest keep exp() in range for any data scale.
    let scale = sq_distances
        .iter()
        .map(|&d| d as f64 - d_min)
        .fold(0.0f64, f64::max);
    // All neighbours at one distance: only the uniform row exists.
    if scale <= 0.0 {
        return Ok(false);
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
            return Ok(true);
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
    Ok(false)
}

/// T⁰: row-stochastic, not symmetrised, perplexity `perplexity` (k/3 by default; it must be
/// in [1, k], see [`check_perplexity`]). A distance that is not finite and non-negative is an
/// error naming its point.
pub fn transition_matrix(
    graph: &KnnGraph,
    perplexity: f64,
) -> Result<(Csr, CalibrationReport), CalibrationError> {
    let k = graph.k;
    check_perplexity(perplexity, k)?;
    // The first bad distance in index order, so the error is the same on any thread count.
    if let Some(at) = graph
        .sq_distances
        .par_iter()
        .position_first(|d| !(d.is_finite() && *d >= 0.0))
    {
        return Err(CalibrationError::Distance {
            point: Some(at / k.max(1)),
            neighbour: at % k.max(1),
            value: graph.sq_distances[at],
        });
    }
    let rows: Vec<(Vec<(u32, f32)>, bool)> = (0..graph.n)
        .into_par_iter()
        .map_init(
            || vec![0f64; k],
            |buf, i| {
                let (nbrs, dist) = graph.row(i);
                if nbrs.is_empty() {
                    return Ok((Vec::new(), true));
                }
                let w = &mut buf[..nbrs.len()];
                let ok = calibrate_row(dist, perplexity, w)?;
                if !ok {
                    w.iter_mut().for_each(|x| *x = 1.0 / nbrs.len() as f64);
                }
                let row = nbrs
                    .iter()
                    .zip(w.iter())
                    .map(|(&j, &p)| (j, p as f32))
                    .collect();
                Ok((row, ok))
            },
        )
        .collect::<Result<_, _>>()?;
    let converged = rows.iter().filter(|r| r.1).count();
    let report = CalibrationReport {
        converged,
        uniform_fallback: graph.n - converged,
    };
    Ok((
        Csr::from_rows(rows.into_iter().map(|r| r.0).collect(), graph.n),
        report,
    ))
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
            assert!(calibrate_row(&d, 10.0, &mut p).unwrap(), "scale {scale}");
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
            assert!((entropy(&p) - 10f64.ln()).abs() < 1e-4, "scale {scale}");
        }
    }

    #[test]
    fn equal_distances_fall_back() {
        let mut p = vec![0.0; 5];
        assert!(!calibrate_row(&[0.0; 5], 2.0, &mut p).unwrap());
        assert!(!calibrate_row(&[3.0; 5], 2.0, &mut p).unwrap());
    }
}
