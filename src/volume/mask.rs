//! Foreground masks: which voxels of the grid a volume models.
//!
//! Real volumes are mostly background (a brain MRI on its 2 mm template grid is 77 % zeros).
//! A masked [`super::Volume`] keeps the attributes of its foreground voxels only, as rows
//! `0..F` in voxel order; every later stage (kNN graph, hierarchy, embeddings, level maps,
//! the renderers' buffers) works on those rows, and the grid keeps a row table (one `u32`
//! per voxel, [`Foreground::OUTSIDE`] for the background) so that the renderers can find a
//! corner's row. Outside the mask is empty space.

use super::VolumeError;
use std::path::{Path, PathBuf};

/// The foreground of a grid: the row of every inside voxel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Foreground {
    /// Per grid voxel: its attribute row, or [`Self::OUTSIDE`].
    row_of: Vec<u32>,
    /// Per row: its grid voxel (ascending).
    voxels: Vec<u32>,
}

impl Foreground {
    /// The row table's entry for a background voxel.
    pub const OUTSIDE: u32 = u32::MAX;

    /// The foreground of the voxels where `inside` is true. Refuses an empty foreground and a
    /// grid whose voxel indices do not fit `u32`.
    pub fn from_inside(inside: &[bool]) -> Result<Self, VolumeError> {
        if inside.len() >= Self::OUTSIDE as usize {
            return Err(VolumeError::InvalidParameter(format!(
                "a mask over {} voxels is more than this program indexes (2³² − 1)",
                inside.len()
            )));
        }
        let voxels: Vec<u32> = (0..inside.len() as u32)
            .filter(|&v| inside[v as usize])
            .collect();
        if voxels.is_empty() {
            return Err(VolumeError::InvalidParameter(
                "the mask has no voxel inside: there is nothing to model".into(),
            ));
        }
        let mut row_of = vec![Self::OUTSIDE; inside.len()];
        for (r, &v) in voxels.iter().enumerate() {
            row_of[v as usize] = r as u32;
        }
        Ok(Self { row_of, voxels })
    }

    /// Number of foreground voxels F.
    pub fn len(&self) -> usize {
        self.voxels.len()
    }

    /// Never true: an empty foreground is refused.
    pub fn is_empty(&self) -> bool {
        self.voxels.is_empty()
    }

    /// Number of grid voxels N.
    pub fn grid_voxels(&self) -> usize {
        self.row_of.len()
    }

    /// Per grid voxel its row or [`Self::OUTSIDE`].
    pub fn row_table(&self) -> &[u32] {
        &self.row_of
    }

    /// Per row its grid voxel.
    pub fn voxels(&self) -> &[u32] {
        &self.voxels
    }

    /// The row of grid voxel `v`, when it is inside.
    pub fn row(&self, v: usize) -> Option<usize> {
        match self.row_of.get(v) {
            Some(&r) if r != Self::OUTSIDE => Some(r as usize),
            _ => None,
        }
    }

    /// The foreground's bounding box in voxels: per axis the lowest and highest inside index.
    pub fn bounding_box(&self, dims: [usize; 3]) -> [[usize; 2]; 3] {
        let mut bb = [[usize::MAX, 0]; 3];
        for &v in &self.voxels {
            let v = v as usize;
            let p = [
                v % dims[0],
                (v / dims[0]) % dims[1],
                v / (dims[0] * dims[1]),
            ];
            for a in 0..3 {
                bb[a][0] = bb[a][0].min(p[a]);
                bb[a][1] = bb[a][1].max(p[a]);
            }
        }
        bb
    }
}

/// Where a volume's foreground comes from (`--mask`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum MaskSource {
    /// Every voxel is modelled.
    #[default]
    None,
    /// A rule over the attributes.
    Auto(AutoMask),
    /// A 3D NIfTI on the data's grid (before `--crop`/`--downsample`): nonzero is inside.
    File(PathBuf),
}

impl MaskSource {
    /// `auto`, `otsu`, `none` or a file name.
    pub fn parse(s: &str) -> Self {
        match s {
            "auto" | "minimum" => Self::Auto(AutoMask::Minimum),
            "otsu" => Self::Auto(AutoMask::Otsu),
            "none" => Self::None,
            _ => Self::File(PathBuf::from(s)),
        }
    }
}

