//! Linked selection between the volume and the embedding, as ManiVault links its views:
//!
//! - a **pick** in the 3D view (a click, or the script step `pick PX,PY`) takes the first
//!   visible sample along the pixel's ray, by the CPU renderer's own rule
//!   ([`crate::render::cpu::pick`]) with exact nearest-landmark search; the TF panel rings its
//!   landmark in the embedding and lists its voxel's attributes by channel name;
//! - a **brush** on the embedding (the TF panel's brush tool, or the script step `brush …`)
//!   highlights its landmarks' voxels in the volume ([`crate::tf::highlight`]): in full-data
//!   mode the brushed landmarks, in 2D-position mode the brushed region of the raster.
//!
//! Neither edits the transfer function: the highlight is applied to the colours on their way to
//! the GPU.

use crate::app::camera::{cpu_camera_of, cpu_orbit_camera, CameraSetup};
use crate::app::intent::{Brush, PickAt, ViewerSet};
use crate::app::level::{Levels, RenderMode, RendererMode};
use crate::app::material::MarchSettings;
use crate::app::tf::TfColours;
use crate::app::volume::LoadedVolume;
use crate::pipeline::PreparedLevel;
use crate::render::cpu::{pick, Mode, RenderSettings};
use crate::tf::RasterFilter;
use bevy::camera::Projection;
use bevy::prelude::*;
use bevy::window::PrimaryWindow;

pub mod state;

pub use state::{Brushed, Picked, Selection};

/// Owns [`Selection`]: clicks and [`PickAt`] pick, [`Brush`] brushes.
pub struct SelectionPlugin;

impl Plugin for SelectionPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<Selection>()
            .add_systems(Update, click_to_pick.in_set(ViewerSet::Input))
            .add_systems(
                Update,
                (apply_brush, apply_picks).chain().in_set(ViewerSet::Tf),
            );
    }
}

/// A left click on the 3D view that did not drag the camera picks (in physical pixels).
fn click_to_pick(
    buttons: Res<ButtonInput<MouseButton>>,
    window: Single<&Window, With<PrimaryWindow>>,
    wants: Option<Res<bevy_egui::input::EguiWantsInput>>,
    mut pressed_at: Local<Option<Vec2>>,
    mut picks: MessageWriter<PickAt>,
) {
    let Some(at) = window.cursor_position().map(|p| p * window.scale_factor()) else {
        return;
    };
    if wants.is_some_and(|w| w.wants_any_pointer_input()) {
        *pressed_at = None;
        return;
    }
    if buttons.just_pressed(MouseButton::Left) {
        *pressed_at = Some(at);
    }
    if buttons.just_released(MouseButton::Left)
        && pressed_at.take().is_some_and(|p| p.distance(at) < 4.0)
    {
        picks.write(PickAt(at));
    }
}

/// Follows [`Brush`]: the landmarks of the shown view inside the region.
fn apply_brush(
    mut requests: MessageReader<Brush>,
    mut selection: ResMut<Selection>,
    renderer: Res<RendererMode>,
    levels: Res<Levels>,
    drill: Res<crate::app::drill::DrillState>,
) {
    for Brush(shape) in requests.read() {
        let level = renderer.level;
        let brushed = match (shape, levels.get(level)) {
            (Some(shape), Some(data)) => {
                let shown = crate::app::drill::shown_points(&drill, level, &data.embedding);
                let landmarks = shown.inside(shape);
                let drilled = drill.top().is_some_and(|v| v.level == level);
                info!(
                    "brush: {} landmarks of level {level} in {}",
                    landmarks.len(),
                    serde_json::to_string(&crate::tf::Widget::new(shape.clone(), [1.0; 3], 1.0))
                        .unwrap_or_default()
                );
                Some(Brushed {
                    level,
                    shape: shape.clone(),
                    landmarks,
                    drilled,
                })
            }
            _ => None,
        };
        if selection.brush != brushed {
            selection.brush = brushed;
        }
    }
}

/// What a pick reads.
#[derive(bevy::ecs::system::SystemParam)]
struct PickScene<'w, 's> {
    renderer: Res<'w, RendererMode>,
    levels: Res<'w, Levels>,
    colours: Res<'w, TfColours>,
    march: Res<'w, MarchSettings>,
    volume: Res<'w, LoadedVolume>,
    setup: Res<'w, CameraSetup>,
    window: Single<'w, 's, &'static Window, With<PrimaryWindow>>,
    cameras: Query<
        'w,
        's,
        (
            &'static Camera,
            &'static GlobalTransform,
            &'static Projection,
        ),
        With<Camera3d>,
    >,
}

