//! Turning the DATA arguments of the command line into one volume.

use super::phantom::{self, PhantomParams};
use super::{nifti_io, raw, tiff_io, Volume, VolumeError};
use ndarray::Array2;
use std::path::PathBuf;

/// One DATA argument: the built-in phantom, a NIfTI file, a TIFF file, or a raw file with a
/// JSON sidecar.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DataSource {
    /// The word `phantom`.
    Phantom,
    /// `.nii`, `.nii.gz`, `.hdr`/`.img`, or anything else tried as NIfTI.
    Nifti(PathBuf),
    /// `.json` sidecar or `.raw` data file.
    Raw(PathBuf),
    /// `.tif`, `.tiff`, `.btf` or `.tf8` (OME-TIFF and ImageJ hyperstacks included).
    Tiff(PathBuf),
}

impl DataSource {
    /// Classifies a DATA argument by its name.
    pub fn parse(arg: &str) -> Self {
        if arg == "phantom" {
            return Self::Phantom;
        }
        let path = PathBuf::from(arg);
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase())
            .unwrap_or_default();
        match ext.as_str() {
            "json" | "raw" => Self::Raw(path),
            "tif" | "tiff" | "btf" | "tf8" => Self::Tiff(path),
            _ => Self::Nifti(path),
        }
    }

    /// A short name for messages and cache keys.
    pub fn describe(&self) -> String {
        match self {
            Self::Phantom => "phantom".into(),
            Self::Nifti(p) | Self::Raw(p) | Self::Tiff(p) => p.display().to_string(),
        }
    }
}

/// Options that apply while loading.
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Parameters for every `phantom` source.
    pub phantom: PhantomParams,
    /// Replace NaN/Inf voxel values with 0 instead of refusing the file.
    pub replace_non_finite: bool,
    /// Ground-truth labels from a 3D NIfTI file (the phantom brings its own).
    pub labels: Option<PathBuf>,
}

fn load_one(source: &DataSource, options: &LoadOptions) -> Result<Volume, VolumeError> {
    match source {
        DataSource::Phantom => Ok(phantom::generate(&options.phantom)?
            .with_label_table(super::LabelTable::named(phantom::CLASS_NAMES))),
        DataSource::Nifti(p) => nifti_io::read_volume(p, options.replace_non_finite),
        DataSource::Raw(p) => raw::read_volume(p, options.replace_non_finite),
        DataSource::Tiff(p) => tiff_io::read_volume(p, options.replace_non_finite),
    }
}

fn same_spacing(a: [f32; 3], b: [f32; 3]) -> bool {
    a.iter()
        .zip(&b)
        .all(|(x, y)| (x - y).abs() <= 1e-4 * x.abs().max(y.abs()))
}

/// Loads every source and joins them as channels of one volume. Their grids (dims and
/// spacing) must match. Labels come from `options.labels` or else from the first source that
/// has them.
pub fn load_sources(sources: &[DataSource], options: &LoadOptions) -> Result<Volume, VolumeError> {
    let Some((first, rest)) = sources.split_first() else {
        return Err(VolumeError::InvalidParameter("no data given".into()));
    };
    // Each further NIfTI or TIFF file's header is checked before its voxels are read, so a
    // mismatched grid fails before the (possibly large) read.
    let mut volume = load_one(first, options)?;
    for source in rest {
        let header = match source {
            DataSource::Nifti(p) => Some(nifti_io::read_info(p).map(|i| (i.dims, i.spacing))?),
            DataSource::Tiff(p) => Some(tiff_io::read_info(p).map(|i| (i.dims, i.spacing))?),
            _ => None,
        };
        if let Some((dims, spacing)) = header {
            check_grid(first, &volume, source, dims, spacing)?;
        }
        let next = load_one(source, options)?;
        check_grid(first, &volume, source, next.dims(), next.spacing())?;
        volume = join_channels(volume, next)?;
    }
    if let Some(path) = &options.labels {
        let (info, labels) = nifti_io::read_labels(path)?;
        if info.dims != volume.dims() {
            return Err(VolumeError::ShapeMismatch(format!(
                "labels {} have grid {:?} but the data has {:?}",
                path.display(),
                info.dims,
                volume.dims()
            )));
        }
        // Names that came with other labels (the phantom's) do not describe these.
        volume = volume
            .with_labels(labels)?
            .with_label_table(super::LabelTable::default());
    }
    Ok(volume)
}

fn check_grid(
    first: &DataSource,
    volume: &Volume,
    source: &DataSource,
    dims: [usize; 3],
    spacing: [f32; 3],
) -> Result<(), VolumeError> {
    if dims != volume.dims() {
        return Err(VolumeError::ShapeMismatch(format!(
            "channel grids do not match: {} is {}×{}×{} but {} is {}×{}×{}",
            source.describe(),
            dims[0],
            dims[1],
            dims[2],
            first.describe(),
            volume.dims()[0],
            volume.dims()[1],
            volume.dims()[2]
        )));
    }
    if !same_spacing(spacing, volume.spacing()) {
        return Err(VolumeError::ShapeMismatch(format!(
            "voxel spacings do not match: {} has {:?} but {} has {:?}",
            source.describe(),
            spacing,
            first.describe(),
            volume.spacing()
        )));
    }
    Ok(())
}

fn join_channels(a: Volume, b: Volume) -> Result<Volume, VolumeError> {
    let n = a.voxel_count();
    let (da, db) = (a.channel_count(), b.channel_count());
    let mut block = Vec::with_capacity(n * (da + db));
    for (ra, rb) in a
        .attributes_slice()
        .chunks_exact(da)
        .zip(b.attributes_slice().chunks_exact(db))
    {
        block.extend_from_slice(ra);
        block.extend_from_slice(rb);
    }
    let mut names = a.channel_names().to_vec();
    names.extend(b.channel_names().iter().cloned());
    let labels = a.labels().or(b.labels()).map(<[u32]>::to_vec);
    // The label table goes with the labels kept.
    let table = if a.labels().is_some() || b.labels().is_none() {
        a.label_table().clone()
    } else {
        b.label_table().clone()
    };
    Ok(Volume::new(
        a.dims(),
        a.spacing(),
        a.spacing_unit(),
        names,
        Array2::from_shape_vec((n, da + db), block).expect("N×(Da+Db) by construction"),
        labels,
    )?
    .with_label_table(table)
    .with_affine(a.source_affine()))
}
