//! The built-in "labels" TF for data with ground-truth classes (the phantom): one colour and
//! opacity per class, applied to each landmark through the label of its own voxel.
//!
//! It exists per label rather than as widgets, so it yields per-landmark RGBA directly
//! ([`LabelTf::landmark_colours`]); for the 2D-position renderer turn those into a raster with
//! [`super::TfRaster::from_landmark_colours`] (each texel takes its nearest landmark's label
//! colour within a radius). The same per-label colours, applied to every voxel
//! ([`LabelTf::voxel_colours`]), drive the ground-truth render.

use super::{Bounds, Rgba, TfError, TfRaster, TRANSPARENT};
use crate::volume::{LabelTable, Volume};
use std::collections::BTreeMap;

/// Distinct colours for the first classes (the phantom's seven, in label order: background,
/// tissue A, tissue B, shell, vessel, rare cells, tissue A variant); later classes get hues
/// spaced by the golden angle.
pub fn palette(classes: usize) -> Vec<[f32; 3]> {
    const FIXED: [[f32; 3]; 7] = [
        [0.5, 0.5, 0.5],
        [0.90, 0.35, 0.25],
        [0.25, 0.55, 0.90],
        [0.95, 0.85, 0.20],
        [0.80, 0.10, 0.60],
        [0.10, 0.85, 0.30],
        [1.00, 0.60, 0.10],
    ];
    (0..classes)
        .map(|c| {
            FIXED.get(c).copied().unwrap_or_else(|| {
                let h = (c as f32 * 0.618_034).fract() * 6.0;
                let x = 1.0 - (h % 2.0 - 1.0).abs();
                match h as u32 {
                    0 => [1.0, x, 0.0],
                    1 => [x, 1.0, 0.0],
                    2 => [0.0, 1.0, x],
                    3 => [0.0, x, 1.0],
                    4 => [x, 0.0, 1.0],
                    _ => [1.0, 0.0, x],
                }
            })
        })
        .collect()
}

/// One RGBA per class label.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelTf {
    /// Indexed by label; labels past the end (and not in `sparse`) are transparent.
    pub colours: Vec<Rgba>,
    /// Colours of labels of [`DENSE_LABELS`] and above, which a dense table cannot hold (label
    /// values may reach 2³¹).
    pub sparse: BTreeMap<u32, Rgba>,
}

/// Labels below this get a slot in the dense colour table; larger ones are kept sparse.
pub const DENSE_LABELS: u32 = 1 << 16;

impl LabelTf {
    /// Opacity of every non-background phantom class in [`Self::phantom`]: low enough that the
    /// body's interior shows through a few voxels of tissue at the default step.
    pub const PHANTOM_OPACITY: f32 = 0.15;

    /// `classes` classes coloured by [`palette`] with `opacity`, except the `transparent`
    /// labels, which get opacity 0.
    pub fn uniform(classes: usize, opacity: f32, transparent: &[u32]) -> Self {
        let colours = palette(classes)
            .into_iter()
            .enumerate()
            .map(|(c, rgb)| {
                let a = if transparent.contains(&(c as u32)) {
                    0.0
                } else {
                    opacity.clamp(0.0, 1.0)
                };
                [rgb[0], rgb[1], rgb[2], a]
            })
            .collect();
        Self {
            colours,
            sparse: BTreeMap::new(),
        }
    }

    /// The labels TF of a label volume: every label present gets a distinct palette colour at
    /// [`Self::PHANTOM_OPACITY`], and label 0 (background) is transparent. Labels below
    /// [`DENSE_LABELS`] keep the palette slot of their value, so the phantom's labels get
    /// exactly [`Self::phantom`]'s colours; larger labels take the palette colour of their
    /// rank among the labels present. Memory grows with the labels present, never with their
    /// values. [`Self::for_table`] with the default table.
    pub fn for_labels(labels: &[u32]) -> Self {
        Self::for_table(labels, &LabelTable::default())
    }

