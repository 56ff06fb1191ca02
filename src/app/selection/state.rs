//! What is picked and brushed, read by the TF panel and the material.

use crate::app::level::RenderMode;
use crate::tf::Shape;
use bevy::prelude::*;

/// What a pick found.
#[derive(Debug, Clone, PartialEq)]
pub struct Picked {
    /// The level shown when it was picked.
    pub level: usize,
    /// The renderer it was picked in.
    pub mode: RenderMode,
    /// The pixel in the 3D view (row 0 at the top) and the view's size.
    pub view_pixel: [u32; 2],
    /// The view's size in pixels.
    pub view_size: [u32; 2],
    /// The first visible sample's nearest voxel.
    pub voxel: [usize; 3],
    /// Its landmark: the sample's nearest landmark (full-data mode) or the voxel's
    /// max-influence landmark (2D-position mode).
    pub landmark: Option<u32>,
    /// The voxel's attributes (normalised, as the viewer holds them), by channel name.
    pub values: Vec<(String, f32)>,
}

/// The brushed region of the shown embedding and the landmarks in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Brushed {
    /// The level it was brushed on.
    pub level: usize,
    /// The region, in the shown embedding's coordinates.
    pub shape: Shape,
    /// The level's landmarks whose shown point lies in it.
    pub landmarks: Vec<u32>,
    /// Brushed on a drill-down view (whose embedding is not the level's raster's).
    pub drilled: bool,
}

/// The current pick and brush.
#[derive(Resource, Debug, Default)]
pub struct Selection {
    /// The last pick (`None`: nothing picked, or the ray met only transparent samples).
    pub picked: Option<Picked>,
    /// The brush, when one is drawn.
    pub brush: Option<Brushed>,
    /// Why the last pick found nothing.
    pub message: Option<String>,
}

impl Selection {
    /// The brush when it belongs to `level`.
    pub fn brush_on(&self, level: usize) -> Option<&Brushed> {
        self.brush.as_ref().filter(|b| b.level == level)
    }
}
