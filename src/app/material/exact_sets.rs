//! Full-data mode's cell-exact search on the GPU: every cell's candidate set
//! ([`crate::mapping::cell_exact`]), built on a background task the first time a level is
//! shown with it (starting from the sets the store holds, and storing what it built) and kept
//! per level, flattened for the shader: the offsets a storage buffer, the entries an
//! RGBA32Uint texture.
//!
//! The CPU renderer builds a cell's set the first time a ray reaches it; a fragment shader
//! cannot, so here every cell's set is built before the first frame. That is what bounds the
//! GPU's cell-exact search to volumes and levels whose sets fit: the build costs about
//! [`crate::mapping::SetLengths::build_cpu_seconds`] per set times the cells, and the table
//! must fit memory and 32-bit offsets (`pipeline::backend::flat_cell_exact_sets` refuses it,
//! from an estimate, within seconds) and a 3D texture (`row_texels::id_texels`).

use super::super::level::StageProgress;
use crate::mapping::{CellExactParams, FlatCellSets};
use crate::pipeline::cell_sets::SetsStore;
use crate::pipeline::{backend::flat_cell_exact_sets, PipelineError, PreparedLevel};
use crate::volume::Volume;
use bevy::prelude::*;
use bevy::tasks::{block_on, futures_lite::future, AsyncComputeTaskPool, Task};
use std::collections::HashMap;
use std::sync::Arc;

/// Which nearest-landmark search full-data mode runs on the GPU.
#[derive(Resource, Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FullSearch {
    /// The cell search: corner candidates, then a best-first search on the landmark graph
    /// ([`super::NnSettings`]); fast to set up, not exact everywhere.
    #[default]
    Cell,
    /// Each sample scans its cell's cell-exact candidate set: the exact nearest landmark.
    CellExact {
        /// Whether rays skip the cells whose sets show nothing under the TF (the same
        /// pixels, fewer samples searched).
        skip_empty: bool,
    },
}

impl FullSearch {
    /// Whether it scans cell-exact sets, and whether it skips cells by them.
    pub fn cell_exact(self) -> (bool, bool) {
        match self {
            FullSearch::Cell => (false, false),
            FullSearch::CellExact { skip_empty } => (true, skip_empty),
        }
    }
}

/// Where a level's sets stand.
pub enum SetsState {
    /// Built.
    Ready(Arc<FlatCellSets>),
    /// Being built on a background task.
    Building,
    /// Their build failed with this message.
    Failed(String),
}

type SetsTask = Task<Result<FlatCellSets, PipelineError>>;

impl SetsState {
    /// What an upload makes of it: the sets, `None` while they build, or why they failed.
    pub fn into_upload(self) -> Option<anyhow::Result<Option<Arc<FlatCellSets>>>> {
        match self {
            SetsState::Ready(s) => Some(Ok(Some(s))),
            SetsState::Building => None,
            SetsState::Failed(e) => Some(Err(anyhow::anyhow!(e))),
        }
    }
}

/// The flattened cell-exact sets of the levels shown with [`FullSearch::CellExact`].
#[derive(Resource, Default)]
pub struct ExactSets {
    /// Per level the data the sets were built over (a level rebuilt, e.g. with new maps, gets
    /// new sets) and the sets.
    built: HashMap<usize, (Arc<PreparedLevel>, Arc<FlatCellSets>)>,
    building: HashMap<usize, (Arc<PreparedLevel>, SetsTask)>,
    /// Per level the data whose sets could not be built, and why.
    failed: HashMap<usize, (Arc<PreparedLevel>, String)>,
    progress: Arc<StageProgress>,
}

impl ExactSets {
    /// Level `level`'s sets when built; otherwise starts building them over `prepared` (its
    /// full maps) on a background task, once, and says so. With a `store` the task starts from
    /// the sets stored there and stores what it built.
    pub fn request(
        &mut self,
        level: usize,
        (volume, prepared): (&Arc<Volume>, &Arc<PreparedLevel>),
        store: Option<SetsStore>,
    ) -> SetsState {
        self.poll();
        let current = |p: &Arc<PreparedLevel>| Arc::ptr_eq(p, prepared);
        if let Some((_, sets)) = self.built.get(&level).filter(|(p, _)| current(p)) {
            return SetsState::Ready(sets.clone());
        }
        if let Some((_, e)) = self.failed.get(&level).filter(|(p, _)| current(p)) {
            return SetsState::Failed(e.clone());
        }
        if self.building.get(&level).is_some_and(|(p, _)| current(p)) {
            return SetsState::Building;
        }
        // Nothing yet for the data shown now (what there is was made over data no longer
        // shown). A build over old data that is running already runs to its end (its sets
        // are stored) and is dropped then.
        let (volume, data, progress) = (volume.clone(), prepared.clone(), self.progress.clone());
        let task = AsyncComputeTaskPool::get().spawn(async move {
            let params = CellExactParams::default();
            let sets = match &store {
                Some(s) => s.load(&volume, &data.maps, params, &*progress),
                None => {
                    crate::mapping::CellExactSets::with_params(volume.grid_voxel_count(), params)
                }
            };
            let flat = flat_cell_exact_sets(&volume, &data.maps, &sets, &*progress);
            // Stored even when the table is refused: the sets built so far are not lost.
            if let Some(s) = &store {
                s.save(&data.maps, &sets, &*progress);
            }
            flat
        });
        self.building.insert(level, (prepared.clone(), task));
        SetsState::Building
    }

    /// Moves every finished build into the built or failed sets.
    fn poll(&mut self) {
        let done: Vec<usize> = self
            .building
            .iter_mut()
            .filter_map(|(&level, (_, task))| task.is_finished().then_some(level))
            .collect();
        for level in done {
            let (prepared, mut task) = self.building.remove(&level).expect("listed above");
            match block_on(future::poll_once(&mut task)).expect("the task has finished") {
                Ok(sets) => {
                    info!(
                        "level {level}: cell-exact sets of {} cells, {} entries ({} MiB)",
                        sets.cells(),
                        sets.ids.len(),
                        sets.bytes() >> 20
                    );
                    self.failed.remove(&level);
                    self.built.insert(level, (prepared, Arc::new(sets)));
                }
                Err(e) => {
                    let message = format!("cell-exact sets of level {level}: {e}");
                    self.failed.insert(level, (prepared, message));
                }
            }
        }
    }

    /// The running build's stage and share done, for the overlay.
    pub fn progress(&self) -> Option<super::super::level::StageSnapshot> {
        self.busy().then(|| self.progress.snapshot()).flatten()
    }

    /// Whether a build is running (its callers need not spin the cores it uses).
    pub fn busy(&self) -> bool {
        !self.building.is_empty()
    }

    /// Level `level`'s sets, if built over `prepared`.
    pub fn get(&self, level: usize, prepared: &Arc<PreparedLevel>) -> Option<Arc<FlatCellSets>> {
        self.built
            .get(&level)
            .filter(|(p, _)| Arc::ptr_eq(p, prepared))
            .map(|(_, s)| s.clone())
    }
}
