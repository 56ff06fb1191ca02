//! The squared distance every kNN stage measures with, so that all of them agree to the bit.

/// Squared Euclidean distance, summed in a fixed order in 8 lanes (vectorises, and gives the
/// same bits everywhere).
#[inline(always)]
pub fn sq_dist(a: &[f32], b: &[f32]) -> f32 {
    // Fixed-size chunks let the compiler drop the bounds checks and keep the eight lanes in
    // vector registers; this is most of the descent's time.
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        let x: &[f32; 8] = x.try_into().unwrap();
        let y: &[f32; 8] = y.try_into().unwrap();
        for l in 0..8 {
            let t = x[l] - y[l];
            acc[l] += t * t;
        }
    }
    let mut tail = 0f32;
    for (x, y) in ra.iter().zip(rb) {
        let t = x - y;
        tail += t * t;
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// [`sq_dist`] written out in AVX2 for loops where the compiler splits its eight lanes into
/// shuffles (the local join's pairs): the same operations in the same order, so the same bits
/// for slices of equal length (the only kind measured).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
pub(crate) unsafe fn sq_dist_avx2(a: &[f32], b: &[f32]) -> f32 {
    use std::arch::x86_64::*;
    debug_assert_eq!(a.len(), b.len());
    let n = a.len().min(b.len());
    let chunks = n / 8;
    let mut acc = _mm256_setzero_ps();
    for c in 0..chunks {
        // SAFETY: c·8 + 8 ≤ n, within both slices.
        let (x, y) = unsafe {
            (
                _mm256_loadu_ps(a.as_ptr().add(c * 8)),
                _mm256_loadu_ps(b.as_ptr().add(c * 8)),
            )
        };
        let t = _mm256_sub_ps(x, y);
        // A multiply then an add, as the scalar lanes round (no fused multiply-add).
        acc = _mm256_add_ps(acc, _mm256_mul_ps(t, t));
    }
    // ((a0 + a4) + (a1 + a5)) + ((a2 + a6) + (a3 + a7)), as sq_dist sums its lanes.
    let s = _mm_add_ps(_mm256_castps256_ps128(acc), _mm256_extractf128_ps(acc, 1));
    let h = _mm_hadd_ps(s, s);
    let lanes = _mm_cvtss_f32(_mm_add_ss(h, _mm_movehdup_ps(h)));
    let mut tail = 0f32;
    for i in chunks * 8..n {
        let t = a[i] - b[i];
        tail += t * t;
    }
    lanes + tail
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_distance_has_the_bits_of_the_portable_one() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("skipped: this CPU has no AVX2");
            return;
        }
        let mut rng = crate::dr::walk::WalkRng::new(9, 1, 0, 0, 0);
        for d in [0usize, 1, 7, 8, 9, 16, 26, 40, 64] {
            for scale in [1e-20f32, 1e-3, 1.0, 1e3, 1e18] {
                for _ in 0..40 {
                    let a: Vec<f32> = (0..d)
                        .map(|_| (rng.next_f64() as f32 - 0.5) * scale)
                        .collect();
                    let b: Vec<f32> = (0..d)
                        .map(|_| (rng.next_f64() as f32 - 0.3) * scale)
                        .collect();
                    // SAFETY: AVX2 checked above.
                    let fast = unsafe { sq_dist_avx2(&a, &b) };
                    assert_eq!(
                        fast.to_bits(),
                        sq_dist(&a, &b).to_bits(),
                        "d {d}, scale {scale}"
                    );
                }
            }
        }
    }
}
