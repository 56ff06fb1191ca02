//! NIfTI-1 (`.nii`, `.nii.gz`, `.hdr`/`.img` pairs) reading and writing. The header is parsed
//! by the `nifti` crate; the voxel bytes are read here, from `vox_offset` on, so that their
//! length is the one the header's datatype and dims give (not `bitpix`, which a damaged file
//! may contradict) and nothing past the size guard is allocated. A 3D file is one channel; in
//! a 4D (or 5D+) file every index past the third is a channel. `scl_slope`/`scl_inter` are
//! applied when set (a slope of 0 or NaN means "not set", as in the NIfTI standard and
//! nibabel).
//!
//! The voxel spacing is `pixdim[1..=3]`, held to the raw sidecar's rule: each must be positive
//! and finite, or the file is refused naming the axis. Only axes past `dim[0]` (a 1D or 2D
//! file) are exempt: the file has one voxel there and its spacing is 1.

use super::{check_allocation, Affine, SpacingUnit, Volume, VolumeError};
use ndarray::{Array2, ArrayView3, ArrayView4, ShapeBuilder};
use nifti::writer::WriterOptions;
use nifti::{Endianness, NiftiHeader, NiftiType};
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
    /// Voxel-to-world transform: the sform when its code is set, else the qform when its code
    /// is, else `None` (as nibabel and ITK read them); a degenerate one is `None`.
    pub affine: Option<Affine>,
}

/// The largest label a label file may hold: labels are written back as int32.
pub const MAX_LABEL: u32 = i32::MAX as u32;

/// float32 represents every integer up to 2^24 and no longer all of them above it.
const F32_EXACT_INTEGERS: f64 = 16_777_216.0;

/// Bytes of a NIfTI-1 header.
const HEADER_BYTES: u64 = 348;

/// The most a deflate stream expands (its format caps it near 1032:1), so a `.gz` file can
/// hold no more voxel bytes than this many times its own size.
const MAX_DEFLATE_RATIO: u64 = 1032;

fn read_error(path: &Path, e: impl std::fmt::Display) -> VolumeError {
    VolumeError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn is_gz(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gz"))
}

/// The bytes of `path`, decompressed when its name ends in `.gz`.
fn open_stream(path: &Path) -> Result<Box<dyn Read>, VolumeError> {
    let reader = std::io::BufReader::new(super::open_regular(path)?);
    Ok(if is_gz(path) {
        Box::new(flate2::read::GzDecoder::new(reader))
    } else {
        Box::new(reader)
    })
}

/// Parses the header at the start of `stream`.
fn parse_header(path: &Path, stream: &mut dyn Read) -> Result<NiftiHeader, VolumeError> {
    let format_error = |message: String| VolumeError::Format {
        path: path.to_path_buf(),
        format: "NIfTI-1",
        message,
    };
    let header = NiftiHeader::from_reader(stream).map_err(|e| match e {
        nifti::NiftiError::Io(io) if !is_gz(path) => {
            format_error(format!("the file is too short for a NIfTI header ({io})"))
        }
        nifti::NiftiError::Io(io) => read_error(path, format!("gzip stream is corrupt: {io}")),
        other => format_error(other.to_string()),
    })?;
    if header.sizeof_hdr as u64 != HEADER_BYTES {
        return Err(format_error(format!(
            "sizeof_hdr = {} (a NIfTI-1 header has {HEADER_BYTES}; NIfTI-2 is not supported)",
            header.sizeof_hdr
        )));
    }
    Ok(header)
}

/// Reads and validates a NIfTI header without reading voxels.
pub fn read_info(path: &Path) -> Result<NiftiInfo, VolumeError> {
    let mut stream = open_stream(path)?;
    let header = parse_header(path, &mut *stream)?;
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
    let mut spacing = [1f32; 3];
    for (i, s) in spacing.iter_mut().enumerate().take(ndim) {
        *s = h.pixdim[i + 1];
    }
    if let Some((axis, problem)) = super::spacing_problem(spacing) {
        return Err(format_error(format!("pixdim[{}]: {problem}", axis + 1)));
    }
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
        affine: header_affine(h),
    })
}

