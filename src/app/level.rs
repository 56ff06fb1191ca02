//! What the renderers need of one HSNE level, and the ECS state that picks mode and level.
//!
//! The viewer asks a [`LevelSource`] for a level's [`PreparedLevel`] the first time the level
//! is shown, on a background task (the old picture stays until the new maps are ready), and
//! keeps it in [`Levels`]; the material turns it into GPU buffers for the active
//! [`RendererMode`] only.

use super::intent::{SetLevel, SetMode, ViewerSet};
use crate::dr::drill::DrillDown;
use crate::dr::Progress;
use crate::mapping::MapScope;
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

/// The stage a background build is in, shown by the overlay and logged.
#[derive(Default)]
pub struct StageProgress {
    stage: std::sync::Mutex<Option<(String, u64, Instant)>>,
    done: std::sync::atomic::AtomicU64,
}

/// What [`StageProgress`] shows: the stage's name, the share of it done (when it counts its
/// work) and its seconds so far.
#[derive(Debug, Clone, PartialEq)]
pub struct StageSnapshot {
    /// The stage's name.
    pub name: String,
    /// Done / total, when the stage has a total.
    pub fraction: Option<f32>,
    /// Seconds since the stage began.
    pub seconds: f64,
}

impl StageProgress {
    /// The current stage, if one is running.
    pub fn snapshot(&self) -> Option<StageSnapshot> {
        let stage = self.stage.lock().ok()?;
        let (name, total, since) = stage.as_ref()?;
        let done = self.done.load(std::sync::atomic::Ordering::Relaxed);
        Some(StageSnapshot {
            name: name.clone(),
            fraction: (*total > 0).then(|| (done as f64 / *total as f64).min(1.0) as f32),
            seconds: since.elapsed().as_secs_f64(),
        })
    }
}

impl Progress for StageProgress {
    fn stage(&self, name: &str, total: u64) {
        info!("{name} ({total})");
        self.done.store(0, std::sync::atomic::Ordering::Relaxed);
        if let Ok(mut s) = self.stage.lock() {
            *s = Some((name.to_string(), total, Instant::now()));
        }
    }

    fn advance(&self, units: u64) {
        self.done
            .fetch_add(units, std::sync::atomic::Ordering::Relaxed);
    }

    fn finish(&self) {
        if let Ok(mut s) = self.stage.lock() {
            *s = None;
        }
    }

    fn note(&self, text: &str) {
        // Checkpoints and rebuilt cache files: worth a line, not a warning.
        info!("{text}");
    }
}

/// A level's build on a background task, when it began, and the maps it makes.
type LevelBuild = (
    Task<Result<PreparedLevel, PipelineError>>,
    Instant,
    MapScope,
);

