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

/// Carries edits made on a finer level back up to the level above: each landmark of the level
/// above whose voxel (`above_original_voxel`) has an `edited` landmark of the finer level as
/// its max-influence landmark (`finer_max_influence`, per voxel) takes that landmark's colour;
/// the others keep `above`. Returns the colours and how many changed.
pub fn carry_edits_up(
    above: &[Rgba],
    finer: &[Rgba],
    edited: &[bool],
    finer_max_influence: &[u32],
    above_original_voxel: &[u32],
) -> Result<(Vec<Rgba>, usize), TfError> {
    if above.len() != above_original_voxel.len() || finer.len() != edited.len() {
        return Err(TfError::IndexOutOfRange {
            what: "colours per landmark",
            index: above.len().max(finer.len()),
            len: above_original_voxel.len().min(edited.len()),
        });
    }
    let mut out = above.to_vec();
    let mut changed = 0;
    for (c, &v) in out.iter_mut().zip(above_original_voxel) {
        let l = *finer_max_influence
            .get(v as usize)
            .ok_or(TfError::IndexOutOfRange {
                what: "landmark voxel in the voxel → finer landmark map",
                index: v as usize,
                len: finer_max_influence.len(),
            })? as usize;
        if edited.get(l).copied().unwrap_or(false) {
            *c = finer[l];
            changed += 1;
        }
    }
    Ok((out, changed))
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

    #[test]
    fn edits_carry_up_only_where_the_finer_level_was_edited() {
        let (grey, green) = ([0.5, 0.5, 0.5, 0.2], [0.0, 1.0, 0.0, 0.9]);
        // Finer level: 3 landmarks; 6 voxels map to 0, 0, 1, 1, 2, 2; landmark 1 edited.
        let map = [0, 0, 1, 1, 2, 2];
        let finer = [[0.0; 4], green, [1.0; 4]];
        let edited = [false, true, false];
        // The level above: 3 landmarks at voxels 0, 3, 5.
        let (out, n) = carry_edits_up(&[grey; 3], &finer, &edited, &map, &[0, 3, 5]).unwrap();
        assert_eq!(out, vec![grey, green, grey]);
        assert_eq!(n, 1);
        assert!(carry_edits_up(&[grey; 3], &finer, &edited, &map, &[0, 9, 5]).is_err());
        assert!(carry_edits_up(&[grey; 2], &finer, &edited, &map, &[0, 3, 5]).is_err());
    }
}
