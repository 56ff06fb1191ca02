use std::path::PathBuf;

/// Everything that can go wrong while reading, checking or writing a volume.
#[derive(Debug, thiserror::Error)]
pub enum VolumeError {
    /// The file does not exist or cannot be opened.
    #[error("cannot open {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// Reading or writing failed part-way (includes truncated and corrupt gzip streams).
    #[error("cannot read {path}: {message}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Writing an output file failed.
    #[error("cannot write {path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The file is not in the format its name or contents claim.
    #[error("{path} is not a valid {format} file: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// The expected format.
        format: &'static str,
        /// Why it was rejected.
        message: String,
    },
    /// A grid dimension is zero.
    #[error("the grid {dims:?} has a zero-sized dimension; every dimension must be at least 1")]
    ZeroSizedDims {
        /// The offending dims.
        dims: [usize; 3],
    },
    /// The data would need more memory than this machine has.
    #[error(
        "{what} would need {needed} of memory but only {available} is available; \
         refusing to allocate (use a smaller volume or a machine with more memory)"
    )]
    TooLarge {
        /// What was to be allocated.
        what: String,
        /// Bytes needed, formatted.
        needed: String,
        /// Bytes available, formatted.
        available: String,
    },
    /// Shapes that must agree do not (channel grids, label counts, channel names).
    #[error("shape mismatch: {0}")]
    ShapeMismatch(String),
    /// Voxel spacing must be positive and finite.
    #[error("voxel spacing {spacing:?} is invalid: every spacing must be positive and finite")]
    InvalidSpacing {
        /// The offending spacing.
        spacing: [f32; 3],
    },
    /// NaN or infinite attribute values.
    #[error(
        "{count} voxel value(s) in {what} are NaN or infinite; \
         pass --replace-non-finite to replace them with 0"
    )]
    NonFinite {
        /// How many values.
        count: usize,
        /// Where they were found.
        what: String,
    },
    /// A datatype this tool does not read.
    #[error("{path}: unsupported NIfTI datatype {datatype}")]
    UnsupportedDatatype {
        /// The file.
        path: PathBuf,
        /// The datatype, as NIfTI names it.
        datatype: String,
    },
    /// An invalid parameter (e.g. phantom size).
    #[error("{0}")]
    InvalidParameter(String),
}
