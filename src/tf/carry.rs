//! Carrying a TF from one level (or from a flat t-SNE of all voxels) to another through
//! original voxel indices (thesis section 5.1): a landmark of the target level takes the colour
//! that its own voxel gets under the source TF, and a voxel's colour under the source is the
//! colour of the source point it maps to.

use super::{Rgba, TfError, TransferFunction};

/// How voxels map to the points of the source embedding.
#[derive(Debug, Clone, Copy)]
pub enum SourceMap<'a> {
    /// The source embeds every voxel (the flat t-SNE baseline): point v is voxel v.
    Voxels,
    /// The source is a landmark level: voxel v maps to landmark `map[v]` (its nearest or its
    /// max-influence landmark, whichever map the caller uses for that level).
    Landmarks(&'a [u32]),
}

/// The target level's per-landmark RGBA from the source's per-point RGBA.
pub fn carry_colours(
    source_colours: &[Rgba],
    source: SourceMap<'_>,
    target_original_voxel: &[u32],
) -> Result<Vec<Rgba>, TfError> {
    target_original_voxel
        .iter()
        .map(|&v| {
            let point = match source {
                SourceMap::Voxels => v as usize,
                SourceMap::Landmarks(map) => {
                    *map.get(v as usize).ok_or(TfError::IndexOutOfRange {
                        what: "target landmark voxel in the voxel → source map",
                        index: v as usize,
                        len: map.len(),
                    })? as usize
                }
            };
            source_colours
                .get(point)
                .copied()
                .ok_or(TfError::IndexOutOfRange {
                    what: "source point",
                    index: point,
                    len: source_colours.len(),
                })
        })
        .collect()
}

/// [`carry_colours`] of `tf` evaluated on the source embedding.
pub fn carry_tf(
    tf: &TransferFunction,
    source_embedding: &[[f32; 2]],
    source: SourceMap<'_>,
    target_original_voxel: &[u32],
) -> Result<Vec<Rgba>, TfError> {
    carry_colours(
        &tf.landmark_colours(source_embedding),
        source,
        target_original_voxel,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn carries_through_voxel_indices() {
        let red = [1.0, 0.0, 0.0, 1.0];
        let blue = [0.0, 0.0, 1.0, 0.5];
        // Source level: 2 landmarks; voxels 0..4 map to 0, 0, 1, 1.
        let map = [0, 0, 1, 1];
        let out = carry_colours(&[red, blue], SourceMap::Landmarks(&map), &[3, 1]).unwrap();
        assert_eq!(out, vec![blue, red]);
        // Flat source: one colour per voxel.
        let out = carry_colours(&[red, red, blue, red], SourceMap::Voxels, &[2]).unwrap();
        assert_eq!(out, vec![blue]);
        assert!(carry_colours(&[red], SourceMap::Landmarks(&map), &[9]).is_err());
        assert!(carry_colours(&[red], SourceMap::Voxels, &[3]).is_err());
    }
}
