//! Segmentation by a transfer function: every voxel takes the widget whose colour the renderer
//! gives it, so what a person painted on the embedding can leave the tool as a label volume
//! (ITK-SNAP, napari, 3D Slicer) with per-widget statistics.

use super::{TfError, TransferFunction};

/// The segment of voxels that no widget covers.
pub const NO_WIDGET: u32 = 0;

/// Per landmark, 1 + the index (bottom first) of the top widget covering its embedding
/// position, or [`NO_WIDGET`]: the widget whose colour the landmark takes.
pub fn landmark_widgets(tf: &TransferFunction, embedding: &[[f32; 2]]) -> Vec<u32> {
    embedding
        .iter()
        .map(|&p| {
            tf.widgets
                .iter()
                .rposition(|w| w.shape.contains(p))
                .map_or(NO_WIDGET, |i| i as u32 + 1)
        })
        .collect()
}

/// Per voxel, the widget of its landmark (`voxel_landmark`: the renderer's rule, the nearest
/// landmark in full-data mode or the max-influence one in position mode).
pub fn voxel_widgets(voxel_landmark: &[u32], landmark_widget: &[u32]) -> Result<Vec<u32>, TfError> {
    voxel_landmark
        .iter()
        .map(|&l| {
            landmark_widget
                .get(l as usize)
                .copied()
                .ok_or(TfError::IndexOutOfRange {
                    what: "a voxel's landmark",
                    index: l as usize,
                    len: landmark_widget.len(),
                })
        })
        .collect()
}

/// What one segment holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SegmentStatistics {
    /// 1-based widget index, or [`NO_WIDGET`].
    pub widget: u32,
    /// Voxels in the segment.
    pub voxels: usize,
    /// `voxels` times one voxel's volume, in the spacing's unit cubed.
    pub volume: f64,
    /// Per channel, the mean over the segment's voxels (NaN for an empty segment).
    pub mean: Vec<f64>,
    /// Per channel, the population standard deviation (NaN for an empty segment).
    pub std: Vec<f64>,
}

/// Statistics of segments `0..=widgets` of `segments` (one per row of `attributes`, an N×D
/// block), each voxel of volume `voxel_volume`. Means and deviations are two-pass sums in
/// f64, so that a segment of large, nearly equal values keeps its deviation.
pub fn segment_statistics(
    segments: &[u32],
    widgets: usize,
    attributes: &[f32],
    channels: usize,
    voxel_volume: f64,
) -> Vec<SegmentStatistics> {
    let k = widgets + 1;
    let mut count = vec![0usize; k];
    let mut sum = vec![0f64; k * channels];
    let rows = attributes.chunks_exact(channels);
    for (&s, row) in segments.iter().zip(rows.clone()) {
        let s = s as usize;
        if s >= k {
            continue;
        }
        count[s] += 1;
        for (acc, &v) in sum[s * channels..(s + 1) * channels].iter_mut().zip(row) {
            *acc += v as f64;
        }
    }
    let mean: Vec<f64> = sum
        .iter()
        .enumerate()
        .map(|(i, &t)| t / count[i / channels] as f64)
        .collect();
    let mut squares = vec![0f64; k * channels];
    for (&s, row) in segments.iter().zip(rows) {
        let s = s as usize;
        if s >= k {
            continue;
        }
        let at = s * channels..(s + 1) * channels;
        for ((acc, &m), &v) in squares[at.clone()].iter_mut().zip(&mean[at]).zip(row) {
            let d = v as f64 - m;
            *acc += d * d;
        }
    }
    (0..k)
        .map(|s| {
            let at = s * channels..(s + 1) * channels;
            SegmentStatistics {
                widget: s as u32,
                voxels: count[s],
                volume: count[s] as f64 * voxel_volume,
                mean: mean[at.clone()].to_vec(),
                std: squares[at]
                    .iter()
                    .map(|&q| (q / count[s] as f64).sqrt())
                    .collect(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tf::{Shape, Widget};

    fn two_widgets() -> TransferFunction {
        TransferFunction::new(vec![
            Widget::new(
                Shape::Rectangle {
                    min: [0.0, 0.0],
                    max: [2.0, 2.0],
                },
                [1.0, 0.0, 0.0],
                0.5,
            ),
            Widget::new(
                Shape::Rectangle {
                    min: [1.0, 1.0],
                    max: [3.0, 3.0],
                },
                [0.0, 1.0, 0.0],
                0.0,
            ),
        ])
    }

    #[test]
    fn the_top_widget_wins_and_uncovered_landmarks_have_none() {
        let tf = two_widgets();
        let embedding = [
            [0.5, 0.5],
            [1.5, 1.5],
            [2.5, 2.5],
            [5.0, 5.0],
            [f32::NAN, 0.0],
        ];
        // The transparent widget still claims its landmarks: they take its colour.
        assert_eq!(landmark_widgets(&tf, &embedding), vec![1, 2, 2, 0, 0]);
        assert_eq!(
            landmark_widgets(&TransferFunction::default(), &embedding),
            vec![0; 5]
        );
    }

    #[test]
    fn voxels_take_their_landmarks_widget() {
        let widgets = [1, 0, 2];
        assert_eq!(
            voxel_widgets(&[2, 2, 0, 1], &widgets).unwrap(),
            vec![2, 2, 1, 0]
        );
        assert!(matches!(
            voxel_widgets(&[3], &widgets),
            Err(TfError::IndexOutOfRange { index: 3, .. })
        ));
    }

    #[test]
    fn statistics_match_a_direct_count() {
        // Two channels; segment 1 holds rows 0 and 2, segment 2 none, segment 0 row 1.
        let attributes = [1.0, 10.0, 5.0, 50.0, 3.0, 30.0];
        let stats = segment_statistics(&[1, 0, 1], 2, &attributes, 2, 0.5);
        assert_eq!(stats.len(), 3);
        assert_eq!(
            (stats[0].voxels, stats[1].voxels, stats[2].voxels),
            (1, 2, 0)
        );
        assert_eq!(stats[1].volume, 1.0);
        assert_eq!(stats[1].mean, vec![2.0, 20.0]);
        assert_eq!(stats[1].std, vec![1.0, 10.0]);
        assert_eq!(stats[0].std, vec![0.0, 0.0]);
        assert!(stats[2].mean.iter().all(|m| m.is_nan()));
    }

    #[test]
    fn large_nearly_equal_values_keep_their_deviation() {
        let attributes = [1e7f32, 1e7 + 2.0];
        let stats = segment_statistics(&[1, 1], 1, &attributes, 1, 1.0);
        assert_eq!(stats[1].mean, vec![1e7 + 1.0]);
        assert_eq!(stats[1].std, vec![1.0]);
    }
}
