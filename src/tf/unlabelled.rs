//! The default transfer function of data without labels: every landmark coloured by where it
//! lies in the level's embedding, so structure shows at once, and background landmarks
//! transparent.
//!
//! Colour: hue from the angle around the embedding's bounding-box centre, saturation from the
//! distance to it (a smooth 2D colour map, so neighbouring landmarks get similar colours and
//! separate clusters different ones), full value, at [`EMBEDDING_OPACITY`].
//!
//! Background rule: a landmark whose own voxel sits at every channel's minimum over the volume
//! (all attributes at their lowest value, as the zero padding around a scan is) is
//! transparent. On data with no such voxels nothing is hidden.

use super::{Bounds, Rgba, TfError};

/// Opacity of every non-background landmark: low, so that a ray sees through a few voxels.
pub const EMBEDDING_OPACITY: f32 = 0.15;

/// Which voxels are background: every attribute at its channel's minimum. `attributes` is
/// N × `channels`, voxel-major.
pub fn background_voxels(attributes: &[f32], channels: usize) -> Vec<bool> {
    if channels == 0 {
        return Vec::new();
    }
    crate::volume::mask::at_channel_minimum(attributes, channels)
}

/// The colour of every landmark at `embedding`: the 2D colour map over the embedding's box,
/// transparent where `background[original_voxel[l]]`.
pub fn embedding_colours(
    embedding: &[[f32; 2]],
    original_voxel: &[u32],
    background: &[bool],
) -> Result<Vec<Rgba>, TfError> {
    let bounds = Bounds::of_points(embedding)?;
    let centre = [
        (bounds.min[0] + bounds.max[0]) / 2.0,
        (bounds.min[1] + bounds.max[1]) / 2.0,
    ];
    let [w, h] = bounds.size();
    let half = [
        (w / 2.0).max(f32::MIN_POSITIVE),
        (h / 2.0).max(f32::MIN_POSITIVE),
    ];
    Ok(embedding
        .iter()
        .zip(original_voxel)
        .map(|(p, &v)| {
            if background.get(v as usize).copied().unwrap_or(false) {
                return [0.0; 4];
            }
            let (dx, dy) = ((p[0] - centre[0]) / half[0], (p[1] - centre[1]) / half[1]);
            let hue = (dy.atan2(dx) / std::f32::consts::TAU).rem_euclid(1.0);
            let saturation = 0.35 + 0.65 * (dx * dx + dy * dy).sqrt().min(1.0);
            let [r, g, b] = hsv(hue, saturation, 1.0);
            [r, g, b, EMBEDDING_OPACITY]
        })
        .collect())
}

/// HSV (each in 0..1) to RGB.
fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h6 = h * 6.0;
    let i = h6.floor() as i32 % 6;
    let f = h6 - h6.floor();
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    match i {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn background_is_every_channel_at_its_minimum_and_nothing_else() {
        // Voxel 0 is the zero padding; voxel 2 has one channel at the minimum only.
        let attrs = [0.0, 0.0, 0.5, 0.7, 0.0, 0.9, 1.0, 1.0];
        assert_eq!(
            background_voxels(&attrs, 2),
            vec![true, false, false, false]
        );
        // Constant data: every voxel sits at the minimum.
        assert!(background_voxels(&[3.0; 6], 3).iter().all(|&b| b));
    }

    #[test]
    fn landmarks_get_smooth_distinct_colours_and_background_is_clear() {
        let embedding = [[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.98, 0.02]];
        let c = embedding_colours(&embedding, &[0, 1, 2, 3], &[true, false, false, false]).unwrap();
        assert_eq!(c[0], [0.0; 4], "background landmark");
        assert!(c[1..].iter().all(|c| c[3] == EMBEDDING_OPACITY));
        // Opposite sides differ; near neighbours nearly agree.
        let d = |a: Rgba, b: Rgba| (0..3).map(|i| (a[i] - b[i]).abs()).sum::<f32>();
        assert!(d(c[1], c[2]) > 0.5, "{:?} {:?}", c[1], c[2]);
        assert!(d(c[1], c[3]) < 0.1, "{:?} {:?}", c[1], c[3]);
        assert!(embedding_colours(&[], &[], &[]).is_err());
    }
}