/// The level source, the levels built so far and those being built.
#[derive(Resource)]
pub struct Levels {
    source: Option<Arc<dyn LevelSource>>,
    built: HashMap<usize, Arc<PreparedLevel>>,
    building: HashMap<usize, LevelBuild>,
    failed: HashMap<usize, String>,
    /// Levels built for 2D-position mode whose full maps failed.
    failed_full: HashMap<usize, String>,
    progress: Arc<StageProgress>,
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
            failed_full: HashMap::new(),
            progress: Arc::default(),
        }
    }

    /// Number of landmark levels (0 without a source).
    pub fn count(&self) -> usize {
        self.source.as_ref().map_or(0, |s| s.level_count())
    }

    /// Level `level`'s data when it is built; otherwise starts building it in the background
    /// (once) and returns `None`. A first build makes only what 2D-position mode needs
    /// ([`MapScope::Positions`]): a level's chain, which `preprocess` stores, instead of its
    /// searches; [`Self::request_full`] asks for the rest.
    pub fn request(&mut self, level: usize) -> Option<Arc<PreparedLevel>> {
        if let Some(data) = self.built.get(&level) {
            return Some(data.clone());
        }
        if self.building.contains_key(&level) || self.failed.contains_key(&level) {
            return None;
        }
        self.spawn(level, MapScope::Positions);
        None
    }

    /// Level `level`'s data once its full maps are built (full-data mode's search needs
    /// them); otherwise starts building them in the background (once) and returns `None`. The
    /// level's data for 2D-position mode stays in [`Self::get`] meanwhile.
    pub fn request_full(&mut self, level: usize) -> Option<Arc<PreparedLevel>> {
        match self.built.get(&level) {
            Some(data) if data.maps.is_full() => return Some(data.clone()),
            Some(_) => {}
            None if self.building.contains_key(&level) || self.failed.contains_key(&level) => {
                return None
            }
            None => {
                self.spawn(level, MapScope::Full);
                return None;
            }
        }
        if !self.building.contains_key(&level) && !self.failed_full.contains_key(&level) {
            self.spawn(level, MapScope::Full);
        }
        None
    }

    /// What `mode` needs of level `level`: [`Self::request_full`] in full-data mode, else
    /// [`Self::request`].
    pub fn request_for(&mut self, mode: RenderMode, level: usize) -> Option<Arc<PreparedLevel>> {
        if mode == RenderMode::Full {
            self.request_full(level)
        } else {
            self.request(level)
        }
    }

    /// Where level `level` stands for `mode`: [`Self::full_state`] in full-data mode, else
    /// [`Self::state`].
    pub fn state_for(&self, mode: RenderMode, level: usize) -> LevelState {
        if mode == RenderMode::Full {
            self.full_state(level)
        } else {
            self.state(level)
        }
    }

    /// Starts building level `level` with maps of `scope` on a background task.
    fn spawn(&mut self, level: usize, scope: MapScope) {
        let Some(source) = self.source.clone() else {
            self.failed.insert(
                level,
                "this viewer was started without a hierarchy (use --mode full|position)".into(),
            );
            return;
        };
        let progress = self.progress.clone();
        let task = AsyncComputeTaskPool::get()
            .spawn(async move { source.level(level, scope, &*progress) });
        self.building.insert(level, (task, Instant::now(), scope));
    }

    /// Where level `level`'s full maps stand ([`Self::request_full`]).
    pub fn full_state(&self, level: usize) -> LevelState {
        match self.built.get(&level) {
            Some(data) if data.maps.is_full() => LevelState::Ready,
            _ => match (self.building.get(&level), self.failed_full.get(&level)) {
                (Some((_, since, _)), _) => LevelState::Building(since.elapsed().as_secs_f64()),
                (None, Some(e)) => LevelState::Failed(e.clone()),
                (None, None) => self.state(level),
            },
        }
    }

    /// Level `level`'s data if it is built (never starts a build).
    pub fn get(&self, level: usize) -> Option<Arc<PreparedLevel>> {
        self.built.get(&level).cloned()
    }

    /// Where level `level` stands.
    pub fn state(&self, level: usize) -> LevelState {
        if self.built.contains_key(&level) {
            LevelState::Ready
        } else if let Some((_, since, _)) = self.building.get(&level) {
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
        let (source, progress) = (self.source.clone()?, self.progress.clone());
        Some(
            AsyncComputeTaskPool::get()
                .spawn(async move { source.drill_down(level, &selected, &*progress) }),
        )
    }

    /// The stage the background builds are in.
    pub fn progress(&self) -> Option<StageSnapshot> {
        self.progress.snapshot()
    }

    /// Where the source keeps its levels' cell-exact sets between runs.
    pub fn sets_store(&self) -> Option<crate::pipeline::cell_sets::SetsStore> {
        self.source.as_ref().and_then(|s| s.sets_store())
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
            .filter_map(|(&l, (task, _, _))| task.is_finished().then_some(l))
            .collect();
        for level in done {
            let (task, since, scope) = self.building.remove(&level).expect("listed above");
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
                    error!("cannot build level {level} ({scope:?} maps): {text}");
                    if self.built.contains_key(&level) {
                        self.failed_full.insert(level, text);
                    } else {
                        self.failed.insert(level, text);
                    }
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
    /// Build the coarsest level at once and show it in 2D-position mode when it is ready.
    pub auto_start: bool,
}

/// The level the viewer shows by itself once built (`viewer --mode auto`), until the person
/// picks a view.
#[derive(Resource, Debug, Clone, Copy, Default)]
struct AutoStart(Option<usize>);

impl Plugin for RendererPlugin {
    fn build(&self, app: &mut App) {
        let levels = Levels::new(self.source.clone());
        let auto = self.auto_start.then(|| levels.count()).filter(|&n| n > 0);
        app.insert_resource(self.start)
            .insert_resource(AutoStart(auto))
            .add_systems(
                Startup,
                |auto: Res<AutoStart>, mut levels: ResMut<Levels>| {
                    if let Some(l) = auto.0 {
                        levels.request(l);
                    }
                },
            )
            .add_systems(
                Update,
                (show_the_first_level, yield_to_builds)
                    .after(apply_renderer_intents)
                    .in_set(ViewerSet::Levels),
            )
            .insert_resource(levels)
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
        // Full-data mode builds the full maps at once, not the position scope first.
        levels.request_for(next.mode, *l);
    }
    // Only a real change marks the resource changed.
    if next != *renderer {
        *renderer = next;
    }
}

/// `--mode auto`: shows the level asked for at start once it is built, unless the person has
/// chosen a view meanwhile; a hierarchy with fewer levels than asked for shows its coarsest.
fn show_the_first_level(
    mut auto: ResMut<AutoStart>,
    mut levels: ResMut<Levels>,
    mut renderer: ResMut<RendererMode>,
    mut start: Local<Option<RendererMode>>,
) {
    let Some(level) = auto.0 else {
        return;
    };
    let start = *start.get_or_insert(*renderer);
    if *renderer != start {
        auto.0 = None;
        return;
    }
    match levels.state(level) {
        LevelState::Ready => {
            info!("showing level {level} in 2D-position mode");
            *renderer = RendererMode {
                mode: RenderMode::Position,
                level,
            };
            auto.0 = None;
        }
        LevelState::Failed(_) if (1..level).contains(&levels.count()) => {
            let coarsest = levels.count();
            levels.request(coarsest);
            auto.0 = Some(coarsest);
        }
        LevelState::Failed(_) => auto.0 = None,
        _ => {}
    }
}

/// While a level builds behind the channel preview, the window redraws once a second (and
/// on input) instead of continuously: the preview does not change, and on a software renderer
/// every frame takes a core from the build.
fn yield_to_builds(
    levels: Res<Levels>,
    renderer: Res<RendererMode>,
    winit: Option<ResMut<bevy::winit::WinitSettings>>,
) {
    use bevy::winit::{UpdateMode, WinitSettings};
    let Some(mut winit) = winit else {
        return;
    };
    let want = if levels.busy() && renderer.mode == RenderMode::Channel {
        let slow = UpdateMode::reactive(std::time::Duration::from_secs(1));
        WinitSettings {
            focused_mode: slow,
            unfocused_mode: slow,
        }
    } else {
        WinitSettings::default()
    };
    if (winit.focused_mode, winit.unfocused_mode) != (want.focused_mode, want.unfocused_mode) {
        *winit = want;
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