/// Follows [`PickAt`].
fn apply_picks(
    mut requests: MessageReader<PickAt>,
    mut selection: ResMut<Selection>,
    scene: PickScene,
) {
    for PickAt(at) in requests.read() {
        match pick_at(&scene, *at) {
            Ok(Some(p)) => {
                info!(
                    "pick: window pixel ({:.0}, {:.0}) → view pixel ({}, {}) of a {}×{} view, \
                     level {}, {:?} mode: voxel {:?}, landmark {}",
                    at.x,
                    at.y,
                    p.view_pixel[0],
                    p.view_pixel[1],
                    p.view_size[0],
                    p.view_size[1],
                    p.level,
                    p.mode,
                    p.voxel,
                    p.landmark.map_or("none".into(), |l| l.to_string())
                );
                selection.message = None;
                selection.picked = Some(p);
            }
            Ok(None) => {
                info!("pick: nothing visible at ({:.0}, {:.0})", at.x, at.y);
                selection.picked = None;
                selection.message = Some("nothing visible under the pointer".into());
            }
            Err(e) => {
                warn!("pick: {e}");
                selection.picked = None;
                selection.message = Some(e);
            }
        }
    }
}

/// The pick at physical window pixel `at`.
fn pick_at(scene: &PickScene, at: Vec2) -> Result<Option<Picked>, String> {
    let (mode, level) = (scene.renderer.mode, scene.renderer.level);
    if mode == RenderMode::Channel {
        return Err("picking needs full-data or 2D-position mode".into());
    }
    let data = scene
        .levels
        .get(level)
        .ok_or_else(|| format!("level {level} is not built yet"))?;
    let (camera, transform, projection) = scene.cameras.single().map_err(|_| "no 3D camera")?;
    let (origin, size) = match &camera.viewport {
        Some(v) => (v.physical_position, v.physical_size),
        None => (
            UVec2::ZERO,
            UVec2::new(
                scene.window.physical_width(),
                scene.window.physical_height(),
            ),
        ),
    };
    let local = at - origin.as_vec2();
    if local.x < 0.0 || local.y < 0.0 || local.x >= size.x as f32 || local.y >= size.y as f32 {
        return Err("the pointer is outside the 3D view".into());
    }
    let pixel = [local.x as u32, local.y as u32];
    let settings = RenderSettings {
        width: size.x,
        height: size.y,
        step: scene.march.step,
        early_termination: scene.march.early_termination,
        background: scene.march.background,
        record_samples: false,
        clip: scene.march.clip,
    };
    let volume = &scene.volume.0;
    let here = scene.colours.level == level;
    let exact = data.maps.exact();
    let cpu_mode = match mode {
        RenderMode::Full => Mode::Full {
            backend: &exact,
            colours: if here {
                &scene.colours.landmark_colours
            } else {
                &data.landmark_colours
            },
        },
        _ => Mode::Position {
            positions: &data.voxel_positions,
            raster: match &scene.colours.raster {
                Some(r) if here => r,
                _ => &data.raster,
            },
            filter: RasterFilter::Nearest,
            skip: None,
        },
    };
    // A fixed camera is the CPU renderer's own orbit camera: use it as `render` does.
    let camera = match scene.setup.orbit {
        Some(orbit) => cpu_orbit_camera(&scene.volume, orbit, scene.setup.fov_degrees),
        None => cpu_camera_of(transform, projection),
    };
    let found =
        pick(volume, &camera, &cpu_mode, &settings, pixel).map_err(|e| format!("pick: {e}"))?;
    Ok(found.map(|p| picked(volume, &data, level, mode, p, [size.x, size.y])))
}

fn picked(
    volume: &crate::volume::Volume,
    data: &PreparedLevel,
    level: usize,
    mode: RenderMode,
    p: crate::render::cpu::Pick,
    view_size: [u32; 2],
) -> Picked {
    let d = volume.dims();
    let grid = p.voxel[0] + d[0] * (p.voxel[1] + d[1] * p.voxel[2]);
    let row = match volume.row_table() {
        Some(t) => t
            .get(grid)
            .copied()
            .filter(|&r| (r as usize) < volume.voxel_count()),
        None => Some(grid as u32),
    };
    let landmark = match mode {
        RenderMode::Full => p.landmark,
        _ => row.and_then(|r| data.maps.max_influence.get(r as usize).copied()),
    };
    let values = row
        .map(|r| {
            volume
                .channel_names()
                .iter()
                .cloned()
                .zip(volume.voxel(r as usize).iter().copied())
                .collect()
        })
        .unwrap_or_default();
    Picked {
        level,
        mode,
        view_pixel: p.pixel,
        view_size,
        voxel: p.voxel,
        landmark,
        values,
    }
}
