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
