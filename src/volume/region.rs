//! Smaller grids from a volume: `--crop` (a box of voxels) and `--downsample` (block means).
//! Both run on the whole grid, before a mask picks the foreground, and apply to the mask
//! alike ([`crop_flags`], [`downsample_flags`]), so that a mask file on the data's grid stays
//! aligned.

use super::mask::{read_mask_file, MaskSource, MaskSummary};
use super::{Volume, VolumeError};
use ndarray::Array2;
use std::collections::HashMap;
use std::ops::Range;

/// A box of voxels per axis, half-open: `--crop X0:X1,Y0:Y1,Z0:Z1`.
pub type CropBox = [Range<usize>; 3];

/// A parsed `--crop`: per axis the optional lower and upper bound.
pub type CropSpec = [(Option<usize>, Option<usize>); 3];

/// Parses `X0:X1,Y0:Y1,Z0:Z1` (half-open voxel ranges; an empty bound means the grid's edge,
/// so `:,10:20,` crops y only).
pub fn parse_crop(s: &str) -> Result<CropSpec, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [x, y, z] = parts[..] else {
        return Err(format!(
            "expected X0:X1,Y0:Y1,Z0:Z1 (three ranges), got {s:?}"
        ));
    };
    let bound = |b: &str| -> Result<Option<usize>, String> {
        if b.trim().is_empty() {
            return Ok(None);
        }
        b.trim()
            .parse::<usize>()
            .map(Some)
            .map_err(|_| format!("{b:?} is not a voxel index"))
    };
    let range = |r: &str| -> Result<(Option<usize>, Option<usize>), String> {
        if r.is_empty() {
            return Ok((None, None));
        }
        let (a, b) = r
            .split_once(':')
            .ok_or_else(|| format!("{r:?} is not a range A:B"))?;
        Ok((bound(a)?, bound(b)?))
    };
    Ok([range(x)?, range(y)?, range(z)?])
}

/// The crop box of `spec` on a grid of `dims`, refusing an empty or out-of-grid box.
pub fn crop_box(spec: &CropSpec, dims: [usize; 3]) -> Result<CropBox, VolumeError> {
    let mut out: [Range<usize>; 3] = [0..0, 0..0, 0..0];
    for a in 0..3 {
        let (lo, hi) = (spec[a].0.unwrap_or(0), spec[a].1.unwrap_or(dims[a]));
        if lo >= hi || hi > dims[a] {
            return Err(VolumeError::InvalidParameter(format!(
                "--crop: the {} range {lo}:{hi} is empty or leaves the grid's 0:{}",
                ["x", "y", "z"][a],
                dims[a]
            )));
        }
        out[a] = lo..hi;
    }
    Ok(out)
}

/// The voxels of `crop` in voxel order (grid `dims`).
fn cropped_voxels(dims: [usize; 3], crop: &CropBox) -> impl Iterator<Item = usize> + '_ {
    crop[2].clone().flat_map(move |z| {
        crop[1].clone().flat_map(move |y| {
            crop[0]
                .clone()
                .map(move |x| x + dims[0] * (y + dims[1] * z))
        })
    })
}

/// `volume` cut to `crop`: the same spacing, the voxels inside the box.
pub fn crop(volume: &Volume, crop: &CropBox) -> Result<Volume, VolumeError> {
    unmasked(volume, "--crop")?;
    let dims = volume.dims();
    let d = volume.channel_count();
    let all = volume.attributes_slice();
    let new_dims = crop.clone().map(|r| r.len());
    let mut rows = Vec::with_capacity(new_dims.iter().product::<usize>() * d);
    for v in cropped_voxels(dims, crop) {
        rows.extend_from_slice(&all[v * d..(v + 1) * d]);
    }
    let labels = volume
        .labels()
        .map(|l| cropped_voxels(dims, crop).map(|v| l[v]).collect());
    let offset = crop.clone().map(|r| r.start);
    Ok(rebuild(volume, new_dims, volume.spacing(), rows, labels)?
        .with_affine(Some(volume.affine().cropped(offset))))
}

/// Per-voxel flags (a mask on the uncropped grid `dims`) cut to `crop`.
pub fn crop_flags(flags: &[bool], dims: [usize; 3], crop: &CropBox) -> Vec<bool> {
    cropped_voxels(dims, crop).map(|v| flags[v]).collect()
}

/// The blocks of `factor`³ voxels of a grid of `dims`: the coarse grid's size, and the fine
/// voxels of every coarse voxel in the coarse grid's voxel order (edge blocks are partial).
fn blocks(dims: [usize; 3], factor: usize) -> ([usize; 3], Vec<Vec<usize>>) {
    let coarse = dims.map(|n| n.div_ceil(factor));
    let mut out = Vec::with_capacity(coarse.iter().product());
    for cz in 0..coarse[2] {
        for cy in 0..coarse[1] {
            for cx in 0..coarse[0] {
                let span = |c: usize, n: usize| c * factor..((c + 1) * factor).min(n);
                let b = [span(cx, dims[0]), span(cy, dims[1]), span(cz, dims[2])];
                out.push(cropped_voxels(dims, &b).collect());
            }
        }
    }
    (coarse, out)
}

