//! The egui overlay, one small system per panel:
//!
//! - [`view_panel`]: renderer, level, NN search and step pickers, frame statistics;
//! - [`tf_panel`]: the shown level's landmark embedding as a scatter plot on which TF widgets
//!   are drawn, selected, moved, resized and deleted; colour and opacity pickers, undo/redo,
//!   TF presets, drill-down, and the attribute profile of the voxels under the selected widget;
//! - [`compare_panel`]: the comparison grid's levels, modes and file (in the view panel).
//!
//! The view panel sits on the left of the window and the TF panel on the right; the volume's
//! camera draws only between them ([`view_rect`]).
//!
//! Panels read the viewer's state and send [`super::intent`] messages; none of them changes
//! the state a message stands for.

pub mod compare_panel;
pub mod plot;
pub mod profile;
pub mod shapes;
pub mod tf_panel;
pub mod view_panel;

use super::intent::{OverlayVisible, ViewerSet};
use bevy::camera::{visibility::RenderLayers, CameraOutputMode, Viewport};
use bevy::prelude::*;
use bevy::render::render_resource::BlendState;
use bevy::window::PrimaryWindow;
use bevy_egui::{egui, EguiPrimaryContextPass};

/// Drawing tool on the scatter plot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Tool {
    /// Click selects the top widget; dragging moves it; its corner handle resizes it.
    #[default]
    Select,
    /// Drag a rectangle.
    Rectangle,
    /// Drag an ellipse's bounding box.
    Ellipse,
    /// Drag a free-hand polygon.
    Lasso,
}

/// What colours the scatter plot's points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PointColour {
    /// The current TF.
    #[default]
    Tf,
    /// One attribute of the landmark.
    Attribute(usize),
    /// The landmark's weight (log scale).
    Weight,
}

/// The overlay's own editing state (what is being drawn, zoom, the last message), shared by
/// its panels.
#[derive(Resource, Debug, Clone)]
pub struct OverlayState {
    tool: Tool,
    colour: [f32; 3],
    opacity: f32,
    point_size: f32,
    point_colour: PointColour,
    zoom: f32,
    pan: egui::Vec2,
    selected: Option<Entity>,
    drag_start: Option<[f32; 2]>,
    lasso: Vec<[f32; 2]>,
    moving: Option<([f32; 2], crate::tf::Widget, bool)>,
    preset_path: String,
    segment_path: String,
    session_path: String,
    message: String,
    compare_levels: String,
    compare_full: bool,
    compare_position: bool,
    compare_out: String,
    frame_ms: f64,
    profile: Option<profile::Profile>,
    /// Whether a drawn shape brushes instead of adding a widget.
    brushing: bool,
    /// Right edge of the view panel (logical points; 0 when hidden).
    view_left: f32,
    /// Left edge of the TF panel (logical points; `None` when hidden).
    tf_right: Option<f32>,
}

impl Default for OverlayState {
    fn default() -> Self {
        Self {
            tool: Tool::Rectangle,
            colour: [0.9, 0.3, 0.2],
            opacity: 0.6,
            point_size: 2.0,
            point_colour: PointColour::Tf,
            zoom: 1.0,
            pan: egui::Vec2::ZERO,
            selected: None,
            drag_start: None,
            lasso: Vec::new(),
            moving: None,
            preset_path: "tf.json".into(),
            segment_path: "segmentation.nii.gz".into(),
            session_path: "session.json".into(),
            message: String::new(),
            compare_levels: "1,2,3".into(),
            compare_full: true,
            compare_position: true,
            compare_out: "comparison.png".into(),
            frame_ms: 0.0,
            profile: None,
            brushing: false,
            view_left: 0.0,
            tf_right: None,
        }
    }
}

/// Draws the overlay.
pub struct OverlayPlugin;

