//! The attribute profile of the voxels under one widget.

use crate::app::drill::ShownPoints;
use crate::tf::Widget;
use bevy::prelude::Entity;

/// The attribute profile of one widget's voxels: the widget (entity, shape, level) it was
/// computed for, mean and sd per channel, and the voxel count.
pub type Profile = (Entity, Widget, usize, Vec<(f64, f64)>, usize);

/// The attribute profile (mean, sd per channel) of the voxels whose max-influence landmark
/// lies under `widget` in the plot (`shown`, points of a level of `landmarks`), and their
/// count.
pub fn profile(
    volume: &crate::volume::Volume,
    shown: &ShownPoints<'_>,
    landmarks: usize,
    max_influence: &[u32],
    widget: &Widget,
) -> (Vec<(f64, f64)>, usize) {
    let mut inside = vec![false; landmarks];
    for l in shown.inside(&widget.shape) {
        inside[l as usize] = true;
    }
    let d = volume.channel_count();
    let attrs = volume.attributes_slice();
    let mut sum = vec![0.0f64; d];
    let mut sq = vec![0.0f64; d];
    let mut n = 0usize;
    for (v, &l) in max_influence.iter().enumerate() {
        if inside.get(l as usize).copied().unwrap_or(false) {
            n += 1;
            for (c, &x) in attrs[v * d..(v + 1) * d].iter().enumerate() {
                sum[c] += x as f64;
                sq[c] += (x as f64) * (x as f64);
            }
        }
    }
    let stats = (0..d)
        .map(|c| {
            if n == 0 {
                return (0.0, 0.0);
            }
            let mean = sum[c] / n as f64;
            (mean, (sq[c] / n as f64 - mean * mean).max(0.0).sqrt())
        })
        .collect();
    (stats, n)
}
