//! The memory a hierarchy build needs at its peak, estimated from its size before it starts
//! (issue 19: a build that cannot fit is refused at once instead of being killed an hour in).
//!
//! The build lets go of what the next stage does not need (`benches/results/
//! 2026-12-24-hierarchy-time-memory/`), so its peak is where two large things must live
//! together: level 1's influence walks and next transition matrix (the scale-0 chain as the
//! walks' cumulative sums, 8 bytes per kNN entry, beside level 1's influence matrix and its
//! transpose), with the first descent round just below it (the graph and, for the local join,
//! the round's join sets: 7.02 GiB at the thesis size with the default 40 + 40 indices a
//! point, never more than 2 k, so within this estimate for any k; the pull
//! rounds held the graph's fresh flags and the indices of the candidates entering about three
//! fifths of its rows instead). Both are about
//! [`PEAK_PER_KNN_ENTRY`] bytes per kNN entry (n × k) besides the attributes, counted twice
//! (the descent works on a copy in tree order). Calibrated on the heap peak that `bench`
//! measured for the 194×175×175 × 26 phantom at k = 90, 7.93 GiB (estimate 9.36 GiB), and the
//! resident peaks (`/usr/bin/time -v`) of the MNI152 2009a T1 at 2 mm, 1 channel, k = 90:
//! 1.55 GiB unmasked (1,100,385 voxels; estimate 1.58) and 0.36 GiB with `--mask auto`
//! (244,049 voxels; estimate 0.40). The share of landmarks differs between volumes (15 % of
//! the phantom's voxels at level 1, 6 % of the unmasked template's, 29 % of the masked one's),
//! and so does what level 1 holds per entry (13–16 bytes); the constant covers the most
//! measured, so the estimate is 2–18 % above each build.

/// Bytes at the build's peak per kNN entry (the chain's column and cumulative sum are 8; the
/// influence rows and their transpose hold the rest).
pub const PEAK_PER_KNN_ENTRY: f64 = 16.0;
/// Bytes per voxel besides the kNN entries and attributes (per-voxel arrays of the walks).
pub const PEAK_PER_VOXEL: f64 = 32.0;
/// Allocations that do not grow with the data.
pub const PEAK_FIXED: f64 = 64.0 * 1024.0 * 1024.0;

/// Bytes per attribute value: the attributes and the descent's copy of them in tree order.
const BYTES_PER_ATTRIBUTE: f64 = 8.0;

/// Estimated peak bytes of building the hierarchy of `voxels` × `channels` attributes with `k`
/// neighbours per voxel (at most `voxels − 1` are used), the attributes included.
pub fn build_peak_bytes(voxels: usize, channels: usize, k: usize) -> f64 {
    let k = k.min(voxels.saturating_sub(1)) as f64;
    let n = voxels as f64;
    n * channels as f64 * BYTES_PER_ATTRIBUTE
        + n * k * PEAK_PER_KNN_ENTRY
        + n * PEAK_PER_VOXEL
        + PEAK_FIXED
}

/// The most voxels whose build fits in `budget` bytes with `channels` and `k`.
pub fn voxels_within(budget: f64, channels: usize, k: usize) -> usize {
    let per_voxel =
        channels as f64 * BYTES_PER_ATTRIBUTE + k as f64 * PEAK_PER_KNN_ENTRY + PEAK_PER_VOXEL;
    ((budget - PEAK_FIXED).max(0.0) / per_voxel) as usize
}

/// The largest k whose build of `voxels` × `channels` fits in `budget` bytes (0 when even
/// no neighbours would fit).
pub fn k_within(budget: f64, voxels: usize, channels: usize) -> usize {
    let n = voxels.max(1) as f64;
    let rest = budget - PEAK_FIXED - n * (channels as f64 * BYTES_PER_ATTRIBUTE + PEAK_PER_VOXEL);
    (rest.max(0.0) / (n * PEAK_PER_KNN_ENTRY)) as usize
}

/// Bytes per kNN entry that the flat t-SNE baseline adds at its peak, the symmetrisation of
/// its affinities: the chain (8, made in place from the graph with its distances), the
/// transpose's pattern (4) and P (12 for a kNN graph of this kind, where about half the links
/// are mutual). Measured (resident peak above what was held before the embedding,
/// `benches/results/2026-12-25-flat-tsne/`): 0.53 GiB at the 64³ phantom (estimate 0.67) and
/// 12.43 GiB at the thesis size, 5,941,250 voxels (estimate 13.9), both at k = 90.
pub const FLAT_PEAK_PER_KNN_ENTRY: f64 = 26.0;
/// Bytes per voxel of the flat baseline's peak: the row pointers and lengths of the chain,
/// the transpose and P, and the t-SNE's per-point state.
pub const FLAT_PEAK_PER_VOXEL: f64 = 160.0;

/// Estimated peak bytes that the flat t-SNE baseline (every voxel embedded, perplexity 30
/// over the kNN graph) adds to what is held before it: the hierarchy and the volume are not
/// counted, since the caller already holds them and the memory available says so.
pub fn flat_embedding_peak_bytes(voxels: usize, k: usize) -> f64 {
    let k = k.min(voxels.saturating_sub(1)) as f64;
    let n = voxels as f64;
    n * k * FLAT_PEAK_PER_KNN_ENTRY + n * FLAT_PEAK_PER_VOXEL + PEAK_FIXED
}

/// The most voxels whose flat baseline fits in `budget` bytes with `k`.
pub fn flat_voxels_within(budget: f64, k: usize) -> usize {
    let per_voxel = k as f64 * FLAT_PEAK_PER_KNN_ENTRY + FLAT_PEAK_PER_VOXEL;
    ((budget - PEAK_FIXED).max(0.0) / per_voxel) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

    #[test]
    fn matches_the_measured_peaks_from_above() {
        // (voxels, channels, measured GiB) of the builds the constants were taken from.
        // Heap for the phantom (bench), resident for the template (1,625,300 and 378,180 kB).
        for (n, d, measured) in [
            (5_941_250, 26, 7.93),
            (1_100_385, 1, 1_625_300.0 / 1024.0 / 1024.0),
            (244_049, 1, 378_180.0 / 1024.0 / 1024.0),
        ] {
            let estimate = build_peak_bytes(n, d, 90) / GIB;
            assert!(
                estimate >= measured && estimate <= measured * 1.2,
                "{n} voxels: estimate {estimate:.2} GiB, measured {measured}"
            );
        }
    }

    #[test]
    fn the_flat_estimate_covers_the_measured_peak() {
        // k = 90: the 64³ phantom peaked 0.53 GiB above the 0.13 GiB held before the
        // embedding, the thesis size 12.43 GiB above 2.60 GiB.
        for (n, measured) in [(262_144, 0.53), (5_941_250, 12.43)] {
            let estimate = flat_embedding_peak_bytes(n, 90) / GIB;
            assert!(
                (measured..=measured * 1.3).contains(&estimate),
                "{n} voxels: estimate {estimate:.3} GiB, measured {measured}"
            );
        }
        let n = flat_voxels_within(8.0 * GIB, 90);
        assert!(flat_embedding_peak_bytes(n, 90) <= 8.0 * GIB);
        assert!(flat_embedding_peak_bytes(n + 1000, 90) > 8.0 * GIB);
        assert_eq!(
            flat_embedding_peak_bytes(10, 500),
            flat_embedding_peak_bytes(10, 9)
        );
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
