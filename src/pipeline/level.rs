//! One HSNE level prepared for the renderers, and the sources the viewer asks for levels.
//!
//! A [`LevelSource`] knows where hierarchies come from; the viewer asks it for a level's
//! [`PreparedLevel`] the first time the level is shown, on a background task, and never learns
//! about caches or command lines.

use super::embedding::load_or_embed;
use super::hierarchy::Loaded;
use super::PipelineError;
use crate::dr::drill::DrillDown;
use crate::dr::tsne::TsneParams;
use crate::dr::Progress;
use crate::mapping::{LevelMaps, MapScope, PositionRule};
use crate::tf::labels::LabelTf;
use crate::tf::unlabelled;
use crate::tf::{Rgba, TfRaster};
use crate::volume::Volume;
use std::sync::{Arc, OnceLock};

/// One level, ready for the renderers.
pub struct PreparedLevel {
    /// The level's maps: landmark rows, per-voxel and per-cell nearest landmark, search graph,
    /// max-influence landmark; or, in [`MapScope::Positions`], the first and the last only.
    pub maps: LevelMaps,
    /// One straight RGBA per landmark (full mode).
    pub landmark_colours: Vec<Rgba>,
    /// Per-voxel 2D position: the max-influence landmark's embedding position (position mode).
    pub voxel_positions: Vec<[f32; 2]>,
    /// The TF raster over the embedding's bounding box (position mode).
    pub raster: TfRaster,
    /// The level's 2D embedding, one position per landmark.
    pub embedding: Vec<[f32; 2]>,
    /// Each landmark's weight (the voxels it stands for).
    pub weights: Vec<f32>,
    /// Position mode's empty-space footprints on the raster geometry of [`Self::raster`],
    /// worked out the first time they are asked for (`None`: they could not be made).
    footprints: OnceLock<Option<crate::render::skip::PositionFootprints>>,
}

impl PreparedLevel {
    /// The cells' texel footprints of position mode on `volume`'s grid and this level's
    /// raster geometry, for empty-space skipping (made once; `None` if the raster is too large
    /// for them).
    pub fn footprints(&self, volume: &Volume) -> Option<&crate::render::skip::PositionFootprints> {
        self.footprints
            .get_or_init(|| {
                crate::render::skip::PositionFootprints::new(
                    crate::mapping::SampleGrid::of(volume),
                    &self.voxel_positions,
                    &self.raster,
                )
                .ok()
            })
            .as_ref()
    }
}

/// Prepares landmark level `level` of `loaded` (the hierarchy of `volume`): its embedding
/// (cached), its maps of `scope` (or more, when the store holds them), its `colours` and a
/// raster of `raster_side`² texels, as `hsne-volume render --tf auto` colours it.
#[allow(clippy::too_many_arguments)]
pub fn prepare_level(
    volume: &Volume,
    loaded: &Loaded,
    level: usize,
    scope: MapScope,
    tsne: &TsneParams,
    colours: &DefaultColours,
    raster_side: usize,
    progress: &dyn Progress,
) -> Result<PreparedLevel, PipelineError> {
    loaded.check_landmark_level(level)?;
    let levels = &loaded.hierarchy.levels;
    let embedding = load_or_embed(volume, loaded, level, tsne, progress)?
        .embedding
        .positions;
    // Max-influence positions only, so no chained influence map: at the thesis size level 2's
    // does not fit in memory beside the hierarchy. Cached: a revisited level loads.
    let maps = match scope {
        MapScope::Full => super::maps::load_or_build_maps(volume, loaded, level, progress)?,
        MapScope::Positions => {
            super::maps::load_or_build_position_maps(volume, loaded, level, progress)?
        }
    };
    let landmark_colours =
        colours.landmark_colours(volume, &embedding, maps.landmarks.original_voxel())?;
    // The same raster as `hsne-volume render --tf auto`.
    let raster = LabelTf::raster(&embedding, &landmark_colours, raster_side)?;
    let voxel_positions = maps.positions(&embedding, PositionRule::MaxInfluence)?;
    Ok(PreparedLevel {
        maps,
        landmark_colours,
        voxel_positions,
        raster,
        embedding,
        weights: levels[level - 1].weights.clone(),
        footprints: OnceLock::new(),
    })
}

/// The colours levels open with, worked out once per volume: the labels TF on labelled data,
/// else every landmark by its place in the embedding with the background transparent
/// ([`crate::tf::unlabelled`]).
pub enum DefaultColours {
    /// The labels TF of the volume's labels and label table.
    Labels(LabelTf),
    /// The embedding colour map, with these voxels background.
    Embedding(Vec<bool>),
}

impl DefaultColours {
    /// The labels TF when `volume` has labels, else the embedding colour map.
    pub fn of(volume: &Volume) -> Self {
        match LabelTf::of_volume(volume) {
            Some(tf) => Self::Labels(tf),
            None => Self::embedding(volume),
        }
    }

    /// The embedding colour map, labels or not. In a masked volume the mask has taken the
    /// background away already: every modelled voxel is coloured.
    pub fn embedding(volume: &Volume) -> Self {
        if volume.foreground().is_some() {
            return Self::Embedding(vec![false; volume.voxel_count()]);
        }
        Self::Embedding(unlabelled::background_voxels(
            volume.attributes_slice(),
            volume.channel_count(),
        ))
    }

    /// The colours of a level's landmarks (`original_voxel`, at `embedding`) of `volume`.
    pub fn landmark_colours(
        &self,
        volume: &Volume,
        embedding: &[[f32; 2]],
        original_voxel: &[u32],
    ) -> Result<Vec<Rgba>, PipelineError> {
        Ok(match self {
            Self::Labels(tf) => {
                let labels = volume.labels().ok_or(PipelineError::NoLabels)?;
                tf.landmark_colours(labels, original_voxel)?
            }
            Self::Embedding(background) => {
                unlabelled::embedding_colours(embedding, original_voxel, background)?
            }
        })
    }
}

