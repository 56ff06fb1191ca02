//! NIfTI-1 (`.nii`, `.nii.gz`, `.hdr`/`.img` pairs) reading and writing through the `nifti`
//! crate. A 3D file is one channel; in a 4D (or 5D+) file every index past the third is a
//! channel. `scl_slope`/`scl_inter` are applied when set (a slope of 0 or NaN means "not set",
//! as in the NIfTI standard and nibabel).

use super::{check_allocation, SpacingUnit, Volume, VolumeError};
use ndarray::{Array2, ArrayView3, ArrayView4, ShapeBuilder};
use nifti::writer::WriterOptions;
use nifti::{Endianness, NiftiHeader, NiftiObject, NiftiType, ReaderOptions};
use rayon::prelude::*;
use std::io::Read;
use std::path::{Path, PathBuf};

/// What a NIfTI header says, checked before any voxel is read.
#[derive(Debug, Clone)]
pub struct NiftiInfo {
    /// Spatial grid (X, Y, Z); missing dimensions are 1.
    pub dims: [usize; 3],
    /// Channels: the product of all dimensions past the third.
    pub channels: usize,
    /// Voxel spacing from pixdim.
    pub spacing: [f32; 3],
    /// Unit of the spacing from xyzt_units.
    pub spacing_unit: SpacingUnit,
    /// Stored datatype.
    pub datatype: NiftiType,
    /// The scaling (slope, intercept) that is applied, `None` when not set.
    pub scaling: Option<(f64, f64)>,
}

