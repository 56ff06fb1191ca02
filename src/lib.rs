//! hsne-volume: explore large multivariate volumes (every voxel carries D attributes) through
//! the landmark levels of an HSNE hierarchy, a transfer function painted on a level's 2D
//! embedding, and ray-marched renderings of the volume with that transfer function.
//!
//! The crate is layered so that data flows one way:
//! [`volume`] (grids of attributes, loaders, writers, the built-in phantom) → [`dr`] (kNN graph,
//! HSNE, t-SNE) → [`mapping`] (level maps, NN backends) → [`tf`] (transfer functions) → [`render`]
//! (CPU reference renderer, image metrics) → [`pipeline`] (the cache store, load-or-build,
//! prepared levels, the backend factory) → [`app`] (the Bevy viewer, behind the `viewer`
//! feature). Only [`app`] imports Bevy; everything above it is plain Rust over
//! ndarray/rayon/glam and is tested and benchmarked without a window. [`cli`] holds the
//! subcommands of the `hsne-volume` binary, each a thin call into the core.

pub mod cli;
pub mod dr;
pub mod mapping;
pub mod pipeline;
pub mod render;
pub mod report;
pub mod tf;
pub mod volume;

#[cfg(feature = "viewer")]
pub mod app;
