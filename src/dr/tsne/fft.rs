//! FFT-accelerated interpolation of the repulsive forces (FIt-SNE, Linderman et al. 2019):
//! charges are spread onto a regular grid by Lagrange interpolation inside equal boxes, the
//! squared Cauchy kernel is applied to the grid as a convolution by FFT, and the potentials
//! are interpolated back. Cost O(N + G log G) per iteration for G grid nodes.

use super::RepulsiveForces;
use rayon::prelude::*;
use rustfft::{num_complex::Complex, Fft, FftPlanner};
use std::cell::RefCell;
use std::sync::Arc;

thread_local! {
    // Plans are reused across iterations; the grid size changes only now and then.
    static PLANNER: RefCell<FftPlanner<f64>> = RefCell::new(FftPlanner::new());
}

/// At most this many boxes per dimension: an embedding that has spread very far gets wider
/// boxes (less accurate near field) rather than a grid of gigabytes.
const MAX_BOXES: usize = 400;

/// Rows transformed per parallel task.
const ROWS_PER_TASK: usize = 8;

/// The smallest integer ≥ `n` whose prime factors are 2, 3 and 5 (fast FFT sizes).
fn smooth_at_least(n: usize) -> usize {
    let mut m = n.max(1);
    loop {
        let mut r = m;
        for f in [2, 3, 5] {
            while r.is_multiple_of(f) {
                r /= f;
            }
        }
        if r == 1 {
            return m;
        }
        m += 1;
    }
}

fn rows_fft(data: &mut [Complex<f64>], fft: &Arc<dyn Fft<f64>>, width: usize) {
    data.par_chunks_mut(width * ROWS_PER_TASK)
        .for_each(|rows| fft.process(rows));
}

fn transpose(src: &[Complex<f64>], dst: &mut [Complex<f64>], m: usize) {
    dst.par_chunks_mut(m).enumerate().for_each(|(r, row)| {
        for (c, v) in row.iter_mut().enumerate() {
            *v = src[c * m + r];
        }
    });
}

/// 2D transform of an m × m grid. Forward leaves the spectrum transposed and inverse expects
/// it so, which saves two transpositions; products of spectra are taken in that layout.
fn fft2(
    data: &mut Vec<Complex<f64>>,
    scratch: &mut Vec<Complex<f64>>,
    fft: &Arc<dyn Fft<f64>>,
    m: usize,
) {
    rows_fft(data, fft, m);
    transpose(data, scratch, m);
    rows_fft(scratch, fft, m);
    std::mem::swap(data, scratch);
}

/// Lagrange basis weights of `p` equispaced nodes (at (k + ½)/p) at the relative position `u`.
fn lagrange(u: f64, p: usize, out: &mut [f64]) {
    for (k, w) in out.iter_mut().enumerate().take(p) {
        let tk = (k as f64 + 0.5) / p as f64;
        let mut v = 1.0;
        for j in 0..p {
            if j != k {
                let tj = (j as f64 + 0.5) / p as f64;
                v *= (u - tj) / (tk - tj);
            }
        }
        *w = v;
    }
}

