//! The memory a hierarchy build needs at its peak, estimated from its size before it starts
//! (issue 19: a build that cannot fit is refused at once instead of being killed an hour in).
//!
//! The peak was level 1's influence walks and next transition matrix, when the kNN graph, the
//! scale-0 chain, level 1's influence matrix and its transpose were alive together: about
//! [`PEAK_PER_KNN_ENTRY`] bytes per kNN entry (n × k) besides the attributes. The coarser
//! levels are a fraction of level 1 and never set the peak. Calibrated on the peaks measured
//! by `bench` and `/usr/bin/time -v`: 17.19 GiB (heap) for the 194×175×175 × 26 phantom at
//! k = 90 (estimate 18.7 GiB), 3.33 / 0.81 GiB (resident) for the MNI152 template at 2 mm,
//! unmasked / masked, 1 channel, k = 90 (estimates 3.42 / 0.87 GiB): the estimate is 3–9 %
//! above what was measured. Those peaks are of the code before 2026-12-24, whose stages
//! held what the next no longer needed. The build now lets go of it and peaked at 9.34 GiB
//! resident for the thesis size's chain, levels and save
//! (`benches/results/2026-12-24-hierarchy-memory/`), so the estimate errs high. It refuses some
//! builds that would fit, never one that would not, until it is calibrated again on fresh
//! builds measured stage by stage.

/// Bytes at the build's peak per kNN entry (neighbour index and distance are 8 bytes each
/// in the graph; the chain, the influence rows and the descent's lists hold the rest).
pub const PEAK_PER_KNN_ENTRY: f64 = 36.0;
/// Bytes per voxel besides the kNN entries and attributes (per-voxel arrays of the walks).
pub const PEAK_PER_VOXEL: f64 = 32.0;
/// Allocations that do not grow with the data.
pub const PEAK_FIXED: f64 = 64.0 * 1024.0 * 1024.0;

/// Estimated peak bytes of building the hierarchy of `voxels` × `channels` attributes with `k`
/// neighbours per voxel (at most `voxels − 1` are used), the attributes included.
pub fn build_peak_bytes(voxels: usize, channels: usize, k: usize) -> f64 {
    let k = k.min(voxels.saturating_sub(1)) as f64;
    let n = voxels as f64;
    n * channels as f64 * 4.0 + n * k * PEAK_PER_KNN_ENTRY + n * PEAK_PER_VOXEL + PEAK_FIXED
}

/// The most voxels whose build fits in `budget` bytes with `channels` and `k`.
pub fn voxels_within(budget: f64, channels: usize, k: usize) -> usize {
    let per_voxel = channels as f64 * 4.0 + k as f64 * PEAK_PER_KNN_ENTRY + PEAK_PER_VOXEL;
    ((budget - PEAK_FIXED).max(0.0) / per_voxel) as usize
}

/// The largest k whose build of `voxels` × `channels` fits in `budget` bytes (0 when even
/// no neighbours would fit).
pub fn k_within(budget: f64, voxels: usize, channels: usize) -> usize {
    let n = voxels.max(1) as f64;
    let rest = budget - PEAK_FIXED - n * (channels as f64 * 4.0 + PEAK_PER_VOXEL);
    (rest.max(0.0) / (n * PEAK_PER_KNN_ENTRY)) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

    #[test]
    fn matches_the_measured_peaks_from_above() {
        // (voxels, channels, measured GiB) of the builds the constants were taken from.
        for (n, d, measured) in [
            (5_941_250, 26, 17.19),
            (1_100_385, 1, 3.33),
            (265_258, 1, 0.81),
        ] {
            let estimate = build_peak_bytes(n, d, 90) / GIB;
            assert!(
                estimate >= measured && estimate <= measured * 1.12,
                "{n} voxels: estimate {estimate:.2} GiB, measured {measured}"
            );
        }
    }

    #[test]
    fn inverses_agree_with_the_estimate() {
        let budget = 8.0 * GIB;
        let n = voxels_within(budget, 26, 90);
        assert!(build_peak_bytes(n, 26, 90) <= budget);
        assert!(build_peak_bytes(n + 1000, 26, 90) > budget);
        let k = k_within(budget, 1_000_000, 26);
        assert!(build_peak_bytes(1_000_000, 26, k) <= budget);
        assert!(build_peak_bytes(1_000_000, 26, k + 1) > budget);
        assert_eq!(k_within(1.0, 1_000_000, 26), 0);
        // k beyond the voxels is capped as the build caps it.
        assert_eq!(build_peak_bytes(10, 2, 500), build_peak_bytes(10, 2, 9));
    }
}
