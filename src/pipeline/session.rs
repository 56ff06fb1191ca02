//! Viewer sessions: everything a person set in the viewer, as JSON they can keep beside their
//! data and open again (`hsne-volume view DATA --session FILE`).
//!
//! ```json
//! {
//!   "version": 1,
//!   "dataset": { "checksum": "1c2d…", "dims": [48, 48, 48], "channels": 8, "voxels": 110592 },
//!   "mode": "position", "level": 2, "channel": 0,
//!   "camera": { "focus": [24, 24, 24], "yaw": 0.6, "pitch": 0.45, "radius": 108 },
//!   "tf": { "home": 2, "widgets": [ … ] },
//!   "drill": [ { "from": 2, "selected": [3, 17, …], "widgets_above": [ … ] } ],
//!   "clip": { "lo": [0, 0, 0], "hi": [48, 24, 48] },
//!   "step": 0.5, "early_termination": 0.99,
//!   "search": { "beam": 8, "uniform_shortcut": true, "ray_candidate": true }
//! }
//! ```
//!
//! The drill-down stack is stored as the selections that opened it, and replayed on load: a
//! drill-down's embedding is deterministic, so the same views come back. The dataset's
//! checksum says whether a session (or a TF preset) was made on the data it is opened with.

use crate::mapping::CellParams;
use crate::render::cpu::ClipBox;
use crate::tf::Widget;
use crate::volume::Volume;
use std::path::{Path, PathBuf};

/// The session format version this build reads and writes.
pub const SESSION_VERSION: u32 = 1;

/// Why a session file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The file cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a session.
    #[error("{path} is not a viewer session: {source}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// The file is a session of another format version.
    #[error("{path} is a session of format version {found}; this build reads version {supported}")]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// Its version.
        found: u64,
        /// What this build reads.
        supported: u32,
    },
    /// A value in it is out of range.
    #[error("{path}: {why}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
}

/// Which data a session or preset was made on.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DatasetId {
    /// [`dataset_checksum`] of the volume as the viewer held it.
    pub checksum: String,
    /// Voxels per axis.
    pub dims: [usize; 3],
    /// Channels.
    pub channels: usize,
    /// Modelled voxels (the foreground of a masked volume).
    pub voxels: usize,
}

impl DatasetId {
    /// The id of `volume`.
    pub fn of(volume: &Volume) -> Self {
        Self {
            checksum: dataset_checksum(volume),
            dims: volume.dims(),
            channels: volume.channel_count(),
            voxels: volume.voxel_count(),
        }
    }
}

/// The orbit camera: the point it circles, its angles (radians) and its distance.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OrbitCamera {
    /// The point looked at (world units).
    pub focus: [f32; 3],
    /// Rotation around the vertical axis.
    pub yaw: f32,
    /// Elevation.
    pub pitch: f32,
    /// Distance from the focus.
    pub radius: f32,
}

/// The widgets and their home level.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct SessionTf {
    /// The level the widgets are painted on (`None`: no TF painted, every level shows its
    /// default colours).
    pub home: Option<usize>,
    /// The widgets of the view shown, bottom first.
    pub widgets: Vec<Widget>,
    /// Colours under the widgets that came from elsewhere (a TF painted on another level, edits
    /// carried up from a drill-down), by level.
    #[serde(default)]
    pub carried: Vec<CarriedColours>,
}

/// One level's carried colours, one RGBA per landmark.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CarriedColours {
    /// The level.
    pub level: usize,
    /// Its landmarks' RGBA.
    pub colours: Vec<crate::tf::Rgba>,
}

/// One drill-down of the stack, outermost first.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SessionDrill {
    /// The level it was opened from.
    pub from: usize,
    /// The landmarks of `from` it was opened on.
    pub selected: Vec<u32>,
    /// The widgets of the view above when it was opened (they colour what is drilled into).
    pub widgets_above: Vec<Widget>,
}

