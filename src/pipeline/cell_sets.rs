//! The cell-exact sets of a level, kept in the store between runs like the level maps: a set
//! is built the first time a ray reaches its cell (10 ms of CPU at the thesis size's level
//! 3), so the first frame of a level is mostly set building (154.7 s at 16², against 2.5 s
//! once they are built: benches/results/2026-12-25-cell-exact-bench). Each run that builds
//! sets saves every set it holds, so later runs (and the GPU, which needs all of them) start
//! from those.

use super::hierarchy::Loaded;
use super::store::{note_unusable, Store};
use crate::dr::Progress;
use crate::mapping::cache::{cell_sets_key, cell_sets_path_for, load_cell_sets, save_cell_sets};
use crate::mapping::{CellExactParams, CellExactSets, LevelMaps};
use crate::volume::Volume;

/// Where the cell-exact sets of one hierarchy's levels are stored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetsStore {
    store: Store,
    hierarchy_key: u64,
}

impl SetsStore {
    /// The store `loaded` came from, under its key.
    pub fn of(loaded: &Loaded) -> Self {
        Self {
            store: loaded.store.clone(),
            hierarchy_key: loaded.key,
        }
    }

    /// The sets stored for `maps` (a level's full maps) on `volume` with `params`, or empty
    /// sets when there are none; a damaged or stale file is noted and passed over.
    pub fn load(
        &self,
        volume: &Volume,
        maps: &LevelMaps,
        params: CellExactParams,
        progress: &dyn Progress,
    ) -> CellExactSets {
        let cells = volume.grid_voxel_count();
        if !self.store.reads() {
            return CellExactSets::with_params(cells, params);
        }
        let key = cell_sets_key(self.hierarchy_key, maps, &params);
        let path = cell_sets_path_for(&self.store.dir, key);
        match load_cell_sets((cells, maps.landmarks.len()), &params, key, &path) {
            Ok(sets) => {
                progress.note(&format!(
                    "{} cell-exact sets loaded from {}",
                    sets.given(),
                    path.display()
                ));
                sets
            }
            Err(e) => {
                note_unusable(progress, &e);
                CellExactSets::with_params(cells, params)
            }
        }
    }

    /// Saves `sets` (of `maps`) when this run built any; a file that cannot be written is
    /// noted.
    pub fn save(&self, maps: &LevelMaps, sets: &CellExactSets, progress: &dyn Progress) {
        if sets.built() == sets.given() {
            return;
        }
        let key = cell_sets_key(self.hierarchy_key, maps, &sets.params());
        let path = cell_sets_path_for(&self.store.dir, key);
        if let Err(e) = save_cell_sets(sets, key, &path) {
            progress.note(&format!(
                "warning: the cell-exact sets were not cached: {e}"
            ));
        }
    }
}
