//! Image and sample metrics (METHOD.md section 7), and the phantom's ground-truth render.

use super::cpu::{render, Frame, Mode, RenderSettings, SampleIds};
use super::{Camera, RenderError};
use crate::tf::labels::LabelTf;
use crate::volume::Volume;
use image::RgbImage;
use std::path::Path;

fn same_size(a: &RgbImage, b: &RgbImage) -> Result<(), RenderError> {
    if a.dimensions() != b.dimensions() {
        return Err(RenderError::Mismatch {
            what: "image pixels",
            expected: (a.width() * a.height()) as usize,
            found: (b.width() * b.height()) as usize,
        });
    }
    Ok(())
}

/// PSNR in dB of two 8-bit RGB images of one size, over all three channels:
/// 10·log10(255² / MSE). Identical images give +∞.
pub fn psnr(a: &RgbImage, b: &RgbImage) -> Result<f64, RenderError> {
    same_size(a, b)?;
    let sum: u64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(&x, &y)| (x as i64 - y as i64).pow(2) as u64)
        .sum();
    if sum == 0 {
        return Ok(f64::INFINITY);
    }
    let mse = sum as f64 / a.as_raw().len() as f64;
    Ok(10.0 * (255.0f64 * 255.0 / mse).log10())
}

/// Share of pixels where some channel differs by more than `tolerance` (0 = any difference).
pub fn differing_pixel_share(
    a: &RgbImage,
    b: &RgbImage,
    tolerance: u8,
) -> Result<f64, RenderError> {
    same_size(a, b)?;
    let differ = a
        .pixels()
        .zip(b.pixels())
        .filter(|(p, q)| p.0.iter().zip(q.0).any(|(&x, y)| x.abs_diff(y) > tolerance))
        .count();
    Ok(differ as f64 / (a.width() * a.height()).max(1) as f64)
}

/// How many samples two renders of the same rays agree on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Agreement {
    /// Samples compared.
    pub compared: u64,
    /// Samples with the same id.
    pub agreeing: u64,
}

impl Agreement {
    /// agreeing / compared (1 when nothing was compared).
    pub fn share(&self) -> f64 {
        if self.compared == 0 {
            1.0
        } else {
            self.agreeing as f64 / self.compared as f64
        }
    }
}

/// Sample agreement of two recordings of the same rays (same camera, size and step): sample by
/// sample along each ray, over the samples both composited (rays that one render terminated
/// earlier are compared up to there; render with early termination 1.0 to compare all).
pub fn sample_agreement(a: &SampleIds, b: &SampleIds) -> Result<Agreement, RenderError> {
    if a.pixels() != b.pixels() {
        return Err(RenderError::Mismatch {
            what: "recorded pixels",
            expected: a.pixels(),
            found: b.pixels(),
        });
    }
    let mut out = Agreement {
        compared: 0,
        agreeing: 0,
    };
    for p in 0..a.pixels() {
        let (x, y) = (a.pixel(p), b.pixel(p));
        let n = x.len().min(y.len());
        out.compared += n as u64;
        out.agreeing += x[..n].iter().zip(&y[..n]).filter(|(u, v)| u == v).count() as u64;
    }
    Ok(out)
}

/// The ground-truth render of labelled data: every sample takes the colour of the true label
/// of its nearest voxel under `label_tf` (METHOD.md section 7).
pub fn ground_truth(
    volume: &Volume,
    camera: &Camera,
    label_tf: &LabelTf,
    settings: &RenderSettings,
) -> Result<Frame, RenderError> {
    let labels = volume.labels().ok_or(RenderError::NoLabels)?;
    if label_tf.sparse.is_empty() {
        return render(
            volume,
            camera,
            &Mode::NearestVoxel {
                labels,
                colours: &label_tf.colours,
            },
            settings,
        );
    }
    // Labels beyond the dense table: renumber them after it, in the TF's order.
    let dense = label_tf.colours.len() as u32;
    let rank: std::collections::HashMap<u32, u32> = label_tf
        .sparse
        .keys()
        .enumerate()
        .map(|(i, &l)| (l, dense + i as u32))
        .collect();
    let ids: Vec<u32> = labels
        .iter()
        .map(|&l| {
            if l < dense {
                l
            } else {
                rank.get(&l).copied().unwrap_or(u32::MAX)
            }
        })
        .collect();
    let mut colours = label_tf.colours.clone();
    colours.extend(label_tf.sparse.values().copied());
    render(
        volume,
        camera,
        &Mode::NearestVoxel {
            labels: &ids,
            colours: &colours,
        },
        settings,
    )
}

/// Writes an image as PNG.
pub fn save_png(image: &RgbImage, path: &Path) -> Result<(), RenderError> {
    image.save(path).map_err(|source| RenderError::Image {
        path: path.to_path_buf(),
        source,
    })
}
