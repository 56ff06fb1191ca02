//! Why a transfer function, preset or raster could not be made.

use std::path::PathBuf;

/// Errors of the transfer-function layer.
#[derive(Debug, thiserror::Error)]
pub enum TfError {
    /// A preset file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The preset is not valid JSON or does not have the preset's shape.
    #[error("{origin}: not a valid transfer-function preset: {source}")]
    Malformed {
        /// The file, or `<string>`.
        origin: String,
        /// What serde_json says.
        source: serde_json::Error,
    },
    /// The preset has no `version` field (or it is not a whole number).
    #[error("{origin}: the preset has no numeric \"version\" field")]
    MissingVersion {
        /// The file, or `<string>`.
        origin: String,
    },
    /// The preset was written by a format version this build cannot read.
    #[error(
        "{origin}: preset version {found} is not supported (this build reads version {supported})"
    )]
    UnsupportedVersion {
        /// The file, or `<string>`.
        origin: String,
        /// The version in the file.
        found: u64,
        /// The version this build reads and writes.
        supported: u32,
    },
    /// A widget has a NaN or infinite value.
    #[error("widget {widget}: {field} must be finite")]
    NonFinite {
        /// Index of the widget, bottom first.
        widget: usize,
        /// Which field.
        field: &'static str,
    },
    /// A widget's value lies outside its allowed range (colour and opacity in [0, 1], radii ≥ 0).
    #[error("widget {widget}: {field} = {value} is out of range")]
    OutOfRange {
        /// Index of the widget, bottom first.
        widget: usize,
        /// Which field.
        field: &'static str,
        /// The value.
        value: f32,
    },
    /// Two inputs that must have one entry per landmark (or voxel) do not.
    #[error("{what}: expected {expected} entries, found {found}")]
    LengthMismatch {
        /// What was being matched.
        what: &'static str,
        /// Entries expected.
        expected: usize,
        /// Entries given.
        found: usize,
    },
    /// An index points past the end of what it indexes.
    #[error("{what}: index {index} out of range (length {len})")]
    IndexOutOfRange {
        /// What was being indexed.
        what: &'static str,
        /// The index.
        index: usize,
        /// The length of the indexed list.
        len: usize,
    },
    /// The embedding is empty or has non-finite positions, so it has no bounding box.
    #[error("the embedding has no finite bounding box ({0})")]
    NoBounds(&'static str),
    /// A raster side is zero or so large that the raster would not fit in memory.
    #[error("raster size {width}×{height} is not usable (each side must be 1..={max})")]
    RasterSize {
        /// Width asked for.
        width: usize,
        /// Height asked for.
        height: usize,
        /// Largest allowed side.
        max: usize,
    },
}