    /// [`Self::for_labels`] with `table`'s colours for the labels it gives one (an ITK-SNAP
    /// label description's), at the same opacity, and its background label transparent
    /// instead of 0 (none when it has none).
    pub fn for_table(labels: &[u32], table: &LabelTable) -> Self {
        let mut present: Vec<u32> = labels.to_vec();
        present.sort_unstable();
        present.dedup();
        let background: Vec<u32> = table.background().into_iter().collect();
        let dense_max = present.iter().copied().filter(|&l| l < DENSE_LABELS).max();
        let dense_len = dense_max.map_or(0, |m| m as usize + 1);
        let mut tf = Self::uniform(dense_len, Self::PHANTOM_OPACITY, &background);
        let large: Vec<u32> = present.into_iter().filter(|&l| l >= DENSE_LABELS).collect();
        let colours = palette(dense_len + large.len());
        for (i, l) in large.into_iter().enumerate() {
            let rgb = colours[dense_len + i];
            let a = if background.contains(&l) {
                0.0
            } else {
                Self::PHANTOM_OPACITY
            };
            tf.sparse.insert(l, [rgb[0], rgb[1], rgb[2], a]);
        }
        for (&l, info) in table.entries() {
            let Some(rgb) = info.rgb else { continue };
            let slot = match tf.colours.get_mut(l as usize) {
                Some(c) => Some(c),
                None => tf.sparse.get_mut(&l),
            };
            if let Some(c) = slot {
                let [r, g, b] = rgb.map(|v| v as f32 / 255.0);
                *c = [r, g, b, c[3]];
            }
        }
        tf
    }

    /// The labels TF of `volume`'s labels and label table, or `None` when it has no labels.
    pub fn of_volume(volume: &Volume) -> Option<Self> {
        volume
            .labels()
            .map(|labels| Self::for_table(labels, volume.label_table()))
    }

    /// The phantom's labels TF: every class in its palette colour at
    /// [`Self::PHANTOM_OPACITY`], the background transparent.
    pub fn phantom() -> Self {
        use crate::volume::phantom::{BACKGROUND, CLASS_NAMES};
        Self::uniform(CLASS_NAMES.len(), Self::PHANTOM_OPACITY, &[BACKGROUND])
    }

    /// The RGBA of `label`.
    pub fn colour(&self, label: u32) -> Rgba {
        match self.colours.get(label as usize) {
            Some(&c) => c,
            None => self.sparse.get(&label).copied().unwrap_or(TRANSPARENT),
        }
    }

    /// The RGBA of every landmark: the colour of the label of its own voxel.
    pub fn landmark_colours(
        &self,
        voxel_labels: &[u32],
        original_voxel: &[u32],
    ) -> Result<Vec<Rgba>, TfError> {
        original_voxel
            .iter()
            .map(|&v| {
                voxel_labels.get(v as usize).map(|&l| self.colour(l)).ok_or(
                    TfError::IndexOutOfRange {
                        what: "landmark voxel",
                        index: v as usize,
                        len: voxel_labels.len(),
                    },
                )
            })
            .collect()
    }

    /// The 2D-position raster of landmark colours `colours` at `embedding` (`side`² texels):
    /// each texel takes its nearest landmark's colour within about two mean landmark
    /// spacings, so the raster shows where the level has landmarks. The CLI and the viewer
    /// both use it, so their position-mode images agree.
    pub fn raster(
        embedding: &[[f32; 2]],
        colours: &[Rgba],
        side: usize,
    ) -> Result<TfRaster, TfError> {
        let bounds = Bounds::of_points(embedding)?;
        let radius = (2.0 * (side * side) as f32 / embedding.len().max(1) as f32)
            .sqrt()
            .max(1.0);
        TfRaster::from_landmark_colours(embedding, colours, bounds, side, side, radius)
    }

    /// The RGBA of every voxel, by its label (the ground-truth render's colours).
    pub fn voxel_colours(&self, voxel_labels: &[u32]) -> Vec<Rgba> {
        voxel_labels.iter().map(|&l| self.colour(l)).collect()
    }
}