/// What a mask kept, for the person to read.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct MaskSummary {
    /// The rule or file.
    pub source: String,
    /// Voxels inside.
    pub inside: usize,
    /// Voxels of the grid.
    pub grid: usize,
}

impl std::fmt::Display for MaskSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let share = 100.0 * self.inside as f64 / self.grid.max(1) as f64;
        write!(
            f,
            "mask {}: {} of {} voxels inside ({share:.1} %)",
            self.source, self.inside, self.grid
        )?;
        if self.inside == self.grid {
            write!(f, "; every voxel is modelled")?;
        }
        Ok(())
    }
}

/// Per-voxel inside flags from a mask file: a 3D NIfTI of `dims` voxels, nonzero inside.
pub fn read_mask_file(path: &Path, dims: [usize; 3]) -> Result<Vec<bool>, VolumeError> {
    let mask = super::nifti_io::read_volume(path, false)?;
    if mask.channel_count() != 1 {
        return Err(VolumeError::ShapeMismatch(format!(
            "the mask {} has {} volumes; a mask is one 3D volume",
            path.display(),
            mask.channel_count()
        )));
    }
    if mask.dims() != dims {
        let [a, b, c] = mask.dims();
        let [x, y, z] = dims;
        return Err(VolumeError::ShapeMismatch(format!(
            "the mask {} is on a {a}×{b}×{c} grid, the data on {x}×{y}×{z}; a mask must be on \
             the data's grid",
            path.display()
        )));
    }
    Ok(mask.attributes_slice().iter().map(|&v| v != 0.0).collect())
}

/// A rule that finds the background of an unlabelled volume (`--mask auto` / `otsu`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum AutoMask {
    /// Background = voxels whose every attribute sits exactly at its channel's minimum (the
    /// zero fill around a scan, exactly as the scanner or a registration wrote it).
    Minimum,
    /// Background = voxels whose attribute norm (each channel rescaled to [0, 1]) falls at or
    /// below Otsu's threshold on a 256-bin histogram of that norm: for noisy backgrounds.
    Otsu,
}

impl AutoMask {
    /// Which voxels of the N × `channels` block `attributes` the rule keeps.
    pub fn inside(self, attributes: &[f32], channels: usize) -> Vec<bool> {
        match self {
            Self::Minimum => at_channel_minimum(attributes, channels)
                .into_iter()
                .map(|b| !b)
                .collect(),
            Self::Otsu => {
                let norm = rescaled_norms(attributes, channels);
                let t = otsu_threshold(&norm);
                norm.iter().map(|&x| x > t).collect()
            }
        }
    }

    /// The rule's `--mask` word.
    pub fn name(self) -> &'static str {
        match self {
            Self::Minimum => "auto",
            Self::Otsu => "otsu",
        }
    }

    /// One sentence on the rule, for messages and `--help`.
    pub fn describe(self) -> &'static str {
        match self {
            Self::Minimum => "voxels with every attribute at its channel's minimum are background",
            Self::Otsu => {
                "voxels whose attribute norm is at or below Otsu's threshold are background"
            }
        }
    }
}

/// Per voxel: is every attribute at its channel's minimum? The rule of [`AutoMask::Minimum`]
/// and of the unlabelled colours' background.
pub fn at_channel_minimum(attributes: &[f32], channels: usize) -> Vec<bool> {
    let d = channels.max(1);
    let mut lo = vec![f32::INFINITY; d];
    for row in attributes.chunks_exact(d) {
        for (l, &v) in lo.iter_mut().zip(row) {
            *l = l.min(v);
        }
    }
    attributes
        .chunks_exact(d)
        .map(|row| row.iter().zip(&lo).all(|(v, l)| v == l))
        .collect()
}

