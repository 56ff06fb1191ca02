//! The memory guard: a hierarchy build whose estimated peak ([`crate::dr::footprint`]) exceeds
//! the memory available is refused before anything is allocated, with what would fit.

use super::PipelineError;
use crate::dr::footprint::{
    build_peak_bytes, flat_embedding_peak_bytes, flat_voxels_within, k_within, voxels_within,
};
use crate::volume::{available_memory_bytes, format_bytes};

/// Overrides the memory a build may use: a number of GiB, or `off` to build whatever the
/// estimate says (for a machine whose swap or overcommit the estimate does not see).
pub const MEMORY_LIMIT_VARIABLE: &str = "HSNE_VOLUME_MEMORY_LIMIT";

/// The smallest k worth suggesting: below it the kNN graph no longer describes the data.
const SMALLEST_USEFUL_K: usize = 10;

/// What a build may use, in bytes: [`MEMORY_LIMIT_VARIABLE`] when set, else what the OS
/// says is available; `None` = no limit (`off`, or nothing could be read).
pub fn memory_budget() -> Result<Option<u64>, PipelineError> {
    match std::env::var(MEMORY_LIMIT_VARIABLE) {
        Ok(v) if v.trim().eq_ignore_ascii_case("off") => Ok(None),
        Ok(v) => match v.trim().parse::<f64>() {
            Ok(gib) if gib.is_finite() && gib > 0.0 => {
                Ok(Some((gib * 1024.0 * 1024.0 * 1024.0) as u64))
            }
            _ => Err(PipelineError::Unavailable(format!(
                "{MEMORY_LIMIT_VARIABLE}={v:?}: give a number of GiB above 0, or off"
            ))),
        },
        Err(_) => Ok(available_memory_bytes()),
    }
}

/// A hierarchy build to be checked: its voxels (after any mask), attributes per voxel, k,
/// and whether a foreground mask already applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BuildSize {
    /// Voxels the hierarchy is built over.
    pub voxels: usize,
    /// Attributes per voxel.
    pub channels: usize,
    /// Neighbours per voxel asked for.
    pub k: usize,
    /// Whether the voxels are already a masked foreground.
    pub masked: bool,
}

/// Refuses `size` when its estimated peak exceeds the budget ([`memory_budget`]).
pub fn check_build_memory(size: BuildSize) -> Result<(), PipelineError> {
    match memory_budget()? {
        Some(budget) => check_build_memory_within(size, budget),
        None => Ok(()),
    }
}

/// Refuses `size` when its estimated peak exceeds `budget` bytes; the message says what
/// would fit: a coarser grid, a mask, a smaller k, or a machine with more memory.
pub fn check_build_memory_within(size: BuildSize, budget: u64) -> Result<(), PipelineError> {
    let BuildSize {
        voxels,
        channels,
        k,
        masked,
    } = size;
    let need = build_peak_bytes(voxels, channels, k);
    let budget_f = budget as f64;
    if need <= budget_f {
        return Ok(());
    }
    let bytes = |b: f64| format_bytes(b as u128);
    let mut fits = Vec::new();
    if let Some(f) = (2..=16usize)
        .find(|f| build_peak_bytes(voxels.div_ceil(f * f * f), channels, k) <= budget_f)
    {
        let n = voxels.div_ceil(f * f * f);
        fits.push(format!(
            "a grid {f}× coarser per axis (--downsample {f}, or an existing --downsample \
             times {f}: about {n} voxels, {})",
            bytes(build_peak_bytes(n, channels, k))
        ));
    }
    let most = voxels_within(budget_f, channels, k);
    if most > 0 {
        let share = 100.0 * most as f64 / voxels as f64;
        fits.push(format!(
            "{} keeping at most {most} voxels ({share:.1} % of these), or --crop to a region \
             that small",
            if masked {
                "a tighter mask"
            } else {
                "--mask auto, otsu or FILE"
            }
        ));
    }
    let k_fit = k_within(budget_f, voxels, channels);
    if k_fit >= SMALLEST_USEFUL_K {
        fits.push(format!(
            "--knn {k_fit} (about {})",
            bytes(build_peak_bytes(voxels, channels, k_fit))
        ));
    }
    let fits = if fits.is_empty() {
        "nothing on this machine: use one with more memory".to_string()
    } else {
        format!("what would fit: {}", fits.join("; "))
    };
    Err(PipelineError::OutOfMemory(format!(
        "the hierarchy of {voxels} voxels × {channels} attributes with k = {k} needs about {} \
         at its peak (estimated), and {} is available; {fits}. Set \
         {MEMORY_LIMIT_VARIABLE}=GiB (or off) to override the limit",
        bytes(need),
        bytes(budget_f)
    )))
}