/// Builds [`PreparedLevel`]s on request (the viewer does not know where hierarchies come from).
pub trait LevelSource: Send + Sync {
    /// Number of landmark levels (levels 1..=count exist).
    fn level_count(&self) -> usize;
    /// Level `level`'s data with at least the maps of `scope`; long steps report to
    /// `progress`.
    fn level(
        &self,
        level: usize,
        scope: MapScope,
        progress: &dyn Progress,
    ) -> Result<PreparedLevel, PipelineError>;
    /// Where the levels' cell-exact sets are kept between runs (`None`: nowhere).
    fn sets_store(&self) -> Option<super::cell_sets::SetsStore> {
        None
    }
    /// The drill-down from landmarks `selected` of `level` into level `level − 1`.
    fn drill_down(
        &self,
        level: usize,
        selected: &[u32],
        progress: &dyn Progress,
    ) -> Result<DrillDown, PipelineError>;
}

/// Levels of a cached HSNE hierarchy, coloured by the labels TF.
pub struct HierarchyLevels {
    volume: Arc<Volume>,
    loaded: Loaded,
    tsne: TsneParams,
    raster_side: usize,
    colours: DefaultColours,
}

impl HierarchyLevels {
    /// Levels of `loaded` (the hierarchy of `volume`), embedded with `tsne`, with TF rasters
    /// of `raster_side`² texels, opened with the volume's [`DefaultColours`].
    pub fn new(volume: Arc<Volume>, loaded: Loaded, tsne: TsneParams, raster_side: usize) -> Self {
        Self {
            colours: DefaultColours::of(&volume),
            volume,
            loaded,
            tsne,
            raster_side,
        }
    }

    /// The hierarchy and where it came from.
    pub fn loaded(&self) -> &Loaded {
        &self.loaded
    }
}

impl LevelSource for HierarchyLevels {
    fn level_count(&self) -> usize {
        self.loaded.hierarchy.levels.len()
    }

    fn sets_store(&self) -> Option<super::cell_sets::SetsStore> {
        Some(super::cell_sets::SetsStore::of(&self.loaded))
    }

    fn level(
        &self,
        level: usize,
        scope: MapScope,
        progress: &dyn Progress,
    ) -> Result<PreparedLevel, PipelineError> {
        prepare_level(
            &self.volume,
            &self.loaded,
            level,
            scope,
            &self.tsne,
            &self.colours,
            self.raster_side,
            progress,
        )
    }

    fn drill_down(
        &self,
        level: usize,
        selected: &[u32],
        progress: &dyn Progress,
    ) -> Result<DrillDown, PipelineError> {
        Ok(crate::dr::drill::drill_down(
            &self.loaded.hierarchy,
            self.volume.attributes_slice(),
            level,
            selected,
            &self.tsne,
            progress,
        )?)
    }
}

/// A loader of the cached hierarchy (or its build), run on first use.
pub type HierarchyLoader =
    Box<dyn Fn(&dyn Progress) -> Result<Loaded, PipelineError> + Send + Sync>;

/// [`HierarchyLevels`] whose hierarchy is loaded or built the first time a level is asked
/// for, on the level task: the viewer opens at once on the channel preview, and picking full
/// or position mode starts the hierarchy.
pub struct LazyHierarchyLevels {
    volume: Arc<Volume>,
    load: HierarchyLoader,
    tsne: TsneParams,
    raster_side: usize,
    expected_levels: usize,
    inner: OnceLock<Result<HierarchyLevels, String>>,
}

impl LazyHierarchyLevels {
    /// Levels of the hierarchy `load` returns; `expected_levels` (what was asked for) stands
    /// for the level count until it is loaded.
    pub fn new(
        volume: Arc<Volume>,
        load: HierarchyLoader,
        tsne: TsneParams,
        raster_side: usize,
        expected_levels: usize,
    ) -> Self {
        Self {
            volume,
            load,
            tsne,
            raster_side,
            expected_levels,
            inner: OnceLock::new(),
        }
    }

    fn levels(&self, progress: &dyn Progress) -> Result<&HierarchyLevels, PipelineError> {
        let inner = self.inner.get_or_init(|| {
            (self.load)(progress)
                .map(|loaded| {
                    HierarchyLevels::new(self.volume.clone(), loaded, self.tsne, self.raster_side)
                })
                .map_err(|e| super::error_chain(&e))
        });
        inner
            .as_ref()
            .map_err(|e| PipelineError::Unavailable(e.clone()))
    }
}

impl LevelSource for LazyHierarchyLevels {
    fn level_count(&self) -> usize {
        match self.inner.get() {
            Some(Ok(h)) => h.level_count(),
            Some(Err(_)) => 0,
            None => self.expected_levels,
        }
    }

    fn level(
        &self,
        level: usize,
        scope: MapScope,
        progress: &dyn Progress,
    ) -> Result<PreparedLevel, PipelineError> {
        self.levels(progress)?.level(level, scope, progress)
    }

    fn sets_store(&self) -> Option<super::cell_sets::SetsStore> {
        match self.inner.get() {
            Some(Ok(h)) => h.sets_store(),
            _ => None,
        }
    }

    fn drill_down(
        &self,
        level: usize,
        selected: &[u32],
        progress: &dyn Progress,
    ) -> Result<DrillDown, PipelineError> {
        self.levels(progress)?.drill_down(level, selected, progress)
    }
}
