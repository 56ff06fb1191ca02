//! Why a level map or NN backend could not be built.

/// Errors of the mapping layer.
#[derive(Debug, thiserror::Error)]
pub enum MappingError {
    /// A level needs at least one landmark.
    #[error("the level has no landmarks")]
    NoLandmarks,
    /// Two inputs that must agree in length do not.
    #[error("{what}: expected {expected}, found {found}")]
    LengthMismatch {
        /// What was being matched.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Length given.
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
    /// The chosen level does not exist.
    #[error("level {level} does not exist (the hierarchy has levels 1..={levels})")]
    NoSuchLevel {
        /// The level asked for.
        level: usize,
        /// Levels the hierarchy has.
        levels: usize,
    },
    /// A backend parameter is out of its range.
    #[error("{name} = {value} is out of range ({allowed})")]
    BadParameter {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: usize,
        /// What is allowed.
        allowed: &'static str,
    },
    /// Maps built for 2D-position mode only were asked for what only the full maps hold.
    #[error(
        "these level maps hold only what 2D-position mode needs; the searched backends need \
         the full maps"
    )]
    PositionsOnly,
    /// A table would hold more entries than memory and its 32-bit offsets allow.
    #[error(
        "{what}: {entries} entries, more than the {limit} that memory and 32-bit offsets allow"
    )]
    TableTooLarge {
        /// The table.
        what: &'static str,
        /// Entries it would hold.
        entries: usize,
        /// Most it can hold.
        limit: usize,
    },
    /// Cell-exact sets given from outside (a store) are malformed.
    #[error("{0}")]
    BadCellSets(String),
    /// The nearest-neighbour library failed (its own message).
    #[error("{0}")]
    Index(String),
}
