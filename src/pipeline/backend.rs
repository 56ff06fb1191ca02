//! The one place a nearest-landmark backend is chosen, validated and built: `render`,
//! `compare`, `bench` and the viewer's settings all go through [`Backend`] and
//! [`PreparedBackend`], as openTSNE picks its kNN index from one table.

use super::PipelineError;
use crate::dr::Progress;
use crate::mapping::{
    CellExactBackend, CellExactParams, CellExactSets, CellListBackend, CellLists, CellParams,
    FlatCellSets, HnswParams, LandmarkSet, LandmarkTree, LevelMaps, NearestLandmark, SampleGrid,
    TreeBackend, UsearchBackend, MAX_BEAM,
};
use crate::volume::Volume;

/// A nearest-landmark backend of full-data mode, with its parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Backend {
    /// Brute force over all landmarks (the accuracy reference).
    Exact,
    /// An HNSW index over the landmarks (the thesis's method), USearch's: the fastest
    /// in-process HNSW measured here (benches/results/2026-12-22-usearch).
    Hnsw(HnswParams),
    /// The 8 corner voxels' nearest landmarks, then a best-first search on the landmark graph.
    Cell(CellParams),
    /// A precomputed candidate list per cell; a sample measures only its cell's list.
    CellList,
    /// `CellList`, then a best-first search seeded with the whole list, keeping `beam`
    /// entries.
    CellListDescent {
        /// Entries of the search's candidate list, 1..=[`MAX_BEAM`].
        beam: usize,
    },
    /// Per cell a candidate set that provably holds every sample's exact nearest landmark
    /// (built lazily, the first time a ray reaches the cell); a sample scans only its set.
    CellExact(CellExactParams),
    /// An exact search over a ball tree of the landmarks (built per level in seconds): the
    /// exact backend's answers without its full scan, and no per-cell table.
    Tree,
}

/// Checks a best-first search's list length: 1..=[`MAX_BEAM`].
pub fn check_beam(beam: usize) -> Result<usize, String> {
    if (1..=MAX_BEAM).contains(&beam) {
        Ok(beam)
    } else {
        Err(format!(
            "expected a list length from 1 to {MAX_BEAM}, got {beam}"
        ))
    }
}

/// Parses a `--cell-beam` value: 1..=[`MAX_BEAM`].
pub fn parse_beam(text: &str) -> Result<usize, String> {
    text.trim()
        .parse::<usize>()
        .ok()
        .and_then(|b| check_beam(b).ok())
        .ok_or_else(|| format!("expected a list length from 1 to {MAX_BEAM}, got {text:?}"))
}

impl Backend {
    /// Fails with a clear message when a parameter is out of range.
    pub fn validate(&self) -> Result<(), PipelineError> {
        let bad = |m: String| Err(PipelineError::Backend(m));
        match *self {
            Backend::Hnsw(p) if p.ef == 0 => {
                bad("the HNSW search beam (ef) must be at least 1".into())
            }
            Backend::Hnsw(p) if p.m < 2 => bad("HNSW needs at least 2 links per node (M)".into()),
            Backend::Cell(p) => check_beam(p.beam)
                .map_err(|e| PipelineError::Backend(format!("cell list: {e}")))
                .map(drop),
            Backend::CellListDescent { beam } => check_beam(beam)
                .map_err(|e| PipelineError::Backend(format!("cell list: {e}")))
                .map(drop),
            _ => Ok(()),
        }
    }

    /// Whether the backend needs the level's maps (every backend but HNSW, which only needs
    /// the landmark rows and so also serves the flat baseline's level 0).
    pub fn needs_maps(&self) -> bool {
        !matches!(self, Backend::Hnsw(_) | Backend::Tree)
    }

    /// Whether the backend searches from the per-voxel and per-cell nearest landmarks or the
    /// search graph, which only the full maps hold ([`crate::mapping::MapScope::Full`]).
    pub fn needs_full_maps(&self) -> bool {
        !matches!(self, Backend::Hnsw(_) | Backend::Exact | Backend::Tree)
    }

