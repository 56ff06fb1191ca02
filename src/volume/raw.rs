//! Raw little-endian voxel files described by a small JSON sidecar, for data that is not
//! NIfTI. The sidecar (`volume.json` beside `volume.raw`):
//!
//! ```json
//! { "dims": [194, 175, 175], "dtype": "uint16", "channels": 26,
//!   "spacing": [1.0, 1.0, 2.0], "spacing_unit": "um",
//!   "channel_names": ["CD3", "CD20", "..."],
//!   "layout": "interleaved", "file": "volume.raw" }
//! ```
//!
//! `layout` is `interleaved` (the D values of a voxel are adjacent, as in an N×D array) or
//! `planar` (one whole grid per channel, as in a 4D NIfTI). Only `dims` and `dtype` are
//! required: `channels` defaults to 1, `spacing` to 1, `layout` to interleaved, `file` to the
//! sidecar's name with `.raw`, and channel names to `channel_0`, `channel_1`, ...

use super::{check_allocation, SpacingUnit, Volume, VolumeError};
use ndarray::Array2;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::io::Read;
use std::path::{Path, PathBuf};

/// Element types a raw file may hold (all little-endian).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RawDtype {
    /// unsigned 8-bit
    Uint8,
    /// signed 8-bit
    Int8,
    /// unsigned 16-bit
    Uint16,
    /// signed 16-bit
    Int16,
    /// unsigned 32-bit
    Uint32,
    /// signed 32-bit
    Int32,
    /// IEEE 32-bit float
    Float32,
    /// IEEE 64-bit float
    Float64,
}

impl RawDtype {
    fn size(self) -> usize {
        match self {
            Self::Uint8 | Self::Int8 => 1,
            Self::Uint16 | Self::Int16 => 2,
            Self::Uint32 | Self::Int32 | Self::Float32 => 4,
            Self::Float64 => 8,
        }
    }

    fn decode(self, b: &[u8]) -> f32 {
        match self {
            Self::Uint8 => b[0] as f32,
            Self::Int8 => b[0] as i8 as f32,
            Self::Uint16 => u16::from_le_bytes([b[0], b[1]]) as f32,
            Self::Int16 => i16::from_le_bytes([b[0], b[1]]) as f32,
            Self::Uint32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
            Self::Int32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
            Self::Float32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            Self::Float64 => {
                f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32
            }
        }
    }
}

/// Order of the values in a raw file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RawLayout {
    /// Voxel-major: the channels of one voxel are adjacent.
    #[default]
    Interleaved,
    /// Channel-major: one full grid per channel.
    Planar,
}

fn one() -> usize {
    1
}

fn unit_spacing() -> [f32; 3] {
    [1.0; 3]
}

/// The JSON sidecar of a raw file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSidecar {
    /// Grid (X, Y, Z), x fastest.
    pub dims: [usize; 3],
    /// Element type.
    pub dtype: RawDtype,
    /// Attributes per voxel.
    #[serde(default = "one")]
    pub channels: usize,
    /// Voxel spacing.
    #[serde(default = "unit_spacing")]
    pub spacing: [f32; 3],
    /// Unit of the spacing.
    #[serde(default)]
    pub spacing_unit: SpacingUnit,
    /// One name per channel.
    #[serde(default)]
    pub channel_names: Option<Vec<String>>,
    /// Value order.
    #[serde(default)]
    pub layout: RawLayout,
    /// The data file, relative to the sidecar.
    #[serde(default)]
    pub file: Option<PathBuf>,
}

/// The sidecar and data paths for a DATA argument naming either the `.json` or the `.raw`.
pub fn sidecar_paths(path: &Path) -> (PathBuf, Option<PathBuf>) {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
    {
        (path.to_path_buf(), None)
    } else {
        (path.with_extension("json"), Some(path.to_path_buf()))
    }
}

