//! Where cached hierarchies and embeddings live, and when they are trusted.

use crate::dr::cache::{self, CacheError};
use crate::dr::checkpoint::Checkpoints;
use crate::dr::Progress;
use std::path::PathBuf;

/// The cache folder and the rebuild policy: every cached result is keyed by its inputs and
/// checked on load (see [`crate::dr::cache`]); `rebuild` ignores what is there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Store {
    /// The cache folder.
    pub dir: PathBuf,
    /// Build everything again instead of loading it (the result is written back).
    pub rebuild: bool,
}

impl Store {
    /// The store in `dir`, or in [`cache::default_dir`] when `None`.
    pub fn new(dir: Option<PathBuf>, rebuild: bool) -> Self {
        Self {
            dir: dir.unwrap_or_else(cache::default_dir),
            rebuild,
        }
    }

    /// The hierarchy file of `key`.
    pub fn hierarchy_path(&self, key: u64) -> PathBuf {
        cache::path_for(&self.dir, key)
    }

    /// The embedding file of `level` under `key`.
    pub fn embedding_path(&self, level: usize, key: u64) -> PathBuf {
        cache::embedding_path_for(&self.dir, level, key)
    }

    /// The maps file of `level` under `key`.
    pub fn maps_path(&self, level: usize, key: u64) -> PathBuf {
        crate::mapping::cache::maps_path_for(&self.dir, level, key)
    }

    /// The file of `level`'s chained max-influence landmarks under `key`.
    pub fn chain_path(&self, level: usize, key: u64) -> PathBuf {
        crate::mapping::cache::chain_path_for(&self.dir, level, key)
    }

    /// The checkpoints of an unfinished build of the hierarchy keyed `key`; they are resumed
    /// from unless the store rebuilds.
    pub fn checkpoints(&self, key: u64) -> Checkpoints {
        Checkpoints::new(&self.dir, key, self.reads())
    }

    /// Whether a load from the cache should be tried at all.
    pub fn reads(&self) -> bool {
        !self.rebuild
    }
}

/// Tells `progress` why a cached file was passed over; a missing file needs no word.
pub(crate) fn note_unusable(progress: &dyn Progress, error: &CacheError) {
    if !matches!(error, CacheError::Missing(_)) {
        progress.note(&format!("warning: {error}; rebuilding it"));
    }
}
