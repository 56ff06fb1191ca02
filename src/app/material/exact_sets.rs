//! Full-data mode's cell-exact search on the GPU: every cell's candidate set
//! ([`crate::mapping::cell_exact`]), built on a background task the first time a level is
//! shown with it and kept per level, flattened into two storage buffers the shader scans.
//!
//! The CPU renderer builds a cell's set the first time a ray reaches it; a fragment shader
//! cannot, so here every cell's set is built before the first frame. That is what bounds the
//! GPU's cell-exact search to volumes and levels whose sets fit: its build costs
//! [`crate::mapping::SetLengths::build_cpu_seconds`] per built set summed over every cell,
//! and its table must fit one storage binding (`Upload::fitting` refuses it otherwise, with
//! the sizes).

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
    failed: HashMap<usize, String>,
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
        let current = |p: &Arc<PreparedLevel>| Arc::ptr_eq(p, prepared);
        match self.built.get(&level) {
            Some((p, sets)) if current(p) => return SetsState::Ready(sets.clone()),
            Some(_) => {
                self.built.remove(&level);
                self.failed.remove(&level);
            }
            None => {}
        }
        if let Some(e) = self.failed.get(&level) {
            return SetsState::Failed(e.clone());
        }
        if self.building.get(&level).is_some_and(|(p, _)| !current(p)) {
            // Built over data no longer shown: dropping the task cancels it.
            self.building.remove(&level);
        }
        if let Some((_, task)) = self.building.get_mut(&level) {
            let Some(result) = block_on(future::poll_once(task)) else {
                return SetsState::Building;
            };
            self.building.remove(&level);
            return match result {
                Ok(sets) => {
                    info!(
                        "level {level}: cell-exact sets of {} cells, {} entries ({} MiB)",
                        sets.cells(),
                        sets.ids.len(),
                        sets.bytes() >> 20
                    );
                    let sets = Arc::new(sets);
                    self.built.insert(level, (prepared.clone(), sets.clone()));
                    SetsState::Ready(sets)
                }
                Err(e) => {
                    let message = format!("cell-exact sets of level {level}: {e}");
                    self.failed.insert(level, message.clone());
                    SetsState::Failed(message)
                }
            };
        }
        let (volume, data, progress) = (volume.clone(), prepared.clone(), self.progress.clone());
        let task = AsyncComputeTaskPool::get().spawn(async move {
            let params = CellExactParams::default();
            let sets = match &store {
                Some(s) => s.load(&volume, &data.maps, params, &*progress),
                None => {
                    crate::mapping::CellExactSets::with_params(volume.grid_voxel_count(), params)
                }
            };
            let flat = flat_cell_exact_sets(&volume, &data.maps, &sets, &*progress)?;
            if let Some(s) = &store {
                s.save(&data.maps, &sets, &*progress);
            }
            Ok(flat)
        });
        self.building.insert(level, (prepared.clone(), task));
        SetsState::Building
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