impl Plugin for OverlayPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<OverlayState>()
            .insert_resource(OverlayVisible(true))
            .add_systems(
                EguiPrimaryContextPass,
                (
                    view_panel::view_panel,
                    tf_panel::tf_panel,
                    fit_view_beside_panels,
                )
                    .chain(),
            )
            .add_systems(Startup, spawn_overlay_camera)
            .add_systems(Update, keep_camera_off_the_overlay.in_set(ViewerSet::Input));
    }
}

/// The overlay draws through a camera of its own over the whole window, so that the volume's
/// camera can take only the space between the panels.
fn spawn_overlay_camera(
    mut commands: Commands,
    mut settings: ResMut<bevy_egui::EguiGlobalSettings>,
) {
    settings.auto_create_primary_context = false;
    commands.spawn((
        bevy_egui::PrimaryEguiContext,
        Camera2d,
        RenderLayers::none(),
        Camera {
            order: 1,
            output_mode: CameraOutputMode::Write {
                blend_state: Some(BlendState::ALPHA_BLENDING),
                clear_color: ClearColorConfig::None,
            },
            clear_color: ClearColorConfig::Custom(Color::NONE),
            ..default()
        },
    ));
}

/// The volume's viewport: the window between the view panel and the TF panel (the whole
/// window without the overlay), in physical pixels. `None` means the whole window.
pub fn view_rect(state: &OverlayState, window: &Window) -> Option<(UVec2, UVec2)> {
    let scale = window.scale_factor();
    let (w, h) = (window.physical_width(), window.physical_height());
    let left = ((state.view_left * scale).round().max(0.0) as u32).min(w);
    let right = state
        .tf_right
        .map_or(w, |r| ((r * scale).round().max(0.0) as u32).min(w));
    if left == 0 && right == w {
        return None;
    }
    // A sliver too narrow to see anything: keep the whole window rather than no picture.
    (right >= left + 32 && h > 0).then(|| (UVec2::new(left, 0), UVec2::new(right - left, h)))
}

/// Keeps the volume's camera in the space the panels leave (and resizing keeps it there).
fn fit_view_beside_panels(
    state: Res<OverlayState>,
    window: Single<&Window, With<PrimaryWindow>>,
    mut cameras: Query<&mut Camera, With<Camera3d>>,
) {
    let viewport = view_rect(&state, &window).map(|(pos, size)| Viewport {
        physical_position: pos,
        physical_size: size,
        ..default()
    });
    for mut camera in &mut cameras {
        let same = match (&camera.viewport, &viewport) {
            (None, None) => true,
            (Some(a), Some(b)) => {
                a.physical_position == b.physical_position && a.physical_size == b.physical_size
            }
            _ => false,
        };
        if !same {
            match &viewport {
                Some(v) => info!(
                    "3D view: x {}..{}, y {}..{} of the {}×{} window",
                    v.physical_position.x,
                    v.physical_position.x + v.physical_size.x,
                    v.physical_position.y,
                    v.physical_position.y + v.physical_size.y,
                    window.physical_width(),
                    window.physical_height()
                ),
                None => info!("3D view: the whole window"),
            }
            camera.viewport = viewport.clone();
        }
    }
}

/// A root `Ui` over the window, for a side panel.
fn root_ui(ctx: &egui::Context, id: &str) -> egui::Ui {
    egui::Ui::new(
        ctx.clone(),
        egui::Id::new(id),
        egui::UiBuilder::new()
            .layer_id(egui::LayerId::background())
            .max_rect(ctx.content_rect()),
    )
}

/// The orbit camera ignores the pointer while egui uses it.
fn keep_camera_off_the_overlay(
    wants: Option<Res<bevy_egui::input::EguiWantsInput>>,
    mut cameras: Query<&mut bevy_panorbit_camera::PanOrbitCamera>,
) {
    let busy = wants.is_some_and(|w| w.wants_any_pointer_input());
    for mut c in &mut cameras {
        if c.enabled == busy {
            c.enabled = !busy;
        }
    }
}