/// Per voxel the Euclidean norm of its attributes after rescaling each channel to [0, 1]
/// (constant channels contribute 0), in f64 so that huge magnitudes cannot overflow.
fn rescaled_norms(attributes: &[f32], channels: usize) -> Vec<f64> {
    let d = channels.max(1);
    let mut range = vec![[f64::INFINITY, f64::NEG_INFINITY]; d];
    for row in attributes.chunks_exact(d) {
        for (r, &v) in range.iter_mut().zip(row) {
            r[0] = r[0].min(v as f64);
            r[1] = r[1].max(v as f64);
        }
    }
    let scale: Vec<f64> = range
        .iter()
        .map(|[lo, hi]| if hi > lo { 1.0 / (hi - lo) } else { 0.0 })
        .collect();
    attributes
        .chunks_exact(d)
        .map(|row| {
            row.iter()
                .zip(&range)
                .zip(&scale)
                .map(|((&v, r), s)| ((v as f64 - r[0]) * s).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect()
}

/// Otsu's threshold of `values` on a 256-bin histogram over their range: the bin edge that
/// maximises the between-class variance. All values equal: that value (nothing is above it).
pub fn otsu_threshold(values: &[f64]) -> f64 {
    const BINS: usize = 256;
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    if hi <= lo {
        return lo;
    }
    let width = (hi - lo) / BINS as f64;
    let mut hist = [0u64; BINS];
    for &v in values {
        hist[(((v - lo) / width) as usize).min(BINS - 1)] += 1;
    }
    let total = values.len() as f64;
    let centre = |b: usize| lo + (b as f64 + 0.5) * width;
    let sum_all: f64 = (0..BINS).map(|b| hist[b] as f64 * centre(b)).sum();
    let (mut w0, mut sum0) = (0.0f64, 0.0f64);
    let (mut best, mut best_bin) = (-1.0f64, 0usize);
    for (b, &count) in hist.iter().enumerate().take(BINS - 1) {
        w0 += count as f64;
        sum0 += count as f64 * centre(b);
        let w1 = total - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let (m0, m1) = (sum0 / w0, (sum_all - sum0) / w1);
        let between = w0 * w1 * (m0 - m1).powi(2);
        if between > best {
            best = between;
            best_bin = b;
        }
    }
    lo + (best_bin as f64 + 1.0) * width
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_follow_voxel_order_and_outside_is_marked() {
        let fg = Foreground::from_inside(&[false, true, true, false, true]).unwrap();
        assert_eq!(fg.voxels(), &[1, 2, 4]);
        assert_eq!(
            fg.row_table(),
            &[Foreground::OUTSIDE, 0, 1, Foreground::OUTSIDE, 2]
        );
        assert_eq!((fg.row(4), fg.row(0), fg.row(99)), (Some(2), None, None));
        assert_eq!((fg.len(), fg.grid_voxels()), (3, 5));
    }

    #[test]
    fn an_empty_mask_is_refused() {
        let e = Foreground::from_inside(&[false; 8])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no voxel inside"), "{e}");
    }

    #[test]
    fn bounding_box_spans_the_inside() {
        let dims = [4, 3, 2];
        let mut inside = vec![false; 24];
        inside[1 + 4 * (2 + 3)] = true; // (1, 2, 1)
        inside[2] = true; // (2, 0, 0)
        let fg = Foreground::from_inside(&inside).unwrap();
        assert_eq!(fg.bounding_box(dims), [[1, 2], [0, 2], [0, 1]]);
    }

    #[test]
    fn the_minimum_rule_keeps_any_voxel_off_the_minimum() {
        // Two channels; voxel 0 at both minima, voxel 1 off in one channel only.
        let attrs = [0.0, 5.0, 0.0, 6.0, 2.0, 5.0];
        assert_eq!(AutoMask::Minimum.inside(&attrs, 2), vec![false, true, true]);
        // A constant volume is all background.
        assert_eq!(AutoMask::Minimum.inside(&[3.0; 4], 1), vec![false; 4]);
    }

    #[test]
    fn otsu_splits_two_populations_and_survives_extremes() {
        let mut values: Vec<f32> = vec![0.0; 700];
        values.extend(std::iter::repeat_n(1e30, 300));
        let inside = AutoMask::Otsu.inside(&values, 1);
        assert_eq!(inside.iter().filter(|&&b| b).count(), 300);
        assert!(inside[..700].iter().all(|&b| !b));
        // Constant and tiny values: nothing above the threshold, no NaN.
        assert!(AutoMask::Otsu.inside(&[1e-30; 5], 1).iter().all(|&b| !b));
        assert_eq!(otsu_threshold(&[]), f64::INFINITY);
    }
}
