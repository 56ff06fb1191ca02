//! A level's 2D embedding: loaded from the store, or computed and stored.

use super::hierarchy::Loaded;
use super::store::note_unusable;
use super::PipelineError;
use crate::dr::cache;
use crate::dr::embedding::{embed_level, EmbedSeconds};
use crate::dr::tsne::{Embedding, TsneParams};
use crate::dr::Progress;
use crate::volume::Volume;
use std::path::PathBuf;

/// An embedding and where it came from.
pub struct LoadedEmbedding {
    /// The embedding.
    pub embedding: Embedding,
    /// Cache file.
    pub path: PathBuf,
    /// Seconds spent embedding now; `None` when loaded from the cache.
    pub built_seconds: Option<EmbedSeconds>,
}

/// Loads the cached embedding of `level` (0 = flat baseline) or computes and caches it.
pub fn load_or_embed(
    volume: &Volume,
    loaded: &Loaded,
    level: usize,
    params: &TsneParams,
    progress: &dyn Progress,
) -> Result<LoadedEmbedding, PipelineError> {
    if let Some(cached) = cached_embedding(loaded, level, params, progress) {
        return Ok(cached);
    }
    if level == 0 {
        let h = &loaded.hierarchy;
        super::memory::check_flat_embedding_memory(h.voxels, h.knn.k)?;
    }
    let key = cache::embedding_key(loaded.key, level, params);
    let path = loaded.store.embedding_path(level, key);
    let (embedding, seconds) = embed_level(
        &loaded.hierarchy,
        volume.attributes_slice(),
        level,
        params,
        progress,
    )
    .map_err(|source| PipelineError::Embed { level, source })?;
    cache::save_embedding(&embedding, params, key, &path).map_err(PipelineError::SaveEmbedding)?;
    Ok(LoadedEmbedding {
        embedding,
        path,
        built_seconds: Some(seconds),
    })
}

/// The cached embedding of `level` under `params`, when the store holds a valid one of the
/// right size (a damaged or stale file is noted and ignored, never computed here): for callers
/// that use an embedding only when one exists, such as `bench --flat graph` and the flat
/// baseline's hours-long t-SNE at millions of voxels.
pub fn cached_embedding(
    loaded: &Loaded,
    level: usize,
    params: &TsneParams,
    progress: &dyn Progress,
) -> Option<LoadedEmbedding> {
    if !loaded.store.reads() {
        return None;
    }
    let key = cache::embedding_key(loaded.key, level, params);
    let path = loaded.store.embedding_path(level, key);
    if !path.exists() {
        return None;
    }
    match cache::load_embedding(&path, key) {
        Ok(embedding) if embedding.positions.len() == loaded.hierarchy.points(level) => {
            Some(LoadedEmbedding {
                embedding,
                path,
                built_seconds: None,
            })
        }
        Ok(_) => {
            progress.note(&format!(
                "warning: cached embedding {} has the wrong size; ignoring it",
                path.display()
            ));
            None
        }
        Err(e) => {
            note_unusable(progress, &e);
            None
        }
    }
}
