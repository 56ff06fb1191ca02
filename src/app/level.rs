//! What the renderers need of one HSNE level, and the ECS state that picks mode and level.
//!
//! The viewer asks a [`LevelSource`] for a level's [`LevelData`] the first time the level is
//! shown and keeps it in [`Levels`]; [`super::material`] turns it into GPU buffers for the
//! active [`RendererMode`] only.

use crate::cli::preprocess::{load_or_embed, Loaded};
use crate::dr::influence::DEFAULT_THRESHOLD;
use crate::dr::tsne::TsneParams;
use crate::mapping::{LevelMaps, PositionRule, DEFAULT_GRAPH_K};
use crate::tf::labels::LabelTf;
use crate::tf::{Rgba, TfRaster};
use crate::volume::Volume;
use anyhow::{bail, Context, Result};
use bevy::prelude::*;
use std::collections::HashMap;
use std::sync::Arc;

/// Which renderer the material runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RenderMode {
    /// Maximum intensity of one channel (a preview that needs no hierarchy).
    Channel,
    /// Full-data mode: interpolate all attributes, find the sample's landmark (cell search),
    /// take its TF colour.
    Full,
    /// 2D-position mode: interpolate the voxels' max-influence embedding positions, look the
    /// TF raster up.
    Position,
}

/// The active renderer and level; changing it makes the material rebuild its GPU data.
#[derive(Resource, Debug, Clone, Copy, PartialEq, Eq)]
pub struct RendererMode {
    /// Renderer.
    pub mode: RenderMode,
    /// HSNE level (1 = finest landmark level); unused in [`RenderMode::Channel`].
    pub level: usize,
}

/// One level, ready for the renderers.
pub struct LevelData {
    /// The level's maps: landmark rows, per-voxel and per-cell nearest landmark, search graph,
    /// max-influence landmark.
    pub maps: LevelMaps,
    /// One straight RGBA per landmark (full mode).
    pub landmark_colours: Vec<Rgba>,
    /// Per-voxel 2D position: the max-influence landmark's embedding position (position mode).
    pub voxel_positions: Vec<[f32; 2]>,
    /// The TF raster over the embedding's bounding box (position mode).
    pub raster: TfRaster,
}

/// Builds [`LevelData`] on request (the viewer does not know where hierarchies come from).
pub trait LevelSource: Send + Sync {
    /// Number of landmark levels (levels 1..=count exist).
    fn level_count(&self) -> usize;
    /// Level `level`'s data.
    fn level(&self, level: usize) -> Result<LevelData>;
}

/// The level source and the levels built so far.
#[derive(Resource, Clone)]
pub struct Levels {
    source: Option<Arc<dyn LevelSource>>,
    built: HashMap<usize, Arc<LevelData>>,
}

impl Levels {
    /// Levels from `source`; `None` allows only [`RenderMode::Channel`].
    pub fn new(source: Option<Arc<dyn LevelSource>>) -> Self {
        Self {
            source,
            built: HashMap::new(),
        }
    }

    /// Number of landmark levels (0 without a source).
    pub fn count(&self) -> usize {
        self.source.as_ref().map_or(0, |s| s.level_count())
    }

    /// Level `level`'s data, built on first use.
    pub fn get(&mut self, level: usize) -> Result<Arc<LevelData>> {
        if let Some(data) = self.built.get(&level) {
            return Ok(data.clone());
        }
        let source = self
            .source
            .as_ref()
            .context("this viewer was started without a hierarchy (use --mode full|position)")?;
        let data = Arc::new(source.level(level)?);
        self.built.insert(level, data.clone());
        Ok(data)
    }
}

/// Levels of a cached HSNE hierarchy, coloured by the labels TF, as `hsne-volume render
/// --tf labels` colours them.
pub struct HierarchyLevels {
    volume: Arc<Volume>,
    loaded: Loaded,
    tsne: TsneParams,
    raster_side: usize,
}

impl HierarchyLevels {
    /// Levels of `loaded` (the hierarchy of `volume`), embedded with `tsne`, with TF rasters
    /// of `raster_side`² texels. The labels TF needs labelled data.
    pub fn new(
        volume: Arc<Volume>,
        loaded: Loaded,
        tsne: TsneParams,
        raster_side: usize,
    ) -> Result<Self> {
        if volume.labels().is_none() {
            bail!(
                "the viewer colours levels with the labels TF, which needs labelled data (the \
                 phantom, or --label-file)"
            );
        }
        Ok(Self {
            volume,
            loaded,
            tsne,
            raster_side,
        })
    }
}

impl LevelSource for HierarchyLevels {
    fn level_count(&self) -> usize {
        self.loaded.hierarchy.levels.len()
    }

    fn level(&self, level: usize) -> Result<LevelData> {
        let levels = &self.loaded.hierarchy.levels;
        if level == 0 || level > levels.len() {
            bail!(
                "level {level} does not exist in the viewer: the hierarchy has landmark levels 1 \
                 to {}",
                levels.len()
            );
        }
        let volume = &*self.volume;
        let embedding = load_or_embed(volume, &self.loaded, level, &self.tsne)?
            .embedding
            .positions;
        info!("building the level {level} maps…");
        let maps = LevelMaps::for_level(volume, levels, level, DEFAULT_THRESHOLD, DEFAULT_GRAPH_K)?;
        let labels = volume.labels().context("labelled data")?;
        let landmark_colours =
            LabelTf::phantom().landmark_colours(labels, maps.landmarks.original_voxel())?;
        // The same raster as `hsne-volume render --tf labels`.
        let raster = LabelTf::raster(&embedding, &landmark_colours, self.raster_side)?;
        let voxel_positions = maps.positions(&embedding, PositionRule::MaxInfluence)?;
        Ok(LevelData {
            maps,
            landmark_colours,
            voxel_positions,
            raster,
        })
    }
}

/// Owns [`RendererMode`] and [`Levels`]; keys: `C` channel preview, `F` full-data mode, `P`
/// 2D-position mode, `PageUp`/`PageDown` a coarser/finer level.
pub struct RendererPlugin {
    /// The renderer and level shown first.
    pub start: RendererMode,
    /// Where levels come from (`None`: only the channel preview).
    pub source: Option<Arc<dyn LevelSource>>,
}

impl Plugin for RendererPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(self.start)
            .insert_resource(Levels::new(self.source.clone()))
            .add_systems(Update, switch_renderer_with_keys);
    }
}

fn switch_renderer_with_keys(
    keys: Res<ButtonInput<KeyCode>>,
    levels: Res<Levels>,
    mut renderer: ResMut<RendererMode>,
) {
    let mut next = *renderer;
    let count = levels.count();
    if keys.just_pressed(KeyCode::KeyC) {
        next.mode = RenderMode::Channel;
    }
    if count > 0 {
        if keys.just_pressed(KeyCode::KeyF) {
            next.mode = RenderMode::Full;
        }
        if keys.just_pressed(KeyCode::KeyP) {
            next.mode = RenderMode::Position;
        }
        if keys.just_pressed(KeyCode::PageUp) {
            next.level = (next.level + 1).min(count);
        }
        if keys.just_pressed(KeyCode::PageDown) {
            next.level = next.level.saturating_sub(1).max(1);
        }
    }
    // Only a real change marks the resource changed.
    if next != *renderer {
        *renderer = next;
    }
}