/// Everything the viewer restores.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Session {
    /// [`SESSION_VERSION`].
    pub version: u32,
    /// The data it was made on.
    pub dataset: DatasetId,
    /// `channel`, `full` or `position`.
    pub mode: String,
    /// The level shown (1 = finest); with drill-downs, the level the first one opens from.
    pub level: usize,
    /// The channel of the preview.
    pub channel: usize,
    /// The orbit camera (`None`: a fixed `--camera-orbit` camera, which the command line sets).
    pub camera: Option<OrbitCamera>,
    /// The transfer function.
    pub tf: SessionTf,
    /// The drill-down stack, outermost first.
    #[serde(default)]
    pub drill: Vec<SessionDrill>,
    /// The clip box.
    #[serde(default)]
    pub clip: Option<ClipBox>,
    /// Ray step in voxels.
    pub step: f32,
    /// Early termination.
    pub early_termination: f32,
    /// The GPU's cell-search settings.
    pub search: CellParams,
}

impl Session {
    /// Reads and checks a session file.
    pub fn load(path: &Path) -> Result<Self, SessionError> {
        let text = std::fs::read_to_string(path).map_err(|source| SessionError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let malformed = |source| SessionError::Malformed {
            path: path.to_path_buf(),
            source,
        };
        let value: serde_json::Value = serde_json::from_str(&text).map_err(malformed)?;
        let found = value
            .get("version")
            .and_then(serde_json::Value::as_u64)
            .unwrap_or(0);
        if found != SESSION_VERSION as u64 {
            return Err(SessionError::UnsupportedVersion {
                path: path.to_path_buf(),
                found,
                supported: SESSION_VERSION,
            });
        }
        let session: Session = serde_json::from_value(value).map_err(malformed)?;
        session.check().map_err(|why| SessionError::Invalid {
            path: path.to_path_buf(),
            why,
        })?;
        Ok(session)
    }

    /// Writes the session as pretty JSON, atomically (a crash leaves the old file).
    pub fn save(&self, path: &Path) -> Result<(), SessionError> {
        let io = |source| SessionError::Io {
            path: path.to_path_buf(),
            source,
        };
        let text =
            serde_json::to_string_pretty(self).map_err(|source| SessionError::Malformed {
                path: path.to_path_buf(),
                source,
            })?;
        let tmp = path.with_extension("json.partial");
        std::fs::write(&tmp, text + "\n").map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    /// Values a viewer cannot show.
    fn check(&self) -> Result<(), String> {
        if !["channel", "full", "position"].contains(&self.mode.as_str()) {
            return Err(format!(
                "unknown mode `{}` (channel, full, position)",
                self.mode
            ));
        }
        if self.level == 0 {
            return Err("level 0 is not a landmark level (1 is the finest)".into());
        }
        if !(self.step.is_finite() && self.step >= crate::render::cpu::MIN_STEP) {
            return Err(format!("step {} is not a usable ray step", self.step));
        }
        if !(self.early_termination > 0.0 && self.early_termination <= 1.0) {
            return Err("early_termination must lie in (0, 1]".into());
        }
        if let Some(c) = &self.camera {
            let finite = c.focus.iter().chain([&c.yaw, &c.pitch, &c.radius]);
            if !finite.into_iter().all(|v| v.is_finite()) || c.radius <= 0.0 {
                return Err("the camera's focus, angles and radius must be finite".into());
            }
        }
        let tfs =
            std::iter::once(&self.tf.widgets).chain(self.drill.iter().map(|d| &d.widgets_above));
        for widgets in tfs {
            crate::tf::TransferFunction::new(widgets.clone())
                .validate()
                .map_err(|e| e.to_string())?;
        }
        for d in &self.drill {
            if d.from < 2 {
                return Err(format!(
                    "a drill-down from level {} has no level below",
                    d.from
                ));
            }
        }
        Ok(())
    }

    /// Why this session may not fit `volume`: `None` when it was made on the same data.
    pub fn dataset_warning(&self, volume: &Volume) -> Option<String> {
        let here = DatasetId::of(volume);
        (here != self.dataset).then(|| {
            format!(
                "this session was saved on other data ({}×{}×{}, {} channels, checksum {}); \
                 here: {}×{}×{}, {} channels, checksum {}",
                self.dataset.dims[0],
                self.dataset.dims[1],
                self.dataset.dims[2],
                self.dataset.channels,
                self.dataset.checksum,
                here.dims[0],
                here.dims[1],
                here.dims[2],
                here.channels,
                here.checksum
            )
        })
    }
}

/// A checksum of the data as the viewer holds it (normalised attributes, grid, mask): two
/// volumes with the same checksum give the same hierarchy.
pub fn dataset_checksum(volume: &Volume) -> String {
    let mut data = crc32fast::Hasher::new();
    data.update(bytemuck::cast_slice(volume.attributes_slice()));
    let mut shape = crc32fast::Hasher::new();
    for d in volume.dims() {
        shape.update(&(d as u64).to_le_bytes());
    }
    shape.update(&(volume.channel_count() as u64).to_le_bytes());
    if let Some(f) = volume.foreground() {
        shape.update(bytemuck::cast_slice(f.voxels()));
    }
    format!("{:08x}{:08x}", data.finalize(), shape.finalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tf::Shape;
    use crate::volume::phantom::{generate, PhantomParams};

    fn session(volume: &Volume) -> Session {
        Session {
            version: SESSION_VERSION,
            dataset: DatasetId::of(volume),
            mode: "position".into(),
            level: 2,
            channel: 1,
            camera: Some(OrbitCamera {
                focus: [4.0, 4.0, 4.0],
                yaw: 0.3,
                pitch: -0.2,
                radius: 20.0,
            }),
            tf: SessionTf {
                home: Some(2),
                widgets: vec![Widget::new(
                    Shape::Rectangle {
                        min: [0.0, 0.0],
                        max: [1.0, 2.0],
                    },
                    [1.0, 0.0, 0.0],
                    0.5,
                )],
                carried: vec![CarriedColours {
                    level: 3,
                    colours: vec![[0.1, 0.2, 0.3, 0.4]; 5],
                }],
            },
            drill: vec![SessionDrill {
                from: 3,
                selected: vec![1, 4, 9],
                widgets_above: Vec::new(),
            }],
            clip: Some(ClipBox {
                lo: [0, 1, 2],
                hi: [8, 7, 6],
            }),
            step: 0.5,
            early_termination: 0.99,
            search: CellParams::default(),
        }
    }

    /// A fresh folder under the system's temporary folder.
    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hsne-session-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn phantom(seed: u64) -> Volume {
        generate(&PhantomParams {
            dims: [8, 8, 8],
            channels: 3,
            seed,
        })
        .unwrap()
    }

    #[test]
    fn sessions_round_trip_and_name_the_data_they_were_made_on() {
        let dir = scratch("round-trip");
        let path = dir.join("s.json");
        let (a, b) = (phantom(1), phantom(2));
        let s = session(&a);
        s.save(&path).unwrap();
        assert_eq!(Session::load(&path).unwrap(), s);
        assert_eq!(s.dataset_warning(&a), None);
        let w = s.dataset_warning(&b).expect("other data is noticed");
        assert!(w.contains("other data"), "{w}");
        assert_eq!(dataset_checksum(&a), dataset_checksum(&phantom(1)));
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn bad_session_files_are_refused_with_their_reason() {
        let dir = scratch("bad");
        let path = dir.join("s.json");
        let s = session(&phantom(1));
        let write = |v: serde_json::Value| std::fs::write(&path, v.to_string()).unwrap();
        let mut v = serde_json::to_value(&s).unwrap();
        v["version"] = 7.into();
        write(v);
        assert!(matches!(
            Session::load(&path),
            Err(SessionError::UnsupportedVersion { found: 7, .. })
        ));
        for (field, value, needle) in [
            ("mode", serde_json::json!("sideways"), "sideways"),
            ("level", serde_json::json!(0), "level 0"),
            ("step", serde_json::json!(0.0), "step"),
            (
                "early_termination",
                serde_json::json!(2.0),
                "early_termination",
            ),
        ] {
            let mut v = serde_json::to_value(&s).unwrap();
            v[field] = value;
            write(v);
            let e = Session::load(&path).unwrap_err().to_string();
            assert!(e.contains(needle), "{field}: {e}");
        }
        std::fs::write(&path, "{\"version\": 1, \"mode\": ").unwrap();
        assert!(matches!(
            Session::load(&path),
            Err(SessionError::Malformed { .. })
        ));
        let missing = Session::load(&dir.join("none.json")).unwrap_err();
        assert!(missing.to_string().contains("none.json"), "{missing}");
        std::fs::remove_dir_all(dir).ok();
    }
}