    /// Short label for reports: `exact`, `hnsw ef 16`, `cell list 8`, `cell-list`,
    /// `cell-list descent 4`, `cell-exact`.
    pub fn label(&self) -> String {
        match self {
            Backend::Exact => "exact".into(),
            Backend::Hnsw(p) => format!("hnsw ef {}", p.ef),
            Backend::Cell(p) => format!("cell list {}", p.beam),
            Backend::CellList => "cell-list".into(),
            Backend::CellListDescent { beam } => format!("cell-list descent {beam}"),
            Backend::CellExact(_) => "cell-exact".into(),
            Backend::Tree => "tree".into(),
        }
    }
}

/// A backend with what it needs beyond the level maps (an HNSW index, per-cell candidate
/// lists or sets), built once and borrowed by every frame.
pub struct PreparedBackend<'a> {
    choice: Backend,
    landmarks: &'a LandmarkSet,
    maps: Option<&'a LevelMaps>,
    volume: &'a Volume,
    hnsw: Option<UsearchBackend<'a>>,
    tree: Option<LandmarkTree>,
    lists: Option<CellLists>,
    exact_sets: Option<CellExactSets>,
    /// Whether a backend with per-cell candidate sets lets rays skip cells that show nothing.
    skip_empty: bool,
}

impl<'a> PreparedBackend<'a> {
    /// Validates `choice` and builds its index or lists over `landmarks` (the rows of `maps`
    /// when there are maps; level 0 has none and serves only HNSW).
    pub fn new(
        choice: Backend,
        landmarks: &'a LandmarkSet,
        maps: Option<&'a LevelMaps>,
        volume: &'a Volume,
        progress: &dyn Progress,
    ) -> Result<Self, PipelineError> {
        choice.validate()?;
        if choice.needs_maps() && maps.is_none() {
            return Err(PipelineError::Backend(format!(
                "the {} backend needs the level's maps; a level without them (the flat \
                 baseline) renders with hnsw",
                choice.label()
            )));
        }
        if let (true, Some(m)) = (choice.needs_full_maps(), maps) {
            m.check_full()?;
        }
        let hnsw = match choice {
            Backend::Hnsw(params) => {
                progress.stage("HNSW index", 1);
                let index = UsearchBackend::build(landmarks, params)?;
                progress.advance(1);
                progress.finish();
                Some(index)
            }
            _ => None,
        };
        let tree = (choice == Backend::Tree).then(|| {
            progress.note("building the landmark tree…");
            LandmarkTree::build(landmarks)
        });
        let lists = match (choice, maps) {
            (Backend::CellList | Backend::CellListDescent { .. }, Some(m)) => {
                progress.note("building the per-cell candidate lists…");
                // The lattice points are answered with the default cell search, whatever the
                // per-sample search's list length.
                Some(CellLists::build(
                    volume.attributes_slice(),
                    volume.channel_count(),
                    crate::mapping::SampleGrid::of(volume),
                    &m.nearest,
                    &m.cell(CellParams::default())?,
                    progress,
                )?)
            }
            _ => None,
        };
        // Filled as rays reach the cells, and kept for every frame this backend renders.
        let exact_sets = match choice {
            Backend::CellExact(params) => Some(CellExactSets::with_params(
                volume.grid_voxel_count(),
                params,
            )),
            _ => None,
        };
        Ok(Self {
            choice,
            landmarks,
            maps,
            volume,
            hnsw,
            tree,
            lists,
            exact_sets,
            skip_empty: true,
        })
    }

    /// The backend with `sets` (e.g. loaded from the store) in place of its empty cell-exact
    /// sets; fails for another backend or sets of another grid.
    pub fn with_cell_exact_sets(mut self, sets: CellExactSets) -> Result<Self, PipelineError> {
        match &self.exact_sets {
            Some(own) if own.cells() == sets.cells() && own.params() == sets.params() => {
                self.exact_sets = Some(sets);
                Ok(self)
            }
            _ => Err(PipelineError::Backend(format!(
                "cell-exact sets of {} cells do not fit the {} backend on this grid",
                sets.cells(),
                self.choice.label()
            ))),
        }
    }

