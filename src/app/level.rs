//! What the renderers need of one HSNE level, and the ECS state that picks mode and level.
//!
//! The viewer asks a [`LevelSource`] for a level's [`PreparedLevel`] the first time the level
//! is shown, on a background task (the old picture stays until the new maps are ready), and
//! keeps it in [`Levels`]; the material turns it into GPU buffers for the active
//! [`RendererMode`] only.

use super::intent::{SetLevel, SetMode, ViewerSet};
use crate::dr::drill::DrillDown;
use crate::dr::Progress;
use crate::pipeline::{LevelSource, PipelineError, PreparedLevel};
use bevy::prelude::*;
use bevy::tasks::{block_on, futures_lite::future, AsyncComputeTaskPool, Task};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

pub use super::intent::RenderMode;

/// The active renderer and level; changing it makes the material rebuild its GPU data.
#[derive(Resource, Debug, Clone, Copy, PartialEq, Eq)]
pub struct RendererMode {
    /// Renderer.
    pub mode: RenderMode,
    /// HSNE level (1 = finest landmark level); unused in [`RenderMode::Channel`].
    pub level: usize,
}

/// Long steps of a level build, logged: the viewer shows level state in the overlay.
struct LogProgress;

impl Progress for LogProgress {
    fn stage(&self, name: &str, total: u64) {
        info!("{name} ({total})");
    }

    fn note(&self, text: &str) {
        warn!("{text}");
    }
}

/// The level source, the levels built so far and those being built.
#[derive(Resource)]
pub struct Levels {
    source: Option<Arc<dyn LevelSource>>,
    built: HashMap<usize, Arc<PreparedLevel>>,
    building: HashMap<usize, (Task<Result<PreparedLevel, PipelineError>>, Instant)>,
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
    pub fn request(&mut self, level: usize) -> Option<Arc<PreparedLevel>> {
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
        let task =
            AsyncComputeTaskPool::get().spawn(async move { source.level(level, &LogProgress) });
        self.building.insert(level, (task, Instant::now()));
        None
    }

    /// Level `level`'s data if it is built (never starts a build).
    pub fn get(&self, level: usize) -> Option<Arc<PreparedLevel>> {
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
    ) -> Option<Task<Result<DrillDown, PipelineError>>> {
        let source = self.source.clone()?;
        Some(
            AsyncComputeTaskPool::get()
                .spawn(async move { source.drill_down(level, &selected, &LogProgress) }),
        )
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
                    let text = crate::pipeline::error_chain(&e);
                    error!("cannot build level {level}: {text}");
                    self.failed.insert(level, text);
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
            .add_systems(Update, switch_renderer_with_keys.in_set(ViewerSet::Input))
            .add_systems(
                Update,
                (poll_level_builds, apply_renderer_intents)
                    .chain()
                    .in_set(ViewerSet::Levels),
            );
    }
}

/// Follows [`SetMode`] and [`SetLevel`]; a new level starts building at once.
fn apply_renderer_intents(
    mut modes: MessageReader<SetMode>,
    mut level_requests: MessageReader<SetLevel>,
    mut levels: ResMut<Levels>,
    mut renderer: ResMut<RendererMode>,
) {
    let mut next = *renderer;
    for SetMode(m) in modes.read() {
        next.mode = *m;
    }
    for SetLevel(l) in level_requests.read() {
        next.level = *l;
        levels.request(*l);
    }
    // Only a real change marks the resource changed.
    if next != *renderer {
        *renderer = next;
    }
}

fn switch_renderer_with_keys(
    keys: Res<ButtonInput<KeyCode>>,
    typing: Option<Res<bevy_egui::input::EguiWantsInput>>,
    levels: Res<Levels>,
    renderer: Res<RendererMode>,
    mut modes: MessageWriter<SetMode>,
    mut level_requests: MessageWriter<SetLevel>,
) {
    if typing.is_some_and(|t| t.wants_any_keyboard_input()) {
        return;
    }
    let count = levels.count();
    if keys.just_pressed(KeyCode::KeyC) {
        modes.write(SetMode(RenderMode::Channel));
    }
    if count == 0 {
        return;
    }
    if keys.just_pressed(KeyCode::KeyF) {
        modes.write(SetMode(RenderMode::Full));
    }
    if keys.just_pressed(KeyCode::KeyP) {
        modes.write(SetMode(RenderMode::Position));
    }
    let level = renderer.level;
    if keys.just_pressed(KeyCode::PageUp) && level < count {
        level_requests.write(SetLevel(level + 1));
    }
    if keys.just_pressed(KeyCode::PageDown) && level > 1 {
        level_requests.write(SetLevel(level - 1));
    }
}
