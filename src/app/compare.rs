//! Comparison screenshots in the viewer: the same view for each chosen level × mode, each
//! taken once that configuration's maps are built and uploaded, then composed into a labelled
//! grid (level, mode, GPU frame time, PSNR against the CPU renderer's full-data exact image of
//! the same level, same camera and TF). The single images are written beside the grid.
//! References and the grid are made on a background task, so the window stays responsive.

use super::intent::{OverlayVisible, RecordComparison, ViewerSet};
use super::level::{LevelState, Levels, RenderMode, RendererMode};
use super::material::{MarchSettings, ShownRenderer};
use super::tf::TfColours;
use super::volume::LoadedVolume;
use crate::render::grid::{compose, GridCell};
use crate::render::metrics::{psnr, save_png};
use crate::render::{render, Camera as CpuCamera, Mode, RenderSettings};
use crate::tf::Rgba;
use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use bevy::tasks::{block_on, futures_lite::future, AsyncComputeTaskPool, Task};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// Frames shown before a configuration's screenshot (timed for its frame time).
const SETTLE_FRAMES: u32 = 4;

/// One captured configuration.
struct Shot {
    level: usize,
    mode: RenderMode,
    image: Option<image::RgbImage>,
    frame_ms: f64,
    colours: Vec<Rgba>,
}

/// A comparison being recorded, and the last one's outcome.
#[derive(Resource, Default)]
pub struct ComparisonRequest {
    configs: Vec<(usize, RenderMode)>,
    next: usize,
    settle: u32,
    timed: (u32, f64),
    waiting: bool,
    out: PathBuf,
    restore: Option<RendererMode>,
    shots: Arc<Mutex<Vec<Shot>>>,
    finishing: Option<Task<Result<PathBuf, String>>>,
    message: Option<String>,
}

impl ComparisonRequest {
    /// Starts recording `levels` × `modes` into the grid `out`.
    fn start(
        &mut self,
        levels: Vec<usize>,
        modes: Vec<RenderMode>,
        out: PathBuf,
    ) -> Result<(), String> {
        if self.running() {
            return Err("a comparison is already being recorded".into());
        }
        if levels.is_empty() || modes.is_empty() {
            return Err("choose at least one existing level and one mode".into());
        }
        self.configs = levels
            .iter()
            .flat_map(|&l| modes.iter().map(move |&m| (l, m)))
            .collect();
        self.next = 0;
        self.settle = 0;
        self.timed = (0, 0.0);
        self.waiting = false;
        self.out = out;
        self.restore = None;
        self.shots = Arc::new(Mutex::new(Vec::new()));
        self.message = None;
        Ok(())
    }

    /// True while recording or composing.
    pub fn running(&self) -> bool {
        self.next < self.configs.len() || self.finishing.is_some()
    }

    /// What the recording is doing, for the overlay.
    pub fn progress(&self) -> String {
        if self.finishing.is_some() {
            "rendering CPU references and composing the grid…".into()
        } else {
            format!("configuration {} of {}", self.next + 1, self.configs.len())
        }
    }

    /// The outcome of the last comparison.
    pub fn last_message(&self) -> Option<String> {
        self.message.clone()
    }
}

/// Records comparisons.
pub struct ComparePlugin;

impl Plugin for ComparePlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<ComparisonRequest>().add_systems(
            Update,
            (start_comparisons, record, finish)
                .chain()
                .in_set(ViewerSet::Upload),
        );
    }
}

