//! The hierarchy of a volume: loaded from the store, or built and stored.

use super::store::{note_unusable, Store};
use super::PipelineError;
use crate::dr::cache;
use crate::dr::hierarchy::build_hierarchy_with;
use crate::dr::hierarchy::BuildSeconds;
use crate::dr::{Hierarchy, HierarchyParams, Progress};
use crate::volume::Volume;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A hierarchy and where it came from.
pub struct Loaded {
    /// The hierarchy.
    pub hierarchy: Hierarchy,
    /// Cache file.
    pub path: PathBuf,
    /// Seconds per stage when it was built now; `None` when loaded.
    pub built: Option<BuildSeconds>,
    /// Seconds spent loading or building.
    pub seconds: f64,
    /// Its cache key.
    pub key: u64,
    /// The store it came from, where its embeddings go too.
    pub store: Store,
}

/// The hierarchy a cache folder holds (the first by name if several), as a [`Loaded`] of that
/// folder's store: for probes and tools given a folder `preprocess` wrote, which load its
/// volume themselves.
pub fn load_cached_in(dir: &Path) -> Result<Loaded, PipelineError> {
    let unavailable = |why: String| PipelineError::Unavailable(why);
    let found = cache::hierarchies_in(dir)
        .map_err(|e| unavailable(format!("reading the cache folder {}: {e}", dir.display())))?;
    let Some((path, key)) = found.into_iter().next() else {
        return Err(unavailable(format!(
            "no hierarchy-KEY.hsne file in {}",
            dir.display()
        )));
    };
    let clock = Instant::now();
    let hierarchy = cache::load(&path, key)
        .map_err(|e| unavailable(format!("loading {}: {e}", path.display())))?;
    Ok(Loaded {
        hierarchy,
        path,
        built: None,
        seconds: clock.elapsed().as_secs_f64(),
        key,
        store: Store::new(Some(dir.to_path_buf()), false),
    })
}

/// The cache key of `volume`'s hierarchy under `params`.
pub fn hierarchy_key(volume: &Volume, params: &HierarchyParams) -> u64 {
    let key = cache::key(
        volume.attributes_slice(),
        volume.dims(),
        volume.channel_count(),
        params,
    );
    // A masked volume's key also covers which voxels its rows are: the same rows at other
    // places are another volume.
    match volume.foreground() {
        None => key,
        Some(f) => {
            let mut h = crc32fast::Hasher::new();
            h.update(&key.to_le_bytes());
            h.update(bytemuck::cast_slice(f.voxels()));
            key ^ ((h.finalize() as u64) << 32)
        }
    }
}

/// Loads the cached hierarchy of `volume` or builds and caches it. Build stages and notes
/// (a damaged cache file, a hierarchy that stopped early) go to `progress`.
pub fn load_or_build(
    volume: &Volume,
    params: &HierarchyParams,
    store: &Store,
    progress: &dyn Progress,
) -> Result<Loaded, PipelineError> {
    let clock = Instant::now();
    let key = hierarchy_key(volume, params);
    let path = store.hierarchy_path(key);
    if store.reads() {
        match cache::load(&path, key) {
            Ok(hierarchy) => {
                return Ok(Loaded {
                    hierarchy,
                    path,
                    built: None,
                    seconds: clock.elapsed().as_secs_f64(),
                    key,
                    store: store.clone(),
                })
            }
            Err(e) => note_unusable(progress, &e),
        }
    }
    super::memory::check_build_memory(super::memory::BuildSize {
        voxels: volume.voxel_count(),
        channels: volume.channel_count(),
        k: params.knn.k,
        masked: volume.foreground().is_some(),
    })?;
    // An hour-long build is never lost: each finished stage is checkpointed, and a build that
    // was stopped resumes after its last one (unless the store rebuilds).
    let checkpoints = store.checkpoints(key);
    let (hierarchy, seconds) = build_hierarchy_with(
        volume.attributes_slice(),
        volume.channel_count(),
        Some(volume.dims()),
        params,
        &checkpoints,
        progress,
    )
    .map_err(PipelineError::Build)?;
    if let Some(reason) = &hierarchy.stopped {
        progress.note(&format!("note: {reason}"));
    }
    cache::save(&hierarchy, key, &path).map_err(PipelineError::SaveHierarchy)?;
    checkpoints.clear(params.hsne.scales.saturating_sub(1));
    Ok(Loaded {
        hierarchy,
        path,
        built: Some(seconds),
        seconds: clock.elapsed().as_secs_f64(),
        key,
        store: store.clone(),
    })
}

impl Loaded {
    /// `hierarchy`, loaded or built elsewhere (the benchmark times its own build), under the
    /// key and store it belongs to.
    pub fn new(
        hierarchy: Hierarchy,
        key: u64,
        store: &Store,
        built: Option<BuildSeconds>,
        seconds: f64,
    ) -> Self {
        Self {
            path: store.hierarchy_path(key),
            hierarchy,
            built,
            seconds,
            key,
            store: store.clone(),
        }
    }

    /// Fails unless `level` is one of the hierarchy's landmark levels (1..=count).
    pub fn check_landmark_level(&self, level: usize) -> Result<(), PipelineError> {
        let count = self.hierarchy.levels.len();
        if level == 0 || level > count {
            return Err(PipelineError::NoSuchLevel { level, count });
        }
        Ok(())
    }
}