fn check_factor(factor: usize) -> Result<(), VolumeError> {
    if factor == 0 {
        return Err(VolumeError::InvalidParameter(
            "--downsample must be at least 1".into(),
        ));
    }
    Ok(())
}

/// `volume` on a grid `factor` times coarser per axis: each coarse voxel is the mean of its
/// block's attributes (in f64), takes its block's most common label (the smallest on ties),
/// and is `factor` times as large. Edge blocks are partial and average what they hold.
pub fn downsample(volume: &Volume, factor: usize) -> Result<Volume, VolumeError> {
    unmasked(volume, "--downsample")?;
    check_factor(factor)?;
    if factor == 1 {
        return Ok(volume.clone());
    }
    let d = volume.channel_count();
    let all = volume.attributes_slice();
    let (coarse, blocks) = blocks(volume.dims(), factor);
    let mut rows = Vec::with_capacity(blocks.len() * d);
    let mut sum = vec![0f64; d];
    for block in &blocks {
        sum.fill(0.0);
        for &v in block {
            for (s, &a) in sum.iter_mut().zip(&all[v * d..(v + 1) * d]) {
                *s += a as f64;
            }
        }
        rows.extend(sum.iter().map(|s| (s / block.len() as f64) as f32));
    }
    let labels = volume.labels().map(|l| {
        blocks
            .iter()
            .map(|block| {
                let mut count: HashMap<u32, usize> = HashMap::new();
                for &v in block {
                    *count.entry(l[v]).or_default() += 1;
                }
                count
                    .into_iter()
                    .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))
                    .map_or(0, |(label, _)| label)
            })
            .collect()
    });
    let spacing = volume.spacing().map(|s| s * factor as f32);
    Ok(rebuild(volume, coarse, spacing, rows, labels)?
        .with_affine(Some(volume.affine().downsampled(factor))))
}

/// Per-voxel flags on a grid of `dims` downsampled like [`downsample`]: a coarse voxel is
/// inside when at least half of its block is.
pub fn downsample_flags(
    flags: &[bool],
    dims: [usize; 3],
    factor: usize,
) -> Result<Vec<bool>, VolumeError> {
    check_factor(factor)?;
    let (_, blocks) = blocks(dims, factor);
    Ok(blocks
        .iter()
        .map(|b| 2 * b.iter().filter(|&&v| flags[v]).count() >= b.len())
        .collect())
}

fn unmasked(volume: &Volume, what: &str) -> Result<(), VolumeError> {
    if volume.foreground().is_some() {
        return Err(VolumeError::InvalidParameter(format!(
            "{what} applies to the whole grid, before the mask"
        )));
    }
    Ok(())
}

fn rebuild(
    volume: &Volume,
    dims: [usize; 3],
    spacing: [f32; 3],
    rows: Vec<f32>,
    labels: Option<Vec<u32>>,
) -> Result<Volume, VolumeError> {
    let n = dims.iter().product::<usize>();
    let attributes = Array2::from_shape_vec((n, volume.channel_count()), rows)
        .map_err(|e| VolumeError::ShapeMismatch(e.to_string()))?;
    Ok(Volume::new(
        dims,
        spacing,
        volume.spacing_unit(),
        volume.channel_names().to_vec(),
        attributes,
        labels,
    )?
    .with_label_table(volume.label_table().clone()))
}

/// How a loaded volume's grid is cut down before analysis: `--crop`, `--downsample`,
/// `--mask`, applied in that order.
#[derive(Debug, Clone, Default)]
pub struct GridOptions {
    /// The box of voxels to keep.
    pub crop: Option<CropSpec>,
    /// Block size of the block means (1: none).
    pub downsample: usize,
    /// The foreground.
    pub mask: MaskSource,
}

