//! The egui overlay, one small system per panel:
//!
//! - [`view_panel`]: renderer, level, NN search and step pickers, frame statistics;
//! - [`tf_panel`]: the shown level's landmark embedding as a scatter plot on which TF widgets
//!   are drawn, selected, moved, resized and deleted; colour and opacity pickers, undo/redo,
//!   TF presets, drill-down, and the attribute profile of the voxels under the selected widget;
//! - [`compare_panel`]: the comparison grid's levels, modes and file.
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
use bevy::prelude::*;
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
    message: String,
    compare_levels: String,
    compare_full: bool,
    compare_position: bool,
    compare_out: String,
    frame_ms: f64,
    profile: Option<profile::Profile>,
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
            message: String::new(),
            compare_levels: "1,2,3".into(),
            compare_full: true,
            compare_position: true,
            compare_out: "comparison.png".into(),
            frame_ms: 0.0,
            profile: None,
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
                    compare_panel::compare_panel,
                )
                    .chain(),
            )
            .add_systems(Update, keep_camera_off_the_overlay.in_set(ViewerSet::Input));
    }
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

/// The height a panel may take in the window, leaving a margin.
fn panel_height(ctx: &egui::Context) -> f32 {
    (ctx.content_rect().height() - 24.0).max(200.0)
}