/// Follows [`RecordComparison`]; a request that cannot start is reported as a failed
/// comparison.
fn start_comparisons(
    mut requests: MessageReader<RecordComparison>,
    mut request: ResMut<ComparisonRequest>,
) {
    for r in requests.read() {
        if let Err(e) = request.start(r.levels.clone(), r.modes.clone(), r.out.clone()) {
            error!("comparison failed: {e}");
            request.message = Some(format!("comparison failed: {e}"));
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn record(
    mut commands: Commands,
    mut request: ResMut<ComparisonRequest>,
    mut renderer: ResMut<RendererMode>,
    mut levels: ResMut<Levels>,
    shown: Res<ShownRenderer>,
    colours: Res<TfColours>,
    time: Res<Time<Real>>,
    mut visible: ResMut<OverlayVisible>,
    volume: Res<LoadedVolume>,
    march: Res<MarchSettings>,
    cameras: Query<(&GlobalTransform, &Projection), With<Camera3d>>,
    windows: Query<&Window>,
    refinement: Res<super::refine::Refinement>,
) {
    if request.finishing.is_some() || request.next >= request.configs.len() {
        return;
    }
    if request.waiting {
        let done = request.shots.lock().expect("not poisoned").len() > request.next;
        if !done {
            return;
        }
        request.waiting = false;
        request.next += 1;
        request.settle = 0;
        request.timed = (0, 0.0);
        if request.next == request.configs.len() {
            // All shots taken: references and the grid on a background task.
            visible.0 = true;
            if let Some(r) = request.restore.take() {
                *renderer = r;
            }
            let Ok((transform, projection)) = cameras.single() else {
                request.message = Some("no camera".into());
                return;
            };
            let camera = super::camera::cpu_camera_of(transform, projection);
            let size = windows
                .single()
                .map(|w| (w.physical_width(), w.physical_height()))
                .unwrap_or((640, 480));
            let shots = std::mem::take(&mut *request.shots.lock().expect("not poisoned"));
            let mut maps = Vec::new();
            for s in &shots {
                if let Some(d) = levels.get(s.level) {
                    maps.push((s.level, d));
                }
            }
            let volume = volume.0.clone();
            let out = request.out.clone();
            let settings = RenderSettings {
                width: size.0,
                height: size.1,
                step: march.step,
                early_termination: march.early_termination,
                background: march.background,
                record_samples: false,
                clip: march.clip,
            };
            request.finishing =
                Some(AsyncComputeTaskPool::get().spawn(async move {
                    finish_grid(&volume, camera, settings, shots, &maps, &out)
                }));
            return;
        }
    }
    let (level, mode) = request.configs[request.next];
    let target = RendererMode { mode, level };
    if request.restore.is_none() {
        request.restore = Some(*renderer);
    }
    if *renderer != target {
        *renderer = target;
        levels.request_for(mode, level);
    }
    visible.0 = false;
    if let LevelState::Failed(e) = levels.state_for(mode, level) {
        request.message = Some(format!("comparison failed: level {level}: {e}"));
        request.configs.clear();
        request.next = 0;
        visible.0 = true;
        if let Some(r) = request.restore.take() {
            *renderer = r;
        }
        return;
    }
    let ready =
        refinement.settled() && shown.0 == Some(target) && !levels.busy() && colours.level == level;
    if !ready {
        return;
    }
    request.settle += 1;
    if request.settle > 1 {
        request.timed.0 += 1;
        request.timed.1 += time.delta_secs_f64();
    }
    if request.settle < SETTLE_FRAMES {
        return;
    }
    let frame_ms = 1e3 * request.timed.1 / request.timed.0.max(1) as f64;
    let shots = request.shots.clone();
    let colours = colours.landmark_colours.clone();
    request.waiting = true;
    commands.spawn(Screenshot::primary_window()).observe(
        move |captured: On<ScreenshotCaptured>| {
            let image = captured
                .image
                .clone()
                .try_into_dynamic()
                .ok()
                .map(|i| i.to_rgb8());
            shots.lock().expect("not poisoned").push(Shot {
                level,
                mode,
                image,
                frame_ms,
                colours: colours.clone(),
            });
        },
    );
}

fn finish_grid(
    volume: &crate::volume::Volume,
    camera: CpuCamera,
    settings: RenderSettings,
    shots: Vec<Shot>,
    maps: &[(usize, Arc<crate::pipeline::PreparedLevel>)],
    out: &std::path::Path,
) -> Result<PathBuf, String> {
    let mut cells = Vec::new();
    let mut references: Vec<(usize, image::RgbImage)> = Vec::new();
    let columns = {
        let first = shots.first().map(|s| s.level);
        shots
            .iter()
            .take_while(|s| Some(s.level) == first)
            .count()
            .max(1)
    };
    for shot in shots {
        let image = shot.image.ok_or("a screenshot could not be read")?;
        let reference = match references.iter().find(|(l, _)| *l == shot.level) {
            Some((_, r)) => r.clone(),
            None => {
                let data = &maps
                    .iter()
                    .find(|(l, _)| *l == shot.level)
                    .ok_or("level data missing")?
                    .1;
                let exact = data.maps.exact();
                let settings = RenderSettings {
                    width: image.width(),
                    height: image.height(),
                    ..settings
                };
                let frame = render(
                    volume,
                    &camera,
                    &Mode::Full {
                        backend: &exact,
                        colours: &shot.colours,
                    },
                    &settings,
                )
                .map_err(|e| e.to_string())?;
                references.push((shot.level, frame.image.clone()));
                frame.image
            }
        };
        let p = psnr(&reference, &image).map_err(|e| e.to_string())?;
        let name = match shot.mode {
            RenderMode::Full => "full",
            RenderMode::Position => "position",
            RenderMode::Channel => "channel",
        };
        let single = crate::render::grid::cell_path(out, shot.level, name);
        save_png(&image, &single).map_err(|e| e.to_string())?;
        // On stderr, not the log, so that scripts and tests can read it whatever the filter.
        eprintln!(
            "comparison: level {} {name}: {:.1} ms/frame (GPU), PSNR vs CPU exact {}",
            shot.level,
            shot.frame_ms,
            crate::render::grid::format_db(p)
        );
        cells.push(GridCell {
            image,
            caption: vec![
                format!("level {} ({} landmarks)", shot.level, shot.colours.len()),
                format!("{name} (GPU)"),
                format!("{:.1} ms/frame", shot.frame_ms),
                format!("PSNR vs CPU exact {}", crate::render::grid::format_db(p)),
            ],
        });
    }
    let grid = compose(&cells, columns).map_err(|e| e.to_string())?;
    save_png(&grid, out).map_err(|e| e.to_string())?;
    Ok(out.to_path_buf())
}

fn finish(mut request: ResMut<ComparisonRequest>) {
    let Some(task) = request.finishing.as_mut() else {
        return;
    };
    if !task.is_finished() {
        return;
    }
    let task = request.finishing.take().expect("checked above");
    let outcome = block_on(future::poll_once(task)).expect("finished");
    request.message = Some(match outcome {
        Ok(path) => {
            info!("comparison grid written to {}", path.display());
            eprintln!("comparison grid: {}", path.display());
            format!("wrote {}", path.display())
        }
        Err(e) => {
            error!("comparison failed: {e}");
            format!("comparison failed: {e}")
        }
    });
}