/// `volume` cropped, downsampled and masked as `options` say, with what the mask kept. A
/// mask file is read on the loaded grid and follows the crop and downsampling. A mask with
/// every voxel inside leaves the volume unmasked.
pub fn prepare_grid(
    volume: Volume,
    options: &GridOptions,
) -> Result<(Volume, Option<MaskSummary>), VolumeError> {
    let loaded_dims = volume.dims();
    let file_flags = match &options.mask {
        MaskSource::File(path) => Some(read_mask_file(path, loaded_dims)?),
        _ => None,
    };
    let mut volume = volume;
    let mut dims = loaded_dims;
    let mut flags = file_flags;
    if let Some(spec) = &options.crop {
        let b = crop_box(spec, dims)?;
        volume = crop(&volume, &b)?;
        flags = flags.map(|f| crop_flags(&f, dims, &b));
        dims = volume.dims();
    }
    if options.downsample > 1 {
        volume = downsample(&volume, options.downsample)?;
        flags = flags
            .map(|f| downsample_flags(&f, dims, options.downsample))
            .transpose()?;
    } else {
        check_factor(options.downsample)?;
    }
    let (flags, source) = match &options.mask {
        MaskSource::None => return Ok((volume, None)),
        MaskSource::File(p) => (flags.unwrap_or_default(), p.display().to_string()),
        MaskSource::Auto(rule) => (
            rule.inside(volume.attributes_slice(), volume.channel_count()),
            format!("{} ({})", rule.name(), rule.describe()),
        ),
    };
    let summary = MaskSummary {
        source,
        inside: flags.iter().filter(|&&b| b).count(),
        grid: flags.len(),
    };
    if summary.inside == 0 {
        return Err(VolumeError::InvalidParameter(format!(
            "the {} leaves no voxel inside: there is nothing to model",
            summary.source
        )));
    }
    Ok((volume.with_mask(&flags)?, Some(summary)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::volume::SpacingUnit;

    /// A 4×3×2 grid, two channels: (voxel index, −voxel index), label = x.
    fn grid() -> Volume {
        let dims = [4, 3, 2];
        let n = 24;
        let rows: Vec<f32> = (0..n).flat_map(|v| [v as f32, -(v as f32)]).collect();
        let labels = (0..n).map(|v| (v % 4) as u32).collect();
        Volume::new(
            dims,
            [1.0, 2.0, 3.0],
            SpacingUnit::Mm,
            vec!["a".into(), "b".into()],
            Array2::from_shape_vec((n, 2), rows).unwrap(),
            Some(labels),
        )
        .unwrap()
    }

    #[test]
    fn crop_keeps_the_box_in_voxel_order() {
        let v = grid();
        let b = crop_box(&parse_crop("1:3,,1:2").unwrap(), v.dims()).unwrap();
        let c = crop(&v, &b).unwrap();
        assert_eq!(c.dims(), [2, 3, 1]);
        assert_eq!(c.voxel(0)[0], 13.0); // (1, 0, 1)
        assert_eq!(c.voxel(5)[0], 22.0); // (2, 2, 1)
        assert_eq!(c.labels().unwrap(), &[1, 2, 1, 2, 1, 2]);
        assert_eq!(c.spacing(), v.spacing());
    }

    #[test]
    fn bad_crops_are_refused() {
        let dims = [4, 3, 2];
        for spec in ["0:5,,", "2:2,,", "3:1,,"] {
            assert!(
                crop_box(&parse_crop(spec).unwrap(), dims).is_err(),
                "{spec}"
            );
        }
        assert!(parse_crop("1:2,3").is_err() && parse_crop("a:b,,").is_err());
        assert!(parse_crop("1-2,,").is_err());
    }

    #[test]
    fn downsample_averages_blocks_and_scales_spacing() {
        let v = grid();
        let c = downsample(&v, 2).unwrap();
        assert_eq!(c.dims(), [2, 2, 1]);
        assert_eq!(c.spacing(), [2.0, 4.0, 6.0]);
        // Block (0,0,0): voxels 0,1,4,5,12,13,16,17 → mean 8.5.
        assert_eq!(c.voxel(0)[0], 8.5);
        assert_eq!(c.voxel(0)[1], -8.5);
        // Partial block (x 0..2, y 2..3, z 0..2): voxels 8,9,20,21 → 14.5.
        assert_eq!(c.voxel(2)[0], 14.5);
        // Labels 0 and 1 tie in every block with x 0..2: the smaller wins.
        assert_eq!(c.labels().unwrap(), &[0, 2, 0, 2]);
        assert_eq!(downsample(&v, 1).unwrap(), v);
        assert!(downsample(&v, 0).is_err());
        // Larger than the grid: one voxel, the mean of all.
        assert_eq!(downsample(&v, 100).unwrap().voxel(0)[0], 11.5);
    }

    #[test]
    fn masks_follow_crop_and_downsample() {
        let dims = [4, 3, 2];
        let flags: Vec<bool> = (0..24).map(|v| v % 4 == 0).collect();
        let b = crop_box(&parse_crop("0:2,,").unwrap(), dims).unwrap();
        assert_eq!(
            crop_flags(&flags, dims, &b),
            (0..12).map(|i| i % 2 == 0).collect::<Vec<_>>()
        );
        // Half of every x-0..2 block is inside; none of the x-2..4 blocks.
        assert_eq!(
            downsample_flags(&flags, dims, 2).unwrap(),
            vec![true, false, true, false]
        );
    }

    #[test]
    fn masked_volumes_are_not_cropped() {
        let v = grid()
            .with_mask(&(0..24).map(|i| i > 3).collect::<Vec<_>>())
            .unwrap();
        assert!(downsample(&v, 2).is_err());
    }
}
