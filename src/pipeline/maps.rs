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
    let params = default_params(level);
    if let Some(maps) = stored_maps(volume, loaded, &params, progress)? {
        return Ok(maps);
    }
    let chained = load_or_chain(volume, loaded, level, params.threshold, progress);
    build_and_store(volume, loaded, params, chained, progress)
}

/// The stored full maps of `params.level`, when a sound file for them is there (a damaged
/// or stale one is noted).
fn stored_maps(
    volume: &Volume,
    loaded: &Loaded,
    params: &MapParams,
    progress: &dyn Progress,
) -> Result<Option<LevelMaps>, PipelineError> {
    let level = params.level;
    loaded.check_landmark_level(level)?;
    if !loaded.store.reads() {
        return Ok(None);
    }
    let key = maps_key(loaded.key, params);
    let path = loaded.store.maps_path(level, key);
    let original_voxel = &loaded.hierarchy.levels[level - 1].original_voxel;
    match load_maps(volume, original_voxel, params, key, &path) {
        Ok(maps) => Ok(Some(maps)),
        Err(e) => {
            note_unusable(progress, &e);
            Ok(None)
        }
    }
}

/// What 2D-position mode needs of landmark level `level` of `loaded`: the full maps when the
/// store holds them, else the maps of [`crate::mapping::MapScope::Positions`] from the level's
/// chain (loaded or chained), or the full maps built and stored where brute force cannot answer
/// the voxels no chain reached ([`LevelMaps::positions_only`]). A level's first visit in
/// 2D-position mode costs its chain, which `preprocess` leaves in the store, instead of its
/// searches.
pub fn load_or_build_position_maps(
    volume: &Volume,
    loaded: &Loaded,
    level: usize,
    progress: &dyn Progress,
) -> Result<LevelMaps, PipelineError> {
    let params = default_params(level);
    if let Some(maps) = stored_maps(volume, loaded, &params, progress)? {
        return Ok(maps);
    }
    let original_voxel = &loaded.hierarchy.levels[level - 1].original_voxel;
    let (best, seconds) = load_or_chain(volume, loaded, level, params.threshold, progress);
    match LevelMaps::positions_only(volume, original_voxel, (best.clone(), seconds), progress)? {
        Some(maps) => Ok(maps),
        None => build_and_store(volume, loaded, params, (best, seconds), progress),
    }
}

/// The map parameters the pipeline builds level `level` with.
fn default_params(level: usize) -> MapParams {
    MapParams {
        level,
        threshold: DEFAULT_THRESHOLD,
        graph_k: DEFAULT_GRAPH_K,
    }
}

/// The full maps of `params.level` from its chain `chained`, stored.
fn build_and_store(
    volume: &Volume,
    loaded: &Loaded,
    params: MapParams,
    chained: (Vec<Option<u32>>, f64),
    progress: &dyn Progress,
) -> Result<LevelMaps, PipelineError> {
    let level = params.level;
    let key = maps_key(loaded.key, &params);
    let path = loaded.store.maps_path(level, key);
    let levels = &loaded.hierarchy.levels;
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

/// What [`chain_every_level`] did.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ChainedLevels {
    /// Landmark levels whose chains are now in the store.
    pub levels: usize,
    /// Seconds it took, loading or chaining.
    pub seconds: f64,
    /// True when every level's chain was in the store already.
    pub cached: bool,
}

/// Every voxel's max-influence landmark on every landmark level of `loaded`, chained in one
/// pass to the coarsest level and stored, unless the store holds every level's chain already.
/// `preprocess` calls it, so that no level's first maps chain (the chain is most of a coarse
/// level's first maps: 202 s of 337 s at the thesis size's level 3), and 2D-position mode,
/// which needs only the chain, opens every level from the store.
pub fn chain_every_level(
    volume: &Volume,
    loaded: &Loaded,
    progress: &dyn Progress,
) -> Result<ChainedLevels, PipelineError> {
    let top = loaded.hierarchy.levels.len();
    let clock = Instant::now();
    if top == 0 {
        return Ok(ChainedLevels {
            levels: 0,
            seconds: 0.0,
            cached: true,
        });
    }
    loaded.check_landmark_level(top)?;
    let threshold = DEFAULT_THRESHOLD;
    let stored = |s: usize| {
        let key = chain_key(loaded.key, s, threshold);
        let path = loaded.store.chain_path(s, key);
        let landmarks = loaded.hierarchy.levels[s - 1].len();
        load_chain(volume, landmarks, (s, threshold), key, &path)
    };
    let cached = loaded.store.reads() && (1..=top).all(|s| stored(s).is_ok());
    if !cached {
        chain_and_store(volume, loaded, top, threshold, progress);
        progress.finish();
    }
    Ok(ChainedLevels {
        levels: top,
        seconds: clock.elapsed().as_secs_f64(),
        cached,
    })
}

/// Every row's max-influence landmark on `level` with the seconds it took: loaded from the
/// store when an earlier chain to a coarser level left it there, else chained, and the
/// chain's every level (each finer one is on its way) stored for later levels. A file that
/// cannot be read or written is noted, and the chain is used all the same.
pub(super) fn load_or_chain(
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
    let best = chain_and_store(volume, loaded, level, threshold, progress);
    (best, clock.elapsed().as_secs_f64())
}

/// Chains every row to `level`, stores the chain's every level and returns `level`'s.
fn chain_and_store(
    volume: &Volume,
    loaded: &Loaded,
    level: usize,
    threshold: f32,
    progress: &dyn Progress,
) -> Vec<Option<u32>> {
    let levels = &loaded.hierarchy.levels;
    let key = |s: usize| chain_key(loaded.key, s, threshold);
    let mut chained = chain_levels(volume, levels, level, threshold, progress);
    for (s, best) in (1..=level).zip(&chained) {
        let path = loaded.store.chain_path(s, key(s));
        if let Err(e) = save_chain(best, s, threshold, key(s), &path) {
            progress.note(&format!("warning: the level {s} chain was not cached: {e}"));
        }
    }
    chained.pop().expect("one per level")
}
