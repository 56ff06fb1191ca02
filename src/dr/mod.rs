//! Dimensionality reduction: the kNN graph of all voxels, the scale-0 Markov chain, the HSNE
//! hierarchy of landmark levels and the influence of landmarks on voxels. Plain Rust over
//! rayon and hnsw_rs; no Bevy.
//!
//! Every random choice draws from a generator keyed by (seed, scale, start point, walk), and
//! every sum is taken in a fixed order, so a hierarchy is bit-identical for a seed on any
//! number of threads.

pub mod cache;
pub mod checkpoint;
pub mod descent;
pub mod distance;
pub mod drill;
pub mod embedding;
pub mod footprint;
pub mod hierarchy;
pub mod hsne;
pub mod influence;
pub mod join;
pub mod knn;
pub mod markov;
pub mod progress;
pub mod rptree;
pub mod sparse;
pub mod tsne;
pub mod walk;

pub use hierarchy::{build_hierarchy, Hierarchy, HierarchyParams};
pub use progress::{NoProgress, Progress};

/// Runs `f` on a pool of `threads` threads: the unit tests' check that results do not depend
/// on the thread count.
#[cfg(test)]
pub(crate) fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}
