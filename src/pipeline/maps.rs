//! A level's maps: loaded from the store, or built and stored ([`crate::mapping::cache`]).

use super::hierarchy::Loaded;
use super::store::note_unusable;
use super::PipelineError;
use crate::dr::influence::DEFAULT_THRESHOLD;
use crate::dr::Progress;
use crate::mapping::cache::{
    chain_key, load_chain, load_maps, maps_key, save_chain, save_maps, MapParams,
};
use crate::mapping::{chain_levels, LevelMaps, DEFAULT_GRAPH_K};
use crate::volume::Volume;
use std::time::Instant;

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
    let chained = load_or_chain(volume, loaded, level, params.threshold, progress);
    let maps = LevelMaps::from_chain(
        volume,
        levels,
        Some(&loaded.hierarchy.knn),
        level,
        chained,
        None,
        params.graph_k,
        progress,
    )?;
    if let Err(e) = save_maps(&maps, &params, key, &path) {
        progress.note(&format!(
            "warning: the level {level} maps were not cached: {e}"
        ));
    }
    Ok(maps)
}

/// Every row's max-influence landmark on `level` with the seconds it took: loaded from the
/// store when an earlier chain to a coarser level left it there, else chained, and the
/// chain's every level (each finer one is on its way) stored for later levels. A file that
/// cannot be read or written is noted, and the chain is used all the same.
fn load_or_chain(
    volume: &Volume,
    loaded: &Loaded,
    level: usize,
    threshold: f32,
    progress: &dyn Progress,
) -> (Vec<Option<u32>>, f64) {
    let clock = Instant::now();
    let levels = &loaded.hierarchy.levels;
    let key = |s: usize| chain_key(loaded.key, s, threshold);
    if loaded.store.reads() {
        let path = loaded.store.chain_path(level, key(level));
        let landmarks = levels[level - 1].len();
        match load_chain(volume, landmarks, (level, threshold), key(level), &path) {
            Ok(best) => return (best, clock.elapsed().as_secs_f64()),
            Err(e) => note_unusable(progress, &e),
        }
    }
    let mut chained = chain_levels(volume, levels, level, threshold, progress);
    let seconds = clock.elapsed().as_secs_f64();
    for (s, best) in (1..=level).zip(&chained) {
        let path = loaded.store.chain_path(s, key(s));
        if let Err(e) = save_chain(best, s, threshold, key(s), &path) {
            progress.note(&format!("warning: the level {s} chain was not cached: {e}"));
        }
    }
    (chained.pop().expect("one per level"), seconds)
}