/// Refuses the flat t-SNE baseline of `voxels` with `k` neighbours when its estimated peak
/// ([`flat_embedding_peak_bytes`], on top of what is already held) exceeds the budget
/// ([`memory_budget`]).
pub fn check_flat_embedding_memory(voxels: usize, k: usize) -> Result<(), PipelineError> {
    match memory_budget()? {
        Some(budget) => check_flat_embedding_memory_within(voxels, k, budget),
        None => Ok(()),
    }
}

/// [`check_flat_embedding_memory`] against `budget` bytes; the message says what would fit.
pub fn check_flat_embedding_memory_within(
    voxels: usize,
    k: usize,
    budget: u64,
) -> Result<(), PipelineError> {
    let need = flat_embedding_peak_bytes(voxels, k);
    let budget_f = budget as f64;
    if need <= budget_f {
        return Ok(());
    }
    let bytes = |b: f64| format_bytes(b as u128);
    let mut fits = vec![
        "leave out --flat (the hierarchy and the levels' embeddings do not \
                         need it)"
            .to_string(),
    ];
    if let Some(f) =
        (2..=16usize).find(|f| flat_embedding_peak_bytes(voxels.div_ceil(f * f * f), k) <= budget_f)
    {
        fits.push(format!("a grid {f}× coarser per axis (--downsample {f})"));
    }
    let most = flat_voxels_within(budget_f, k);
    if most > 0 {
        fits.push(format!(
            "a mask or --crop keeping at most {most} voxels ({:.1} % of these)",
            100.0 * most as f64 / voxels as f64
        ));
    }
    Err(PipelineError::OutOfMemory(format!(
        "the flat t-SNE baseline of {voxels} voxels with k = {k} needs about {} more at its \
         peak (estimated), and {} is available; what would fit: {}. Set \
         {MEMORY_LIMIT_VARIABLE}=GiB (or off) to override the limit",
        bytes(need),
        bytes(budget_f),
        fits.join("; ")
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GIB: u64 = 1 << 30;

    #[test]
    fn refuses_a_flat_baseline_with_what_would_fit() {
        // The thesis size at k = 90: about 13.9 GiB more.
        assert!(check_flat_embedding_memory_within(5_941_250, 90, 16 * GIB).is_ok());
        let e = check_flat_embedding_memory_within(5_941_250, 90, 12 * GIB)
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs about 13.9 GiB more"), "{e}");
        assert!(e.contains("12.0 GiB is available"), "{e}");
        assert!(e.contains("leave out --flat"), "{e}");
        assert!(e.contains("--downsample 2"), "{e}");
        assert!(e.contains("keeping at most"), "{e}");
        let e = check_flat_embedding_memory_within(5_941_250, 90, 1024)
            .unwrap_err()
            .to_string();
        assert!(!e.contains("--downsample"), "{e}");
    }

    #[test]
    fn refuses_with_what_would_fit() {
        let size = BuildSize {
            voxels: 5_941_250,
            channels: 26,
            k: 90,
            masked: false,
        };
        assert!(check_build_memory_within(size, 24 * GIB).is_ok());
        let e = check_build_memory_within(size, 8 * GIB)
            .unwrap_err()
            .to_string();
        assert!(e.contains("needs about 9.4 GiB"), "{e}");
        assert!(e.contains("--downsample 2"), "{e}");
        assert!(e.contains("--mask auto"), "{e}");
        assert!(e.contains("--knn 74"), "{e}");
        let masked = BuildSize {
            masked: true,
            ..size
        };
        let e = check_build_memory_within(masked, 8 * GIB)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a tighter mask"), "{e}");
        let e = check_build_memory_within(size, 1024)
            .unwrap_err()
            .to_string();
        assert!(e.contains("use one with more memory"), "{e}");
    }
}
