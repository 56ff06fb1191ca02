//! Deterministic PCA initialisation (openTSNE's): the first two principal components of the
//! points' attributes, scaled so that the first has standard deviation 1e-4.

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};

/// Target standard deviation of the first coordinate.
const INIT_STD: f64 = 1e-4;
/// Points summed per block; fixed, so the sums do not depend on the thread count.
const BLOCK: usize = 4096;

/// Eigen-decomposition of a symmetric matrix by cyclic Jacobi rotations; returns the
/// eigenvalues and the eigenvectors as columns (`vectors[row * n + col]`).
fn symmetric_eigen(mut a: Vec<f64>, n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    for _sweep in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j] * a[i * n + j])
            .sum();
        let scale: f64 = (0..n).map(|i| a[i * n + i] * a[i * n + i]).sum::<f64>();
        if off <= 1e-30 * scale.max(f64::MIN_POSITIVE) {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| a[i * n + i]).collect(), v)
}

/// PCA positions of the `points` rows of `attributes` (row-major, `channels` wide), scaled to
/// std 1e-4 along the first component. A coordinate without variance (identical points, one
/// channel) is filled from a normal distribution seeded by `seed` instead, so that t-SNE can
/// still move the points apart.
pub fn pca_initialisation(attributes: &[f32], channels: usize, seed: u64) -> Vec<[f32; 2]> {
    let n = attributes.len().checked_div(channels).unwrap_or(0);
    let d = channels;
    let mut out = vec![[0.0f64; 2]; n];
    if n > 0 {
        let blocks: Vec<Vec<f64>> = attributes[..n * d]
            .chunks(BLOCK * d)
            .map(|b| {
                let mut s = vec![0.0; d];
                for row in b.chunks(d) {
                    for (acc, &x) in s.iter_mut().zip(row) {
                        *acc += x as f64;
                    }
                }
                s
            })
            .collect();
        let mean: Vec<f64> = (0..d)
            .map(|c| blocks.iter().map(|b| b[c]).sum::<f64>() / n as f64)
            .collect();
        let mut cov = vec![0.0; d * d];
        for b in attributes[..n * d].chunks(BLOCK * d) {
            let mut block = vec![0.0; d * d];
            for row in b.chunks(d) {
                for i in 0..d {
                    let xi = row[i] as f64 - mean[i];
                    for j in i..d {
                        block[i * d + j] += xi * (row[j] as f64 - mean[j]);
                    }
                }
            }
            for (c, b) in cov.iter_mut().zip(&block) {
                *c += b;
            }
        }
        for i in 0..d {
            for j in 0..i {
                cov[i * d + j] = cov[j * d + i];
            }
        }
        let (values, vectors) = symmetric_eigen(cov, d);
        let mut order: Vec<usize> = (0..d).collect();
        order.sort_by(|&a, &b| values[b].total_cmp(&values[a]).then(a.cmp(&b)));
        for (slot, &component) in order.iter().take(2).enumerate() {
            let mut axis: Vec<f64> = (0..d).map(|r| vectors[r * d + component]).collect();
            // The sign of an eigenvector is arbitrary: fix it so the result is reproducible.
            let largest = axis
                .iter()
                .copied()
                .fold(0.0f64, |m, x| if x.abs() > m.abs() { x } else { m });
            if largest < 0.0 {
                axis.iter_mut().for_each(|x| *x = -*x);
            }
            for (p, row) in out.iter_mut().zip(attributes.chunks(d)) {
                p[slot] = row
                    .iter()
                    .zip(&axis)
                    .zip(&mean)
                    .map(|((&x, a), m)| (x as f64 - m) * a)
                    .sum();
            }
        }
    }
    let std = |slot: usize| {
        let m = out.iter().map(|p| p[slot]).sum::<f64>() / n.max(1) as f64;
        (out.iter().map(|p| (p[slot] - m).powi(2)).sum::<f64>() / n.max(1) as f64).sqrt()
    };
    let scale_first = std(0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let first_ok = scale_first > 0.0 && scale_first.is_finite();
    let second_ok = std(1) > 1e-12 * scale_first && std(1).is_finite();
    for p in &mut out {
        for (slot, ok) in [(0, first_ok), (1, second_ok)] {
            p[slot] = if ok {
                p[slot] / scale_first * INIT_STD
            } else {
                let r: f64 = StandardNormal.sample(&mut rng);
                r * INIT_STD
            };
        }
    }
    out.iter().map(|p| [p[0] as f32, p[1] as f32]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn principal_axis_comes_first_and_is_scaled() {
        // Points along (1, 1, 0) with a little spread along (0, 0, 1).
        let attrs: Vec<f32> = (0..100)
            .flat_map(|i| {
                let t = i as f32 - 50.0;
                [t, t, 0.01 * (i % 7) as f32]
            })
            .collect();
        let init = pca_initialisation(&attrs, 3, 1);
        let s: f64 = (init.iter().map(|p| (p[0] as f64).powi(2)).sum::<f64>() / 100.0).sqrt();
        assert!((s - 1e-4).abs() < 1e-7, "{s}");
        // Monotone along the first component, sign fixed.
        assert!(init.windows(2).all(|w| w[1][0] > w[0][0]));
        assert_eq!(init, pca_initialisation(&attrs, 3, 1));
    }

    #[test]
    fn identical_points_get_a_seeded_spread() {
        let attrs = vec![0.5f32; 40];
        let a = pca_initialisation(&attrs, 4, 3);
        assert_eq!(a.len(), 10);
        assert!(a.iter().all(|p| p[0].is_finite() && p[1].is_finite()));
        assert!(a.windows(2).any(|w| w[0] != w[1]));
        assert_eq!(a, pca_initialisation(&attrs, 4, 3));
        assert_ne!(a, pca_initialisation(&attrs, 4, 4));
    }
}
