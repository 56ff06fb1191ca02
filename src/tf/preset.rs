//! Transfer-function presets: pretty-printed JSON a person can read and edit.
//!
//! ```json
//! {
//!   "version": 1,
//!   "name": "tissue",
//!   "widgets": [
//!     { "kind": "rectangle", "min": [-10.0, -5.0], "max": [3.0, 4.0],
//!       "colour": [1.0, 0.2, 0.2], "opacity": 0.3 },
//!     { "kind": "ellipse", "centre": [5.0, 5.0], "radii": [2.0, 1.0],
//!       "rotation_degrees": 30.0, "colour": [0.2, 0.8, 0.2], "opacity": 0.8 },
//!     { "kind": "lasso", "points": [[0, 0], [4, 0], [2, 3]],
//!       "colour": [0.2, 0.2, 1.0], "opacity": 1.0 }
//!   ]
//! }
//! ```
//!
//! Widgets are listed bottom first. The version is read before anything else, so a file from a
//! newer format is refused as such rather than as malformed.

use super::{TfError, TransferFunction, Widget};
use std::path::Path;

/// The preset format version this build reads and writes.
pub const PRESET_VERSION: u32 = 1;

/// A transfer function with its name, as stored in a preset file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Preset {
    /// Format version, [`PRESET_VERSION`].
    pub version: u32,
    /// Free-text name shown to the person.
    #[serde(default)]
    pub name: String,
    /// Widgets, bottom first.
    pub widgets: Vec<Widget>,
    /// The level whose embedding the widgets were painted on, when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level: Option<usize>,
    /// The checksum of the data it was painted on, when known
    /// (`pipeline::session::dataset_checksum`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset: Option<String>,
}

impl Preset {
    /// A preset of `tf` called `name`, at the current version.
    pub fn new(name: impl Into<String>, tf: &TransferFunction) -> Self {
        Self {
            version: PRESET_VERSION,
            name: name.into(),
            widgets: tf.widgets.clone(),
            level: None,
            dataset: None,
        }
    }

    /// The preset, recording that it was painted on `level` of the data with checksum
    /// `dataset`.
    pub fn painted_on(mut self, level: usize, dataset: impl Into<String>) -> Self {
        self.level = Some(level);
        self.dataset = Some(dataset.into());
        self
    }

    /// Why the preset may not fit `level` of the data with checksum `dataset`: widgets lie
    /// in one level's embedding coordinates, which another level or dataset does not share.
    /// `None` when it was painted there, or says nothing of where it was painted.
    pub fn origin_warning(&self, level: usize, dataset: &str) -> Option<String> {
        let mut why = Vec::new();
        if let Some(l) = self.level.filter(|&l| l != level) {
            why.push(format!("painted on level {l}, applied to level {level}"));
        }
        if let Some(d) = self.dataset.as_deref().filter(|&d| d != dataset) {
            why.push(format!(
                "painted on other data (checksum {d}, here {dataset})"
            ));
        }
        (!why.is_empty()).then(|| {
            format!(
                "the preset was {}: its widgets may not cover what they covered there",
                why.join(" and ")
            )
        })
    }

    /// The preset's transfer function.
    pub fn transfer_function(&self) -> TransferFunction {
        TransferFunction::new(self.widgets.clone())
    }

    /// Parses and validates a preset from JSON text; `origin` names it in errors.
    pub fn from_json(text: &str, origin: &str) -> Result<Self, TfError> {
        let malformed = |source| TfError::Malformed {
            origin: origin.to_string(),
            source,
        };
        let value: serde_json::Value = serde_json::from_str(text).map_err(malformed)?;
        let version = value
            .get("version")
            .and_then(serde_json::Value::as_u64)
            .ok_or_else(|| TfError::MissingVersion {
                origin: origin.to_string(),
            })?;
        if version != PRESET_VERSION as u64 {
            return Err(TfError::UnsupportedVersion {
                origin: origin.to_string(),
                found: version,
                supported: PRESET_VERSION,
            });
        }
        let preset: Preset = serde_json::from_value(value).map_err(malformed)?;
        preset.transfer_function().validate()?;
        Ok(preset)
    }

    /// Pretty-printed JSON (validated first, so a written preset always reads back).
    pub fn to_json(&self) -> Result<String, TfError> {
        self.transfer_function().validate()?;
        serde_json::to_string_pretty(self).map_err(|source| TfError::Malformed {
            origin: "<string>".into(),
            source,
        })
    }

    /// Reads a preset file.
    pub fn load(path: &Path) -> Result<Self, TfError> {
        let text = std::fs::read_to_string(path).map_err(|source| TfError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// Writes the preset to `path` as pretty JSON with a trailing newline.
    pub fn save(&self, path: &Path) -> Result<(), TfError> {
        let mut text = self.to_json()?;
        text.push('\n');
        std::fs::write(path, text).map_err(|source| TfError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}
