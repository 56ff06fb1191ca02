//! What the renderers need of one HSNE level, and the ECS state that picks mode and level.
//!
//! The viewer asks a [`LevelSource`] for a level's [`LevelData`] the first time the level is
//! shown, on a background task (the old picture stays until the new maps are ready), and keeps
//! it in [`Levels`]; [`super::material`] turns it into GPU buffers for the active
//! [`RendererMode`] only.

use crate::cli::preprocess::{load_or_embed, Loaded};
use crate::dr::drill::DrillDown;
use crate::dr::influence::DEFAULT_THRESHOLD;
use crate::dr::tsne::TsneParams;
use crate::dr::NoProgress;
use crate::mapping::{LevelMaps, PositionRule, DEFAULT_GRAPH_K};
use crate::tf::labels::LabelTf;
use crate::tf::{Rgba, TfRaster};
use crate::volume::Volume;
use anyhow::{bail, Context, Result};
use bevy::prelude::*;
use bevy::tasks::{block_on, futures_lite::future, AsyncComputeTaskPool, Task};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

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
    /// The level's 2D embedding, one position per landmark.
    pub embedding: Vec<[f32; 2]>,
    /// Each landmark's weight (the voxels it stands for).
    pub weights: Vec<f32>,
}

/// Builds [`LevelData`] on request (the viewer does not know where hierarchies come from).
pub trait LevelSource: Send + Sync {
    /// Number of landmark levels (levels 1..=count exist).
    fn level_count(&self) -> usize;
    /// Level `level`'s data.
    fn level(&self, level: usize) -> Result<LevelData>;
    /// The drill-down from landmarks `selected` of `level` into level `level − 1`.
    fn drill_down(&self, level: usize, selected: &[u32]) -> Result<DrillDown> {
        let _ = selected;
        bail!("this level source cannot drill down from level {level}")
    }
}

/// The level source, the levels built so far and those being built.
#[derive(Resource)]
pub struct Levels {
    source: Option<Arc<dyn LevelSource>>,
    built: HashMap<usize, Arc<LevelData>>,
    building: HashMap<usize, (Task<Result<LevelData>>, Instant)>,
    failed: HashMap<usize, String>,
}

/// Where a level stands.
#[derive(Debug, Clone, PartialEq)]
pub enum LevelState {
    /// Built and ready.
    Ready,
    /// Being built on a background task, for this many seconds so far.
    Building(f64),
    /// Its build failed with this message.
    Failed(String),
    /// Not asked for yet.
    Absent,
}

impl Levels {
    /// Levels from `source`; `None` allows only [`RenderMode::Channel`].
    pub fn new(source: Option<Arc<dyn LevelSource>>) -> Self {
        Self {
            source,
            built: HashMap::new(),
            building: HashMap::new(),
            failed: HashMap::new(),
        }
    }

    /// Number of landmark levels (0 without a source).
    pub fn count(&self) -> usize {
        self.source.as_ref().map_or(0, |s| s.level_count())
    }

    /// Level `level`'s data when it is built; otherwise starts building it in the background
    /// (once) and returns `None`.
    pub fn request(&mut self, level: usize) -> Option<Arc<LevelData>> {
        if let Some(data) = self.built.get(&level) {
            return Some(data.clone());
        }
        if self.building.contains_key(&level) || self.failed.contains_key(&level) {
            return None;
        }
        let Some(source) = self.source.clone() else {
            self.failed.insert(
                level,
                "this viewer was started without a hierarchy (use --mode full|position)".into(),
            );
            return None;
        };
        let task = AsyncComputeTaskPool::get().spawn(async move { source.level(level) });
        self.building.insert(level, (task, Instant::now()));
        None
    }

    /// Level `level`'s data if it is built (never starts a build).
    pub fn get(&self, level: usize) -> Option<Arc<LevelData>> {
        self.built.get(&level).cloned()
    }

    /// Where level `level` stands.
    pub fn state(&self, level: usize) -> LevelState {
        if self.built.contains_key(&level) {
            LevelState::Ready
        } else if let Some((_, since)) = self.building.get(&level) {
            LevelState::Building(since.elapsed().as_secs_f64())
        } else if let Some(e) = self.failed.get(&level) {
            LevelState::Failed(e.clone())
        } else {
            LevelState::Absent
        }
    }