fn read_error(path: &Path, e: impl std::fmt::Display) -> VolumeError {
    VolumeError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn open_check(path: &Path) -> Result<(), VolumeError> {
    std::fs::File::open(path)
        .map(drop)
        .map_err(|source| VolumeError::Open {
            path: path.to_path_buf(),
            source,
        })
}

fn is_gz(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gz"))
}

/// Reads and validates a NIfTI header without reading voxels.
pub fn read_info(path: &Path) -> Result<NiftiInfo, VolumeError> {
    open_check(path)?;
    let header = NiftiHeader::from_file(path).map_err(|e| match e {
        nifti::NiftiError::Io(io) if !is_gz(path) => VolumeError::Format {
            path: path.to_path_buf(),
            format: "NIfTI-1",
            message: format!("the file is too short for a NIfTI header ({io})"),
        },
        nifti::NiftiError::Io(io) => read_error(path, format!("gzip stream is corrupt: {io}")),
        other => VolumeError::Format {
            path: path.to_path_buf(),
            format: "NIfTI-1",
            message: other.to_string(),
        },
    })?;
    info_from_header(path, &header)
}

fn info_from_header(path: &Path, h: &NiftiHeader) -> Result<NiftiInfo, VolumeError> {
    let format_error = |message: String| VolumeError::Format {
        path: path.to_path_buf(),
        format: "NIfTI-1",
        message,
    };
    let ndim = h.dim[0] as usize;
    if !(1..=7).contains(&ndim) {
        return Err(format_error(format!(
            "dim[0] = {} (the number of dimensions must be 1 to 7)",
            h.dim[0]
        )));
    }
    // NIfTI stores dims as signed 16-bit values; the crate reads them unsigned.
    let dim_of = |i: usize| -> Result<usize, VolumeError> {
        if i > ndim {
            return Ok(1);
        }
        let d = h.dim[i] as i16;
        if d < 0 {
            return Err(format_error(format!("dim[{i}] = {d} is negative")));
        }
        Ok(d as usize)
    };
    let dims = [dim_of(1)?, dim_of(2)?, dim_of(3)?];
    let mut channels = 1usize;
    for i in 4..=7 {
        channels = channels.saturating_mul(dim_of(i)?);
    }
    if dims.contains(&0) || channels == 0 {
        return Err(VolumeError::ZeroSizedDims { dims });
    }
    let datatype = h
        .data_type()
        .map_err(|_| VolumeError::UnsupportedDatatype {
            path: path.to_path_buf(),
            datatype: format!("code {}", h.datatype),
        })?;
    if element_size(datatype).is_none() {
        return Err(VolumeError::UnsupportedDatatype {
            path: path.to_path_buf(),
            datatype: format!("{datatype:?}"),
        });
    }
    let spacing = [1, 2, 3].map(|i| {
        let s = h.pixdim[i].abs();
        if i <= ndim && s.is_finite() && s > 0.0 {
            s
        } else {
            1.0
        }
    });
    let spacing_unit = match h.xyzt_units & 0x07 {
        1 => SpacingUnit::M,
        2 => SpacingUnit::Mm,
        3 => SpacingUnit::Um,
        _ => SpacingUnit::Unitless,
    };
    let slope = h.scl_slope as f64;
    let scaling = if slope.is_finite() && slope != 0.0 {
        let inter = h.scl_inter as f64;
        Some((slope, if inter.is_finite() { inter } else { 0.0 }))
    } else {
        None
    };
    Ok(NiftiInfo {
        dims,
        channels,
        spacing,
        spacing_unit,
        datatype,
        scaling,
    })
}

fn element_size(t: NiftiType) -> Option<usize> {
    use NiftiType::*;
    Some(match t {
        Uint8 | Int8 => 1,
        Int16 | Uint16 => 2,
        Int32 | Uint32 | Float32 => 4,
        Int64 | Uint64 | Float64 => 8,
        _ => return None,
    })
}

/// Decodes one stored element as f64.
fn decode(t: NiftiType, little: bool, b: &[u8]) -> f64 {
    macro_rules! num {
        ($ty:ty, $n:expr) => {{
            let mut a = [0u8; $n];
            a.copy_from_slice(&b[..$n]);
            (if little {
                <$ty>::from_le_bytes(a)
            } else {
                <$ty>::from_be_bytes(a)
            }) as f64
        }};
    }
    use NiftiType::*;
    match t {
        Uint8 => b[0] as f64,
        Int8 => b[0] as i8 as f64,
        Int16 => num!(i16, 2),
        Uint16 => num!(u16, 2),
        Int32 => num!(i32, 4),
        Uint32 => num!(u32, 4),
        Float32 => num!(f32, 4),
        Int64 => num!(i64, 8),
        Uint64 => num!(u64, 8),
        Float64 => num!(f64, 8),
        _ => unreachable!("datatype checked in info_from_header"),
    }
}

/// Voxel data of a NIfTI file as channel-major f32 values with the scaling applied, plus its
/// header facts.
struct Decoded {
    info: NiftiInfo,
    /// N × D, voxel-major.
    values: Vec<f32>,
}

fn read_decoded(path: &Path) -> Result<Decoded, VolumeError> {
    let info = read_info(path)?;
    let n = info.dims.iter().map(|&d| d as u128).product::<u128>();
    let count = n.checked_mul(info.channels as u128);
    let elem = element_size(info.datatype).expect("checked") as u128;
    // The raw bytes and the f32 copy coexist briefly.
    check_allocation(
        &format!(
            "{} ({}×{}×{} voxels × {} channels of {:?})",
            path.display(),
            info.dims[0],
            info.dims[1],
            info.dims[2],
            info.channels,
            info.datatype
        ),
        count.and_then(|c| c.checked_mul(elem + 4)),
    )?;
    let count = count.expect("checked by check_allocation") as usize;
    if !is_gz(path)
        && path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("nii"))
    {
        // A plain .nii file's length is known: say "truncated" before reading it.
        let header = NiftiHeader::from_file(path).map_err(|e| read_error(path, e))?;
        let need = header.vox_offset.max(352.0) as u64 + (count as u64) * elem as u64;
        let have = std::fs::metadata(path)
            .map_err(|e| read_error(path, e))?
            .len();
        if have < need {
            return Err(read_error(
                path,
                format!("file is truncated: {have} bytes, the header needs {need}"),
            ));
        }
    }
    let object = if is_gz(path) {
        // Decompress the whole stream ourselves: reading to its end checks the gzip CRC, which
        // the nifti crate skips (it stops after the voxel bytes), so corruption cannot pass as
        // data.
        let file = std::fs::File::open(path).map_err(|e| read_error(path, e))?;
        let mut bytes = Vec::new();
        bytes
            .try_reserve(count * elem as usize + 352)
            .map_err(|e| read_error(path, e))?;
        flate2::read::GzDecoder::new(std::io::BufReader::new(file))
            .read_to_end(&mut bytes)
            .map_err(|e| read_error(path, format!("gzip stream is corrupt or truncated: {e}")))?;
        nifti::InMemNiftiObject::from_reader(std::io::Cursor::new(bytes))
    } else {
        ReaderOptions::new().read_file(path)
    }
    .map_err(|e| match e {
        nifti::NiftiError::IncompatibleLength(got, want) => read_error(
            path,
            format!("voxel data is truncated: {got} of {want} bytes"),
        ),
        other => read_error(path, other),
    })?;
    let little = object.header().endianness == Endianness::Little;
    let raw = object.into_volume().into_raw_data();
    let n = n as usize;
    let d = info.channels;
    let elem = elem as usize;
    let (slope, inter) = info.scaling.unwrap_or((1.0, 0.0));
    let t = info.datatype;
    // NIfTI is channel-major (x fastest, then y, z, channel); transpose to voxel-major.
    let mut values = vec![0f32; count];
    values
        .par_chunks_mut(d * 4096)
        .enumerate()
        .for_each(|(chunk, out)| {
            let first = chunk * 4096;
            for (k, row) in out.chunks_exact_mut(d).enumerate() {
                let i = first + k;
                for (c, v) in row.iter_mut().enumerate() {
                    let at = (c * n + i) * elem;
                    *v = (decode(t, little, &raw[at..at + elem]) * slope + inter) as f32;
                }
            }
        });
    Ok(Decoded { info, values })
}

fn stem_of(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    for ext in [".nii.gz", ".nii", ".hdr.gz", ".hdr", ".img.gz", ".img"] {
        if let Some(s) = name.strip_suffix(ext) {
            return s.to_string();
        }
    }
    name
}

