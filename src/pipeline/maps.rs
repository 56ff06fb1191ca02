//! A level's maps: loaded from the store, or built and stored ([`crate::mapping::cache`]).

use super::hierarchy::Loaded;
use super::store::note_unusable;
use super::PipelineError;
use crate::dr::influence::DEFAULT_THRESHOLD;
use crate::dr::Progress;
use crate::mapping::cache::{load_maps, maps_key, save_maps, MapParams};
use crate::mapping::{LevelMaps, DEFAULT_GRAPH_K};
use crate::volume::Volume;

/// The maps of landmark level `level` of `loaded` (the hierarchy of `volume`), with the
/// default influence threshold and graph, without a kept influence map: loaded from the
/// store when a sound file for them is there, else built (each step a `progress` stage) and
/// stored. A damaged or stale file is noted and rebuilt; a file that cannot be written is
/// noted and the maps are used all the same.
pub fn load_or_build_maps(
    volume: &Volume,
    loaded: &Loaded,
    level: usize,
    progress: &dyn Progress,
) -> Result<LevelMaps, PipelineError> {
    loaded.check_landmark_level(level)?;
    let params = MapParams {
        level,
        threshold: DEFAULT_THRESHOLD,
        graph_k: DEFAULT_GRAPH_K,
    };
    let key = maps_key(loaded.key, &params);
    let path = loaded.store.maps_path(level, key);
    let levels = &loaded.hierarchy.levels;
    let original_voxel = &levels[level - 1].original_voxel;
    if loaded.store.reads() {
        match load_maps(volume, original_voxel, &params, key, &path) {
            Ok(maps) => return Ok(maps),
            Err(e) => note_unusable(progress, &e),
        }
    }
    let maps = LevelMaps::for_level_with(
        volume,
        levels,
        Some(&loaded.hierarchy.knn),
        level,
        params.threshold,
        params.graph_k,
        false,
        progress,
    )?;
    if let Err(e) = save_maps(&maps, &params, key, &path) {
        progress.note(&format!(
            "warning: the level {level} maps were not cached: {e}"
        ));
    }
    Ok(maps)
}