/// Reads a raw volume given its sidecar or its data file.
pub fn read_volume(path: &Path, replace_non_finite: bool) -> Result<Volume, VolumeError> {
    let (sidecar_path, data_hint) = sidecar_paths(path);
    let mut text = String::new();
    super::open_regular(&sidecar_path)?
        .read_to_string(&mut text)
        .map_err(|e| VolumeError::Read {
            path: sidecar_path.clone(),
            message: e.to_string(),
        })?;
    let sidecar: RawSidecar = serde_json::from_str(&text).map_err(|e| VolumeError::Format {
        path: sidecar_path.clone(),
        format: "raw-volume sidecar JSON",
        message: e.to_string(),
    })?;
    let data_path = data_hint.unwrap_or_else(|| match &sidecar.file {
        Some(f) => sidecar_path.parent().unwrap_or(Path::new(".")).join(f),
        None => sidecar_path.with_extension("raw"),
    });
    if sidecar.dims.contains(&0) {
        return Err(VolumeError::ZeroSizedDims { dims: sidecar.dims });
    }
    if sidecar.channels == 0 {
        return Err(VolumeError::InvalidParameter(format!(
            "{}: channels must be at least 1",
            sidecar_path.display()
        )));
    }
    // The same rule as for a NIfTI header's pixdim, and said the same way.
    if let Some((_, problem)) = super::spacing_problem(sidecar.spacing) {
        return Err(VolumeError::Format {
            path: sidecar_path.clone(),
            format: "raw-volume sidecar JSON",
            message: format!("\"spacing\": {problem}"),
        });
    }
    // Checked: three usize sides and the channel count can overflow even u128.
    let count = sidecar
        .dims
        .iter()
        .chain(std::iter::once(&sidecar.channels))
        .try_fold(1u128, |n, &d| n.checked_mul(d as u128));
    let elem = sidecar.dtype.size();
    check_allocation(
        &format!(
            "{} ({:?} × {:?})",
            data_path.display(),
            sidecar.dims,
            sidecar.channels
        ),
        count.and_then(|c| c.checked_mul(elem as u128 + 4)),
    )?;
    let count = count.expect("checked") as usize;
    let mut file = super::open_regular(&data_path)?;
    let have = file.metadata().map(|m| m.len()).unwrap_or(0);
    let need = (count * elem) as u64;
    if have != need {
        return Err(VolumeError::Read {
            path: data_path,
            message: format!(
                "file has {have} bytes but the sidecar's dims × channels × {:?} need {need}{}",
                sidecar.dtype,
                if have < need { " (truncated?)" } else { "" }
            ),
        });
    }
    let mut bytes = Vec::with_capacity(count * elem);
    file.read_to_end(&mut bytes)
        .map_err(|e| VolumeError::Read {
            path: data_path.clone(),
            message: e.to_string(),
        })?;
    let n = count / sidecar.channels;
    let d = sidecar.channels;
    let mut values = vec![0f32; count];
    let dtype = sidecar.dtype;
    match sidecar.layout {
        RawLayout::Interleaved => values
            .par_iter_mut()
            .zip(bytes.par_chunks_exact(elem))
            .for_each(|(v, b)| *v = dtype.decode(b)),
        RawLayout::Planar => values.par_chunks_mut(d).enumerate().for_each(|(i, row)| {
            for (c, v) in row.iter_mut().enumerate() {
                let at = (c * n + i) * elem;
                *v = dtype.decode(&bytes[at..at + elem]);
            }
        }),
    }
    super::handle_non_finite(&mut values, replace_non_finite, &data_path)?;
    let names = sidecar
        .channel_names
        .clone()
        .unwrap_or_else(|| (0..d).map(|c| format!("channel_{c}")).collect());
    let attributes = Array2::from_shape_vec((n, d), values).expect("N×D by construction");
    Volume::new(
        sidecar.dims,
        sidecar.spacing,
        sidecar.spacing_unit,
        names,
        attributes,
        None,
    )
}