/// Reads a NIfTI file as a volume. NaN/Inf values are an error unless
/// `replace_non_finite`, which sets them to 0.
pub fn read_volume(path: &Path, replace_non_finite: bool) -> Result<Volume, VolumeError> {
    let Decoded { info, mut values } = read_decoded(path)?;
    super::handle_non_finite(&mut values, replace_non_finite, path)?;
    let stem = stem_of(path);
    let names = if info.channels == 1 {
        vec![stem]
    } else {
        (0..info.channels).map(|c| format!("{stem}[{c}]")).collect()
    };
    let n = values.len() / info.channels;
    let attributes =
        Array2::from_shape_vec((n, info.channels), values).expect("N×D values by construction");
    Volume::new(
        info.dims,
        info.spacing,
        info.spacing_unit,
        names,
        attributes,
        None,
    )
}

/// Reads a 3D NIfTI file of integer labels (one per voxel, non-negative).
pub fn read_labels(path: &Path) -> Result<(NiftiInfo, Vec<u32>), VolumeError> {
    let Decoded { info, values } = read_decoded(path)?;
    if info.channels != 1 {
        return Err(VolumeError::ShapeMismatch(format!(
            "{}: a label file must be 3D, it has {} channels",
            path.display(),
            info.channels
        )));
    }
    let labels = values
        .iter()
        .map(|&v| {
            if v.is_finite() && v >= 0.0 && v.fract() == 0.0 && v <= u32::MAX as f32 {
                Ok(v as u32)
            } else {
                Err(VolumeError::Format {
                    path: path.to_path_buf(),
                    format: "label",
                    message: format!("label value {v} is not a non-negative integer"),
                })
            }
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok((info, labels))
}

fn reference_header(volume: &Volume) -> NiftiHeader {
    let mut h = NiftiHeader::default();
    let s = volume.spacing();
    h.pixdim = [1.0, s[0], s[1], s[2], 1.0, 1.0, 1.0, 1.0];
    h.xyzt_units = match volume.spacing_unit() {
        SpacingUnit::M => 1,
        SpacingUnit::Mm => 2,
        SpacingUnit::Um => 3,
        SpacingUnit::Unitless => 0,
    };
    h.descrip = b"written by hsne-volume".to_vec();
    h
}

/// Writes to a temporary name beside `path` and renames it into place, so that a failed
/// write never leaves a half-written file under the final name.
fn write_atomically(
    path: &Path,
    write: impl FnOnce(&Path) -> nifti::Result<()>,
) -> Result<(), VolumeError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let gz = name.ends_with(".gz");
    let tmp: PathBuf = path.with_file_name(format!(
        ".partial-{}.{}",
        name.replace('.', "_"),
        if gz { "nii.gz" } else { "nii" }
    ));
    let result = write(&tmp).map_err(|e| VolumeError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return result;
    }
    std::fs::rename(&tmp, path).map_err(|e| VolumeError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Writes the attributes as one float32 NIfTI (3D for one channel, else 4D with channels on
/// the 4th axis). A name ending in `.gz` is compressed.
pub fn write_attributes(volume: &Volume, path: &Path) -> Result<(), VolumeError> {
    let [nx, ny, nz] = volume.dims();
    let d = volume.channel_count();
    let header = reference_header(volume);
    let data = volume.attributes_slice();
    write_atomically(path, |tmp| {
        let options = WriterOptions::new(tmp)
            .reference_header(&header)
            .compress(is_gz(path));
        // Element [x, y, z, c] of the voxel-major block, without copying it.
        let view =
            ArrayView4::from_shape((nx, ny, nz, d).strides((d, nx * d, nx * ny * d, 1)), data)
                .expect("strides cover the N×D block exactly");
        if d == 1 {
            options.write_nifti(&view.index_axis(ndarray::Axis(3), 0))
        } else {
            options.write_nifti(&view)
        }
    })
}

/// Writes per-voxel labels as a 3D NIfTI (uint8 when they fit, else int32).
pub fn write_labels(volume: &Volume, labels: &[u32], path: &Path) -> Result<(), VolumeError> {
    let [nx, ny, nz] = volume.dims();
    if labels.len() != volume.voxel_count() {
        return Err(VolumeError::ShapeMismatch(format!(
            "{} labels for {} voxels",
            labels.len(),
            volume.voxel_count()
        )));
    }
    let header = reference_header(volume);
    let shape = (nx, ny, nz).strides((1, nx, nx * ny));
    let max = labels.iter().copied().max().unwrap_or(0);
    write_atomically(path, |tmp| {
        let options = WriterOptions::new(tmp)
            .reference_header(&header)
            .compress(is_gz(path));
        if max <= u8::MAX as u32 {
            let small: Vec<u8> = labels.iter().map(|&l| l as u8).collect();
            options.write_nifti(&ArrayView3::from_shape(shape, &small).expect("N labels"))
        } else if max <= i32::MAX as u32 {
            let wide: Vec<i32> = labels.iter().map(|&l| l as i32).collect();
            options.write_nifti(&ArrayView3::from_shape(shape, &wide).expect("N labels"))
        } else {
            Err(nifti::NiftiError::UnsupportedDataType(NiftiType::Uint32))
        }
    })
}
