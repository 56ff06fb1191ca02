//! The CPU reference renderer (both modes) and the image metrics every other renderer is judged by.
//!
//! [`cpu::render`] ray-marches a [`crate::volume::Volume`] seen by a [`Camera`] in one of three
//! [`Mode`]s: full-data (any [`crate::mapping::NearestLandmark`] backend), 2D-position (TF
//! raster lookup) and nearest-voxel (the ground-truth render of labelled data). [`metrics`]
//! compares the results: PSNR, sample agreement between backends, share of differing pixels.

pub mod camera;
pub mod cpu;
pub mod grid;
pub mod metrics;
pub mod settings;
pub mod skip;

pub use camera::{Camera, Projection};
pub use cpu::{render, Frame, Mode, RenderSettings, RenderStats, SampleIds};

use std::path::PathBuf;

/// Errors of the renderer and the metrics.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// The camera cannot make rays.
    #[error("bad camera: {0}")]
    BadCamera(&'static str),
    /// A frame setting is out of range.
    #[error("bad render setting: {0}")]
    BadSettings(String),
    /// Inputs that must agree in size do not.
    #[error("{what}: expected {expected}, found {found}")]
    Mismatch {
        /// What was being matched.
        what: &'static str,
        /// Expected size.
        expected: usize,
        /// Size given.
        found: usize,
    },
    /// The ground-truth render needs labels and the volume has none.
    #[error("the volume has no ground-truth labels")]
    NoLabels,
    /// Writing an image failed.
    #[error("{path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What the image crate says.
        source: image::ImageError,
    },
}
