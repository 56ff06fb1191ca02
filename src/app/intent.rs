//! What a person asks of the viewer, as Bevy messages, and the order in which the viewer's
//! systems run.
//!
//! The overlay, the keys and the script runner all send these messages and never change the
//! state they stand for themselves; one system per concern reads each. A scripted session is
//! therefore exactly a person's.

use crate::tf::{Rgba, Shape, Widget};
use bevy::prelude::*;
use std::path::PathBuf;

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

/// Show another landmark level (1 = finest); its maps are built in the background if needed.
#[derive(Message, Debug, Clone, Copy, PartialEq, Eq)]
pub struct SetLevel(pub usize);

/// Switch the renderer.
#[derive(Message, Debug, Clone, Copy, PartialEq, Eq)]
pub struct SetMode(pub RenderMode);

/// An edit of the transfer function's widgets on the shown level.
#[derive(Message, Debug, Clone, PartialEq)]
pub enum EditTf {
    /// Add a widget on top. `rehome` makes the shown level the TF's home first (painting on a
    /// level other than the home one starts a new TF there over the carried colours).
    Add {
        /// The new widget.
        widget: Widget,
        /// Move the TF's home to the shown level first.
        rehome: bool,
    },
    /// Replace every widget by a loaded preset's, on the shown level as its new home.
    Load(Vec<Widget>),
    /// Remove every widget.
    Clear,
    /// Restore the widgets before the last change.
    Undo,
    /// Redo the last undone change.
    Redo,
    /// Remember the widgets as they are, before a change made of many small edits (a drag).
    Checkpoint,
    /// Remove one widget.
    Delete(Entity),
    /// Give one widget a new shape (moved or resized).
    Reshape(Entity, Shape),
    /// Give one widget a new colour and opacity.
    Restyle(Entity, [f32; 3], f32),
}

/// Drill down from `selected` landmarks of `level`, whose colours are now `colours`.
#[derive(Message, Debug, Clone, PartialEq)]
pub struct StartDrill {
    /// The level drilled from.
    pub level: usize,
    /// Its landmarks under the selection.
    pub selected: Vec<u32>,
    /// Every landmark's colour on that level as shown (carried down to the new view).
    pub colours: Vec<Rgba>,
}

/// Go back up one drill-down view.
#[derive(Message, Debug, Clone, Copy, PartialEq, Eq)]
pub struct DrillBack;

/// Record a comparison grid of `levels` × `modes` into `out`.
#[derive(Message, Debug, Clone, PartialEq)]
pub struct RecordComparison {
    /// Landmark levels.
    pub levels: Vec<usize>,
    /// Renderer modes.
    pub modes: Vec<RenderMode>,
    /// The grid PNG.
    pub out: PathBuf,
}

/// Pick what the 3D view shows at this window pixel (physical pixels, row 0 at the top).
#[derive(Message, Debug, Clone, Copy, PartialEq)]
pub struct PickAt(pub Vec2);

/// Brush this region of the shown embedding (`None`: clear the brush).
#[derive(Message, Debug, Clone, PartialEq)]
pub struct Brush(pub Option<Shape>);

/// Save the session to this file.
#[derive(Message, Debug, Clone, PartialEq)]
pub struct SaveSession(pub PathBuf);

/// Whether the overlay is drawn (hidden while comparison screenshots are taken).
#[derive(Resource, Debug, Clone, Copy)]
pub struct OverlayVisible(pub bool);

/// The stages of a frame, in order: intents are sent (keys, overlay, script), then levels
/// are switched and built, then the transfer function's colours are recomputed, then what
/// changed is uploaded to the GPU.
#[derive(SystemSet, Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ViewerSet {
    /// Keys and scripts send intents.
    Input,
    /// Renderer mode, level and drill-down state follow the intents; level builds finish.
    Levels,
    /// Widget edits are applied and the TF's colours recomputed.
    Tf,
    /// The material's buffers follow the state; comparisons are recorded.
    Upload,
}

/// Registers the messages and orders the sets.
pub struct IntentPlugin;

impl Plugin for IntentPlugin {
    fn build(&self, app: &mut App) {
        app.add_message::<SetLevel>()
            .add_message::<SetMode>()
            .add_message::<EditTf>()
            .add_message::<StartDrill>()
            .add_message::<DrillBack>()
            .add_message::<RecordComparison>()
            .add_message::<PickAt>()
            .add_message::<Brush>()
            .add_message::<SaveSession>()
            .configure_sets(
                Update,
                (
                    ViewerSet::Input,
                    ViewerSet::Levels,
                    ViewerSet::Tf,
                    ViewerSet::Upload,
                )
                    .chain(),
            );
    }
}