/// Repulsive forces by FFT interpolation with `p` nodes per box and at least `min_intervals`
/// boxes per dimension (boxes are at most one embedding unit wide, as in openTSNE).
pub(crate) fn repulsive_forces(y: &[[f64; 2]], p: usize, min_intervals: usize) -> RepulsiveForces {
    let points = y.len();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for q in y {
        for d in 0..2 {
            lo[d] = lo[d].min(q[d]);
            hi[d] = hi[d].max(q[d]);
        }
    }
    // Work in coordinates centred on the box: the forces come out as differences of
    // potentials weighted by the coordinates, which lose less precision near the origin.
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-9);
    let lo = -span / 2.0;
    let y: Vec<[f64; 2]> = y
        .par_iter()
        .map(|q| [q[0] - centre[0], q[1] - centre[1]])
        .collect();
    // Boxes of at most one unit (openTSNE's rule), but no more than 2√N per dimension: a few
    // points that have drifted far apart gain nothing from a huge grid.
    let cap = MAX_BOXES
        .min(((points as f64).sqrt() * 2.0) as usize)
        .max(min_intervals);
    let boxes = smooth_at_least((span.ceil() as usize).clamp(min_intervals, cap));
    let h = span / boxes as f64;
    let n = boxes * p;
    let m = 2 * n;

    // Each point's box and interpolation weights along x and y.
    let mut cell = vec![[0usize; 2]; points];
    let mut weights = vec![0.0f64; points * 2 * p];
    cell.par_iter_mut()
        .zip(weights.par_chunks_mut(2 * p))
        .zip(y.par_iter())
        .for_each(|((c, w), q)| {
            for d in 0..2 {
                let t = (q[d] - lo) / h;
                let b = (t.floor().max(0.0) as usize).min(boxes - 1);
                c[d] = b;
                lagrange(t - b as f64, p, &mut w[d * p..(d + 1) * p]);
            }
        });

    // Charges 1, yx, yy, |y|² packed in pairs as real and imaginary parts: the kernel is real,
    // so one complex convolution carries two real ones.
    let zero = Complex::new(0.0, 0.0);
    let mut a = vec![zero; m * m];
    let mut b = vec![zero; m * m];
    for i in 0..points {
        let (wx, wy) = weights[i * 2 * p..(i + 1) * 2 * p].split_at(p);
        let q = y[i];
        let ca = Complex::new(1.0, q[0]);
        let cb = Complex::new(q[1], q[0] * q[0] + q[1] * q[1]);
        for (ky, &vy) in wy.iter().enumerate() {
            let row = (cell[i][1] * p + ky) * m + cell[i][0] * p;
            for (kx, &vx) in wx.iter().enumerate() {
                let w = vx * vy;
                a[row + kx] += ca * w;
                b[row + kx] += cb * w;
            }
        }
    }

    let delta = h / p as f64;
    let offset = |i: usize| -> Option<f64> {
        match i.cmp(&n) {
            std::cmp::Ordering::Less => Some(i as f64),
            std::cmp::Ordering::Greater => Some(i as f64 - m as f64),
            std::cmp::Ordering::Equal => None,
        }
    };
    let mut kernel = vec![zero; m * m];
    kernel.par_chunks_mut(m).enumerate().for_each(|(r, row)| {
        if let Some(dy) = offset(r) {
            for (c, v) in row.iter_mut().enumerate() {
                if let Some(dx) = offset(c) {
                    let d2 = (dx * dx + dy * dy) * delta * delta;
                    let k = 1.0 / (1.0 + d2);
                    *v = Complex::new(k * k, 0.0);
                }
            }
        }
    });

    let (forward, inverse) = PLANNER.with(|pl| {
        let mut pl = pl.borrow_mut();
        (pl.plan_fft_forward(m), pl.plan_fft_inverse(m))
    });
    let mut scratch = vec![zero; m * m];
    fft2(&mut kernel, &mut scratch, &forward, m);
    for grid in [&mut a, &mut b] {
        fft2(grid, &mut scratch, &forward, m);
        grid.par_iter_mut()
            .zip(kernel.par_iter())
            .for_each(|(g, k)| *g *= *k);
        fft2(grid, &mut scratch, &inverse, m);
    }
    let norm = 1.0 / (m * m) as f64;

    let per_point: Vec<([f64; 2], f64)> = (0..points)
        .into_par_iter()
        .map(|i| {
            let (wx, wy) = weights[i * 2 * p..(i + 1) * 2 * p].split_at(p);
            let (mut pa, mut pb) = (zero, zero);
            for (ky, &vy) in wy.iter().enumerate() {
                let row = (cell[i][1] * p + ky) * m + cell[i][0] * p;
                for (kx, &vx) in wx.iter().enumerate() {
                    let w = vx * vy;
                    pa += a[row + kx] * w;
                    pb += b[row + kx] * w;
                }
            }
            let (phi0, phi1, phi2, phi3) = (pa.re * norm, pa.im * norm, pb.re * norm, pb.im * norm);
            let q = y[i];
            let force = [q[0] * phi0 - phi1, q[1] * phi0 - phi2];
            let z =
                (1.0 + q[0] * q[0] + q[1] * q[1]) * phi0 - 2.0 * (q[0] * phi1 + q[1] * phi2) + phi3;
            (force, z)
        })
        .collect();
    RepulsiveForces {
        z: per_point.iter().map(|p| p.1).sum::<f64>() - points as f64,
        forces: per_point.into_iter().map(|p| p.0).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smooth_sizes() {
        assert_eq!(smooth_at_least(50), 50);
        assert_eq!(smooth_at_least(49), 50);
        assert_eq!(smooth_at_least(97), 100);
        assert_eq!(smooth_at_least(0), 1);
    }

    #[test]
    fn lagrange_weights_sum_to_one_and_interpolate_nodes() {
        let mut w = [0.0; 3];
        for u in [0.0, 0.3, 0.5, 1.0] {
            lagrange(u, 3, &mut w);
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
        lagrange(0.5, 3, &mut w);
        assert!((w[1] - 1.0).abs() < 1e-12 && w[0].abs() < 1e-12);
    }
}