    /// The backend, borrowing what [`Self::new`] built.
    pub fn nearest(&self) -> Result<Box<dyn NearestLandmark + '_>, PipelineError> {
        self.nearest_with_skipping(self.skip_empty)
    }

    /// [`Self::nearest`] with full-data empty-space skipping on or off for this backend only
    /// (one set of cell-exact sets can serve both, as `bench` times them side by side).
    pub fn nearest_with_skipping(
        &self,
        skip_empty: bool,
    ) -> Result<Box<dyn NearestLandmark + '_>, PipelineError> {
        let maps = || self.maps.expect("checked in new");
        Ok(match self.choice {
            Backend::Exact => Box::new(maps().exact()),
            Backend::Hnsw(_) => Box::new(self.hnsw.as_ref().expect("built in new")),
            Backend::Cell(params) => Box::new(maps().cell(params)?),
            Backend::CellList => Box::new(CellListBackend::new(
                self.landmarks,
                self.lists.as_ref().expect("built in new"),
            )?),
            Backend::CellListDescent { beam } => Box::new(
                CellListBackend::new(self.landmarks, self.lists.as_ref().expect("built in new"))?
                    .with_descent(&maps().search_graph, beam)?,
            ),
            Backend::CellExact(_) => Box::new(
                CellExactBackend::new(
                    self.landmarks,
                    self.volume.attributes_slice(),
                    SampleGrid::of(self.volume),
                    &maps().nearest,
                    &maps().cell_nearest,
                    self.exact_sets.as_ref().expect("built in new"),
                )?
                .with_skipping(skip_empty),
            ),
            Backend::Tree => Box::new(
                TreeBackend::new(self.landmarks, self.tree.as_ref().expect("built in new"))
                    .with_settling(skip_empty),
            ),
        })
    }

    /// Turns full-data empty-space skipping on (the default) or off for the backends with
    /// per-cell candidate sets (cell-exact) or cell verdicts (tree, which also settles cells
    /// of one visible colour); it changes no pixel, only the time.
    pub fn set_skip_empty(&mut self, on: bool) {
        self.skip_empty = on;
    }

    /// Sets the HNSW search beam (at least 1) without rebuilding the index, so one index
    /// serves several ef values; does nothing for the other backends.
    pub fn set_ef(&mut self, ef: usize) {
        if let (Backend::Hnsw(params), Some(index)) = (&mut self.choice, &mut self.hnsw) {
            params.ef = ef.max(1);
            index.set_ef(ef);
        }
    }

    /// The choice it was built for.
    pub fn choice(&self) -> Backend {
        self.choice
    }

    /// The per-cell candidate lists, for the cell-list backends.
    pub fn cell_lists(&self) -> Option<&CellLists> {
        self.lists.as_ref()
    }

    /// The landmark tree, for the tree backend (its scan counts cover every frame so far).
    pub fn landmark_tree(&self) -> Option<&LandmarkTree> {
        self.tree.as_ref()
    }

    /// The per-cell candidate sets built so far, for the cell-exact backend.
    pub fn cell_exact_sets(&self) -> Option<&CellExactSets> {
        self.exact_sets.as_ref()
    }
}

/// Bytes of memory one flat cell-exact entry costs while the GPU's table is made: 4 in its set,
/// 4 in the flat table, 4 in the texture's data and 4 of slack for the sets' boxes.
const FLAT_ENTRY_BYTES: u64 = 16;

/// Every cell's cell-exact candidate set over `maps` (a level's full maps) on `volume`, those
/// `sets` lacks built now into it, flattened for a renderer that reads them all up front (the
/// GPU's full-data mode). Refused, within seconds where an estimate shows it, when the table
/// would not fit the memory available ([`FLAT_ENTRY_BYTES`] per entry) or 32-bit offsets.
pub fn flat_cell_exact_sets(
    volume: &Volume,
    maps: &LevelMaps,
    sets: &CellExactSets,
    progress: &dyn Progress,
) -> Result<FlatCellSets, PipelineError> {
    maps.check_full()?;
    // Each entry is held by its set, by the flat table and by the upload's copy.
    let max_entries = super::memory::memory_budget()?
        .map_or(usize::MAX, |bytes| (bytes / FLAT_ENTRY_BYTES) as usize);
    let backend = CellExactBackend::new(
        &maps.landmarks,
        volume.attributes_slice(),
        SampleGrid::of(volume),
        &maps.nearest,
        &maps.cell_nearest,
        sets,
    )?;
    Ok(backend.flatten_all(max_entries, progress)?)
}
