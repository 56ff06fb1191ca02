//! Scale 0 of the hierarchy: the finite Markov chain over all voxels, one row per voxel with a
//! Gaussian kernel over its k nearest neighbours, calibrated to a perplexity.

use super::knn::KnnGraph;
use super::sparse::{canonical_row, Csr};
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
    check_graph(graph, perplexity)?;
    let k = graph.k;
    let (t0, converged) = Csr::from_row_fn(
        graph.n,
        graph.n,
        || vec![0f64; k],
        |buf, i| {
            let (nbrs, dist) = graph.row(i);
            let w = &mut buf[..nbrs.len()];
            let ok = calibrate_or_uniform(dist, perplexity, w);
            let row = nbrs.iter().zip(w.iter()).map(|(&j, &p)| (j, p as f32));
            (row.collect(), ok)
        },
    );
    Ok((t0, report(&converged)))
}

/// [`transition_matrix`] of a graph needed for nothing else: each row's neighbours become the
/// chain's columns and its distances the chain's values in place, so the two are never held
/// at once (4.3 GB each at the thesis size). The same chain, bit for bit.
pub fn transition_matrix_from_owned(
    graph: KnnGraph,
    perplexity: f64,
) -> Result<(Csr, CalibrationReport), CalibrationError> {
    check_graph(&graph, perplexity)?;
    let KnnGraph {
        n,
        k,
        mut neighbours,
        sq_distances: mut vals,
    } = graph;
    if k == 0 {
        let rows = vec![Vec::new(); n];
        return Ok((Csr::from_rows(rows, n), report(&vec![true; n])));
    }
    // Each row calibrated, then sorted by column with repeats summed as `Csr::from_rows`
    // does; `kept` is its length after that (k unless a neighbour repeats).
    let rows: Vec<(bool, usize)> = neighbours
        .par_chunks_mut(k)
        .zip(vals.par_chunks_mut(k))
        .map_init(
            || vec![0f64; k],
            |buf, (nbrs, dist)| {
                let ok = calibrate_or_uniform(dist, perplexity, buf);
                let row = nbrs.iter().zip(buf.iter()).map(|(&j, &p)| (j, p as f32));
                let row = canonical_row(row.collect());
                for (slot, &(j, p)) in row.iter().enumerate() {
                    (nbrs[slot], dist[slot]) = (j, p);
                }
                (ok, row.len())
            },
        )
        .collect();
    let mut row_ptr = Vec::with_capacity(n + 1);
    row_ptr.push(0);
    let mut end = 0;
    for (r, &(_, kept)) in rows.iter().enumerate() {
        // Rows shrink only where a neighbour repeats: close the gaps they leave.
        if end != r * k {
            neighbours.copy_within(r * k..r * k + kept, end);
            vals.copy_within(r * k..r * k + kept, end);
        }
        end += kept;
        row_ptr.push(end);
    }
    neighbours.truncate(end);
    vals.truncate(end);
    let converged: Vec<bool> = rows.iter().map(|r| r.0).collect();
    let t0 = Csr {
        row_ptr,
        cols: neighbours,
        vals,
        ncols: n,
    };
    Ok((t0, report(&converged)))
}

/// Refuses a perplexity outside [1, k] and, naming the first in index order (the same on any
/// thread count), a squared distance that is not finite and non-negative.
fn check_graph(graph: &KnnGraph, perplexity: f64) -> Result<(), CalibrationError> {
    let k = graph.k;
    check_perplexity(perplexity, k)?;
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
    Ok(())
}

/// The calibrated weights of a row of checked distances into `w`, or uniform weights where
/// the search did not converge; whether it did (an empty row counts as converged).
fn calibrate_or_uniform(dist: &[f32], perplexity: f64, w: &mut [f64]) -> bool {
    if dist.is_empty() {
        return true;
    }
    let ok = calibrate_row(dist, perplexity, w).expect("distances checked before");
    if !ok {
        w.iter_mut().for_each(|x| *x = 1.0 / dist.len() as f64);
    }
    ok
}

fn report(converged: &[bool]) -> CalibrationReport {
    let converged_rows = converged.iter().filter(|&&c| c).count();
    CalibrationReport {
        converged: converged_rows,
        uniform_fallback: converged.len() - converged_rows,
    }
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

    /// The chain made in the graph's own buffers is the one made beside it, bit for bit,
    /// with repeated neighbours (rows shrink), rows at one distance (uniform fallback), no
    /// neighbours at all, and bad distances refused alike.
    #[test]
    fn chain_from_an_owned_graph_is_the_chain_beside_it() {
        let (n, k) = (9, 4);
        let mut neighbours: Vec<u32> = (0..n * k).map(|i| ((i * 5 + 1) % n) as u32).collect();
        let mut sq_distances: Vec<f32> = (0..n * k).map(|i| (i % k) as f32 * 0.7 + 0.1).collect();
        neighbours[2 * k + 1] = neighbours[2 * k + 3];
        neighbours[5 * k..6 * k].copy_from_slice(&[3, 3, 3, 1]);
        sq_distances[7 * k..8 * k].fill(2.0);
        let graph = KnnGraph {
            n,
            k,
            neighbours,
            sq_distances,
        };
        let beside = transition_matrix(&graph, 2.0).unwrap();
        let owned = transition_matrix_from_owned(graph.clone(), 2.0).unwrap();
        assert_eq!(owned, beside);
        assert_eq!(owned.0.row(5).0, &[1, 3]);
        assert_eq!(owned.1.uniform_fallback, 1);
        let empty = KnnGraph {
            n: 3,
            k: 0,
            neighbours: Vec::new(),
            sq_distances: Vec::new(),
        };
        assert_eq!(
            transition_matrix_from_owned(empty.clone(), 1.0).unwrap(),
            transition_matrix(&empty, 1.0).unwrap()
        );
        let mut bad = graph;
        bad.sq_distances[6] = f32::NAN;
        // NaN is not equal to itself: the errors are compared by what they say.
        assert_eq!(
            transition_matrix_from_owned(bad.clone(), 2.0)
                .unwrap_err()
                .to_string(),
            transition_matrix(&bad, 2.0).unwrap_err().to_string()
        );
    }

    #[test]
    fn equal_distances_fall_back() {
        let mut p = vec![0.0; 5];
        assert!(!calibrate_row(&[0.0; 5], 2.0, &mut p).unwrap());
        assert!(!calibrate_row(&[3.0; 5], 2.0, &mut p).unwrap());
    }
}