    /// Starts the drill-down from `selected` landmarks of `level` on a background task.
    pub fn spawn_drill_down(
        &self,
        level: usize,
        selected: Vec<u32>,
    ) -> Option<Task<Result<DrillDown>>> {
        let source = self.source.clone()?;
        Some(AsyncComputeTaskPool::get().spawn(async move { source.drill_down(level, &selected) }))
    }

    /// True while some level is being built.
    pub fn busy(&self) -> bool {
        !self.building.is_empty()
    }

    /// Moves finished builds into the built levels.
    fn poll(&mut self) {
        let done: Vec<usize> = self
            .building
            .iter_mut()
            .filter_map(|(&l, (task, _))| task.is_finished().then_some(l))
            .collect();
        for level in done {
            let (task, since) = self.building.remove(&level).expect("listed above");
            match block_on(future::poll_once(task)).expect("the task has finished") {
                Ok(data) => {
                    info!(
                        "level {level} ready ({} landmarks) after {:.1} s",
                        data.embedding.len(),
                        since.elapsed().as_secs_f64()
                    );
                    self.built.insert(level, Arc::new(data));
                }
                Err(e) => {
                    error!("cannot build level {level}: {e:#}");
                    self.failed.insert(level, format!("{e:#}"));
                }
            }
        }
    }
}

fn poll_level_builds(mut levels: ResMut<Levels>) {
    if levels.busy() {
        levels.poll();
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

    fn drill_down(&self, level: usize, selected: &[u32]) -> Result<DrillDown> {
        Ok(crate::dr::drill::drill_down(
            &self.loaded.hierarchy,
            self.volume.attributes_slice(),
            level,
            selected,
            &self.tsne,
            &crate::dr::NoProgress,
        )?)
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
        // Max-influence positions only, so no chained influence map: at the thesis size
        // level 2's does not fit in memory beside the hierarchy.
        let maps = LevelMaps::for_level_with(
            volume,
            levels,
            level,
            DEFAULT_THRESHOLD,
            DEFAULT_GRAPH_K,
            false,
            &NoProgress,
        )?;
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
            embedding,
            weights: levels[level - 1].weights.clone(),
        })
    }
}

/// A loader of the cached hierarchy (or its build), run on first use.
pub type HierarchyLoader = Box<dyn Fn() -> Result<Loaded> + Send + Sync>;

/// [`HierarchyLevels`] whose hierarchy is loaded or built the first time a level is asked
/// for, on the level task: the viewer opens at once on the channel preview, and picking full
/// or position mode in the overlay starts the hierarchy.
pub struct LazyHierarchyLevels {
    volume: Arc<Volume>,
    load: HierarchyLoader,
    tsne: TsneParams,
    raster_side: usize,
    expected_levels: usize,
    inner: std::sync::OnceLock<std::result::Result<HierarchyLevels, String>>,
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
            inner: std::sync::OnceLock::new(),
        }
    }

    fn levels(&self) -> Result<&HierarchyLevels> {
        let inner = self.inner.get_or_init(|| {
            (self.load)()
                .and_then(|loaded| {
                    HierarchyLevels::new(self.volume.clone(), loaded, self.tsne, self.raster_side)
                })
                .map_err(|e| format!("{e:#}"))
        });
        match inner {
            Ok(h) => Ok(h),
            Err(e) => bail!("{e}"),
        }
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

    fn level(&self, level: usize) -> Result<LevelData> {
        self.levels()?.level(level)
    }

    fn drill_down(&self, level: usize, selected: &[u32]) -> Result<DrillDown> {
        self.levels()?.drill_down(level, selected)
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
            .add_systems(Update, (poll_level_builds, switch_renderer_with_keys));
    }
}

fn switch_renderer_with_keys(
    keys: Res<ButtonInput<KeyCode>>,
    typing: Option<Res<bevy_egui::input::EguiWantsInput>>,
    levels: Res<Levels>,
    mut renderer: ResMut<RendererMode>,
) {
    if typing.is_some_and(|t| t.wants_any_keyboard_input()) {
        return;
    }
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
