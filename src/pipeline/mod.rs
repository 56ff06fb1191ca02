//! The pipeline: what every user of the core (the subcommands, the benchmark, the viewer) needs
//! between a loaded volume and a rendered frame, in one place and without Bevy.
//!
//! - [`store`]: the cache folder and when cached results are trusted;
//! - [`hierarchy`] and [`embedding`]: load a cached hierarchy or level embedding, or build and
//!   cache it, from plain parameter structs and a [`crate::dr::Progress`];
//! - [`maps`]: a level's maps, loaded from the store or built and stored;
//! - [`memory`]: the guard that refuses a build the machine's memory cannot hold;
//! - [`level`]: a level prepared for the renderers (embedding, maps, colours, raster,
//!   positions) and the sources the viewer asks for levels;
//! - [`backend`]: the one factory from a nearest-landmark backend choice, with its validation,
//!   to a `Box<dyn NearestLandmark>`;
//! - [`options`]: option values shared by the command line and the viewer's scripts.
//! - [`session`]: the viewer's saved sessions and the checksum that names a dataset.
//!
//! It sits below `cli` and `app` and above the core: it imports `volume`, `dr`, `mapping`,
//! `tf` and `render`, and neither of its users.

pub mod backend;
pub mod cell_sets;
pub mod embedding;
pub mod hierarchy;
pub mod level;
pub mod maps;
pub mod memory;
pub mod options;
pub mod segment;
pub mod session;
pub mod store;

pub use backend::{Backend, PreparedBackend};
pub use embedding::{cached_embedding, load_or_embed, LoadedEmbedding};
pub use hierarchy::{hierarchy_key, load_or_build, Loaded};
pub use level::{prepare_level, DefaultColours, LevelSource, PreparedLevel};
pub use maps::load_or_build_maps;
pub use store::Store;

use crate::dr::cache::CacheError;
use crate::dr::drill::DrillError;
use crate::dr::hierarchy::HierarchyError;
use crate::dr::tsne::TsneError;
use crate::mapping::MappingError;
use crate::tf::TfError;

/// Why the pipeline could not deliver a hierarchy, an embedding, a level or a backend.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The hierarchy build refused its input.
    #[error("building the HSNE hierarchy")]
    Build(#[source] HierarchyError),
    /// The build would not fit in the memory available (the message says what would).
    #[error("{0}")]
    OutOfMemory(String),
    /// The hierarchy could not be written to the cache.
    #[error("saving the hierarchy to the cache")]
    SaveHierarchy(#[source] CacheError),
    /// t-SNE of a level failed.
    #[error("embedding level {level}")]
    Embed {
        /// The level.
        level: usize,
        /// Why.
        #[source]
        source: TsneError,
    },
    /// The embedding could not be written to the cache.
    #[error("saving the embedding to the cache")]
    SaveEmbedding(#[source] CacheError),
    /// A landmark level outside the hierarchy was asked for.
    #[error("level {level} does not exist: the hierarchy has landmark levels 1 to {count}")]
    NoSuchLevel {
        /// The level asked for.
        level: usize,
        /// Landmark levels the hierarchy has.
        count: usize,
    },
    /// The labels TF was asked for on data without labels.
    #[error("the labels TF needs labelled data (the phantom, or --label-file)")]
    NoLabels,
    /// A backend choice with parameters out of range, or one the level cannot serve.
    #[error("{0}")]
    Backend(String),
    /// What is asked for cannot be had here (the message says why), or failed before.
    #[error("{0}")]
    Unavailable(String),
    /// Building maps or an index failed.
    #[error(transparent)]
    Mapping(#[from] MappingError),
    /// Colouring the level failed.
    #[error(transparent)]
    Tf(#[from] TfError),
    /// A drill-down failed.
    #[error(transparent)]
    Drill(#[from] DrillError),
    /// A segmentation cannot be made from what was given (the message says why).
    #[error("{0}")]
    Segment(String),
    /// Writing a volume failed.
    #[error(transparent)]
    Volume(#[from] crate::volume::VolumeError),
    /// Writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// `error` and its sources, as `anyhow`'s `{:#}` shows them: for messages shown where no
/// `anyhow` chain is at hand (the viewer's overlay).
pub fn error_chain(error: &dyn std::error::Error) -> String {
    let mut text = error.to_string();
    let mut source = error.source();
    while let Some(s) = source {
        text.push_str(&format!(": {s}"));
        source = s.source();
    }
    text
}