fn header_affine(h: &NiftiHeader) -> Option<Affine> {
    let affine = if h.sform_code > 0 {
        Affine {
            rows: [h.srow_x, h.srow_y, h.srow_z].map(|r| r.map(f64::from)),
        }
    } else if h.qform_code > 0 {
        let qfac = if h.pixdim[0] < 0.0 { -1.0 } else { 1.0 };
        super::affine::from_quaternion(
            [h.quatern_b, h.quatern_c, h.quatern_d].map(f64::from),
            [h.pixdim[1], h.pixdim[2], h.pixdim[3]].map(|p| f64::from(p).abs()),
            qfac,
            [h.quatern_x, h.quatern_y, h.quatern_z].map(f64::from),
        )
    } else {
        return None;
    };
    affine.is_valid().then_some(affine)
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

/// The `$n`-byte number of type `$ty` at the start of `$b`, in the file's byte order.
macro_rules! num {
    ($ty:ty, $n:expr, $b:expr, $little:expr) => {{
        let a: [u8; $n] = $b[..$n].try_into().expect("one element's bytes");
        if $little {
            <$ty>::from_le_bytes(a)
        } else {
            <$ty>::from_be_bytes(a)
        }
    }};
}

/// The element of integer datatype `$t` at the start of `$b`, `as $to`; `None` for a float
/// datatype.
macro_rules! integer {
    ($t:expr, $b:expr, $little:expr, $to:ty) => {
        match $t {
            NiftiType::Uint8 => Some($b[0] as $to),
            NiftiType::Int8 => Some($b[0] as i8 as $to),
            NiftiType::Int16 => Some(num!(i16, 2, $b, $little) as $to),
            NiftiType::Uint16 => Some(num!(u16, 2, $b, $little) as $to),
            NiftiType::Int32 => Some(num!(i32, 4, $b, $little) as $to),
            NiftiType::Uint32 => Some(num!(u32, 4, $b, $little) as $to),
            NiftiType::Int64 => Some(num!(i64, 8, $b, $little) as $to),
            NiftiType::Uint64 => Some(num!(u64, 8, $b, $little) as $to),
            _ => None,
        }
    };
}

/// Decodes one stored element as f64.
fn decode(t: NiftiType, little: bool, b: &[u8]) -> f64 {
    match t {
        NiftiType::Float32 => num!(f32, 4, b, little) as f64,
        NiftiType::Float64 => num!(f64, 8, b, little),
        _ => integer!(t, b, little, f64).expect("datatype checked in info_from_header"),
    }
}

/// Decodes one stored element of an integer datatype exactly; `None` for a float datatype.
fn decode_integer(t: NiftiType, little: bool, b: &[u8]) -> Option<i128> {
    integer!(t, b, little, i128)
}

/// The label one stored element holds, or why it is not one. Integer datatypes are taken
/// exactly (unless a scaling other than 1·x + 0 is set); a float, or a scaled value, must be a
/// whole non-negative number, and a float32 one at most 2^24, where float32 still tells every
/// integer from its neighbours.
fn label_of(
    t: NiftiType,
    little: bool,
    scaling: Option<(f64, f64)>,
    b: &[u8],
) -> Result<u32, String> {
    let too_large =
        |v: &dyn std::fmt::Display| format!("label {v} is above the largest label {MAX_LABEL}");
    if let (Some(v), None) = (decode_integer(t, little, b), scaling) {
        return if v < 0 {
            Err(format!("label {v} is negative"))
        } else if v > MAX_LABEL as i128 {
            Err(too_large(&v))
        } else {
            Ok(v as u32)
        };
    }
    let (slope, inter) = scaling.unwrap_or((1.0, 0.0));
    let v = decode(t, little, b) * slope + inter;
    if !(v.is_finite() && v.fract() == 0.0) {
        Err(format!("label value {v} is not a whole number"))
    } else if v < 0.0 {
        Err(format!("label {v} is negative"))
    } else if v > MAX_LABEL as f64 {
        Err(too_large(&v))
    } else if t == NiftiType::Float32 && v > F32_EXACT_INTEGERS {
        Err(format!(
            "float32 label {v} is above 2^24 = {F32_EXACT_INTEGERS}, where float32 cannot tell \
             neighbouring integers apart (store labels as an integer datatype)"
        ))
    } else {
        Ok(v as u32)
    }
}

/// Where the voxel bytes start: `vox_offset` of the file itself (magic `n+1`, never inside the
/// header and its extender, so at least 352), or of the separate image file (magic `ni1`).
fn data_offset(path: &Path, h: &NiftiHeader) -> Result<u64, VolumeError> {
    let v = h.vox_offset;
    if !(v.is_finite() && v >= 0.0 && v.fract() == 0.0) {
        return Err(VolumeError::Format {
            path: path.to_path_buf(),
            format: "NIfTI-1",
            message: format!("vox_offset = {v} is not a whole, non-negative number of bytes"),
        });
    }
    Ok(if &h.magic == b"n+1\0" {
        (v as u64).max(HEADER_BYTES + 4)
    } else {
        v as u64
    })
}

/// The image file of a `.hdr` (magic `ni1`): beside it, `.img.gz` or else `.img`.
fn image_file(path: &Path) -> Result<PathBuf, VolumeError> {
    let mut base = path.to_path_buf();
    if is_gz(&base) {
        base.set_extension("");
    }
    let candidates = [base.with_extension("img.gz"), base.with_extension("img")];
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or_else(|| {
            read_error(
                path,
                format!(
                    "the header (magic \"ni1\") keeps the voxels in a separate file, but \
                     neither {} nor {} exists",
                    candidates[0].display(),
                    candidates[1].display()
                ),
            )
        })
}

/// Reads the `need` voxel bytes at byte `offset` of `file`, whose first `consumed` bytes were
/// already read from `stream`; a gzip stream is then read to its end so its CRC is checked.
fn read_voxels(
    file: &Path,
    stream: &mut dyn Read,
    consumed: u64,
    offset: u64,
    need: u64,
) -> Result<Vec<u8>, VolumeError> {
    let gz = is_gz(file);
    let on_disk = std::fs::metadata(file)
        .map_err(|e| read_error(file, e))?
        .len();
    let end = offset.saturating_add(need);
    if !gz && on_disk < end {
        return Err(read_error(
            file,
            format!("file is truncated: {on_disk} bytes, the header needs {end}"),
        ));
    }
    let broken = |e: std::io::Error| {
        read_error(
            file,
            if gz {
                format!("gzip stream is corrupt or truncated: {e}")
            } else {
                e.to_string()
            },
        )
    };
    let skip = offset.saturating_sub(consumed);
    let skipped = std::io::copy(&mut stream.take(skip), &mut std::io::sink()).map_err(broken)?;
    // A small .gz cannot hold what a damaged header claims: reserve no more than it can.
    let reserve = if gz {
        need.min(on_disk.saturating_mul(MAX_DEFLATE_RATIO))
    } else {
        need
    };
    let mut bytes = Vec::new();
    bytes
        .try_reserve_exact(reserve as usize)
        .map_err(|e| read_error(file, e))?;
    if skipped == skip {
        stream.take(need).read_to_end(&mut bytes).map_err(broken)?;
    }
    if (bytes.len() as u64) < need {
        return Err(read_error(
            file,
            format!(
                "voxel data is truncated: {} of {need} bytes{}",
                bytes.len(),
                if gz {
                    " (the gzip stream ends early)"
                } else {
                    ""
                }
            ),
        ));
    }
    if gz {
        std::io::copy(stream, &mut std::io::sink()).map_err(broken)?;
    }
    Ok(bytes)
}

/// A NIfTI file's header facts and its voxel bytes as stored (channel-major).
struct Stored {
    info: NiftiInfo,
    little: bool,
    bytes: Vec<u8>,
}

/// Reads the header, lets `check` refuse it, checks that the voxels (and a 4-byte value per
/// element decoded from them) fit in memory, and reads the voxel bytes.
fn read_stored(
    path: &Path,
    check: impl FnOnce(&NiftiInfo) -> Result<(), VolumeError>,
) -> Result<Stored, VolumeError> {
    let mut stream = open_stream(path)?;
    let header = parse_header(path, &mut *stream)?;
    let info = info_from_header(path, &header)?;
    check(&info)?;
    let n = info.dims.iter().map(|&d| d as u128).product::<u128>();
    let count = n.checked_mul(info.channels as u128);
    let elem = element_size(info.datatype).expect("checked") as u128;
    // The raw bytes and the decoded copy coexist briefly.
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
    let need = (count.expect("checked by check_allocation") * elem) as u64;
    let offset = data_offset(path, &header)?;
    let bytes = if &header.magic == b"n+1\0" {
        read_voxels(path, &mut *stream, HEADER_BYTES, offset, need)?
    } else {
        drop(stream);
        let image = image_file(path)?;
        read_voxels(&image, &mut *open_stream(&image)?, 0, offset, need)?
    };
    Ok(Stored {
        info,
        little: header.endianness == Endianness::Little,
        bytes,
    })
}

/// Voxel data of a NIfTI file as voxel-major f32 values with the scaling applied, plus its
/// header facts.
struct Decoded {
    info: NiftiInfo,
    /// N × D, voxel-major.
    values: Vec<f32>,
}

fn read_decoded(path: &Path) -> Result<Decoded, VolumeError> {
    let Stored {
        info,
        little,
        bytes: raw,
    } = read_stored(path, |_| Ok(()))?;
    let d = info.channels;
    let elem = element_size(info.datatype).expect("checked");
    let count = raw.len() / elem;
    let n = count / d;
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
    Ok(Volume::new(
        info.dims,
        info.spacing,
        info.spacing_unit,
        names,
        attributes,
        None,
    )?
    .with_affine(info.affine))
}

/// Reads a 3D NIfTI file of integer labels, one per voxel, each in `0..=MAX_LABEL`. Integer
/// datatypes are decoded exactly, never through f32; a float file is accepted only when every
/// value is a whole number that its type represents exactly (float32: up to 2^24).
pub fn read_labels(path: &Path) -> Result<(NiftiInfo, Vec<u32>), VolumeError> {
    let Stored {
        info,
        little,
        bytes,
    } = read_stored(path, |info| {
        if info.channels != 1 {
            return Err(VolumeError::ShapeMismatch(format!(
                "{}: a label file must be 3D, it has {} channels",
                path.display(),
                info.channels
            )));
        }
        Ok(())
    })?;
    let elem = element_size(info.datatype).expect("checked");
    // 1·x + 0 is no scaling: integer labels stay exact.
    let scaling = info.scaling.filter(|&s| s != (1.0, 0.0));
    let [nx, ny, _] = info.dims;
    let labels = bytes
        .chunks_exact(elem)
        .enumerate()
        .map(|(i, b)| {
            label_of(info.datatype, little, scaling, b).map_err(|why| VolumeError::Format {
                path: path.to_path_buf(),
                format: "label",
                message: format!(
                    "voxel ({}, {}, {}): {why}",
                    i % nx,
                    i / nx % ny,
                    i / (nx * ny)
                ),
            })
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
    // The sform alone places the grid (nibabel and ITK read it when the qform's code is 0).
    let a = volume.affine();
    h.sform_code = 2;
    h.qform_code = 0;
    [h.srow_x, h.srow_y, h.srow_z] = a.rows.map(|r| r.map(|v| v as f32));
    h
}

/// Writes to a temporary name of its own beside `path` and renames it into place, so that a
/// failed write never leaves a half-written file under the final name and two writers of one
/// output never share a temporary file.
fn write_atomically(
    path: &Path,
    write: impl FnOnce(&Path) -> nifti::Result<()>,
) -> Result<(), VolumeError> {
    // A single-file name: the writer picks a .hdr/.img pair by the name.
    let tmp = super::temporary_path(path, if is_gz(path) { ".nii.gz" } else { ".nii" });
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
    // A masked volume is written on its whole grid, zero outside the mask.
    let on_grid: Vec<f32>;
    let data = match volume.row_table() {
        None => volume.attributes_slice(),
        Some(rows) => {
            let all = volume.attributes_slice();
            on_grid = rows
                .iter()
                .flat_map(|&r| {
                    let at = r as usize * d;
                    let row = all.get(at..at + d);
                    (0..d).map(move |c| row.map_or(0.0, |row| row[c]))
                })
                .collect();
            &on_grid
        }
    };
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

/// Writes per-voxel labels (one per modelled voxel) as a 3D NIfTI (uint8 when they fit, else
/// int32), 0 outside a mask.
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
    let on_grid = volume.scatter(labels, 0);
    let labels = &on_grid[..];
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
