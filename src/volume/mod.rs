//! Multivariate volumes: an X×Y×Z grid (x fastest) of N voxels with D float attributes each,
//! plus voxel spacing, channel names and optional ground-truth labels.
//!
//! Attributes live in one contiguous N×D `f32` block (voxel-major: the D attributes of a voxel
//! are adjacent), because every later stage — kNN search, nearest-landmark lookups, trilinear
//! reconstruction — reads whole attribute vectors of one voxel at a time.

pub mod affine;
mod error;
pub mod intensity;
pub mod labels;
pub mod mask;
mod memory;
pub mod nifti_io;
pub mod npy;
pub mod phantom;
pub(crate) mod prefetch;
pub mod raw;
pub mod region;
mod source;
pub mod tiff_io;

pub use affine::Affine;
pub use error::VolumeError;
pub use intensity::{ClipPercentiles, Cofactor};
pub use labels::{LabelInfo, LabelTable};
pub use mask::{AutoMask, Foreground, MaskSource, MaskSummary};
pub use memory::{available_memory_bytes, check_allocation, format_bytes};
pub use region::GridOptions;
pub use source::{load_sources, DataSource, LoadOptions};

use ndarray::{Array2, ArrayView1};

/// Physical unit of the voxel spacing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum SpacingUnit {
    /// Millimetres (NIfTI's `xyzt_units` = 2, or given as such in a raw sidecar).
    Mm,
    /// Micrometres (NIfTI `xyzt_units` = 3), common for microscopy.
    Um,
    /// Metres (NIfTI `xyzt_units` = 1).
    M,
    /// No physical unit: spacing only gives the voxel aspect ratio.
    #[default]
    Unitless,
}

impl SpacingUnit {
    /// The unit's symbol for people: `mm`, `µm`, `m`, or empty for unitless.
    pub fn symbol(self) -> &'static str {
        match self {
            Self::Mm => "mm",
            Self::Um => "µm",
            Self::M => "m",
            Self::Unitless => "",
        }
    }
}

/// A multivariate volume: every voxel of an X×Y×Z grid carries D attributes.
#[derive(Debug, Clone, PartialEq)]
pub struct Volume {
    dims: [usize; 3],
    spacing: [f32; 3],
    spacing_unit: SpacingUnit,
    channel_names: Vec<String>,
    /// N × D, row `i` is voxel `i = x + X·(y + Y·z)`; with a mask F × D, one row per
    /// foreground voxel in voxel order.
    attributes: Array2<f32>,
    /// One label per row.
    labels: Option<Vec<u32>>,
    /// The modelled voxels when masked ([`Self::with_mask`]); `None`: every voxel.
    foreground: Option<Foreground>,
    /// Names, colours and background of the labels (see [`labels`]).
    label_table: LabelTable,
    /// Voxel-to-world transform of the source file, when it had one.
    affine: Option<Affine>,
}

/// How [`Volume::normalise`] rescales each channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Normalisation {
    /// Min–max to [0, 1] per channel (the default). A constant channel becomes all 0.
    #[default]
    MinMax,
    /// Zero mean, unit standard deviation per channel. A constant channel becomes all 0.
    ZScore,
    /// Leave the values as loaded.
    None,
}

impl Volume {
    /// Builds a volume from an N×D attribute block, checking that every shape agrees and that
    /// every value is finite.
    pub fn new(
        dims: [usize; 3],
        spacing: [f32; 3],
        spacing_unit: SpacingUnit,
        channel_names: Vec<String>,
        attributes: Array2<f32>,
        labels: Option<Vec<u32>>,
    ) -> Result<Self, VolumeError> {
        if dims.contains(&0) {
            return Err(VolumeError::ZeroSizedDims { dims });
        }
        let Some(voxels) = voxel_count(dims) else {
            return Err(VolumeError::ShapeMismatch(format!(
                "a {}×{}×{} grid has more voxels than this machine can count",
                dims[0], dims[1], dims[2]
            )));
        };
        if attributes.nrows() != voxels {
            return Err(VolumeError::ShapeMismatch(format!(
                "{} attribute rows for a {}×{}×{} grid of {} voxels",
                attributes.nrows(),
                dims[0],
                dims[1],
                dims[2],
                voxels
            )));
        }
        if attributes.ncols() == 0 {
            return Err(VolumeError::ShapeMismatch(
                "a volume needs at least one channel".into(),
            ));
        }
        if channel_names.len() != attributes.ncols() {
            return Err(VolumeError::ShapeMismatch(format!(
                "{} channel names for {} channels",
                channel_names.len(),
                attributes.ncols()
            )));
        }
        if let Some(l) = &labels {
            if l.len() != voxels {
                return Err(VolumeError::ShapeMismatch(format!(
                    "{} labels for {} voxels",
                    l.len(),
                    voxels
                )));
            }
        }
        if spacing_problem(spacing).is_some() {
            return Err(VolumeError::InvalidSpacing { spacing });
        }
        let non_finite = count_non_finite(attributes.as_slice().unwrap_or(&[]));
        if non_finite > 0 {
            return Err(VolumeError::NonFinite {
                count: non_finite,
                what: "the attribute block".into(),
            });
        }
        let attributes = if attributes.is_standard_layout() {
            attributes
        } else {
            attributes.as_standard_layout().into_owned()
        };
        Ok(Self {
            dims,
            spacing,
            spacing_unit,
            channel_names,
            attributes,
            labels,
            foreground: None,
            label_table: LabelTable::default(),
            affine: None,
        })
    }

    /// Voxel index to world position: the source file's transform (followed through crop and
    /// downsampling), else the spacing alone.
    pub fn affine(&self) -> Affine {
        self.affine.unwrap_or(Affine::diagonal(self.spacing))
    }

    /// The transform set explicitly (by the source file, a crop or downsampling), if any.
    pub fn source_affine(&self) -> Option<Affine> {
        self.affine
    }

    /// The same volume placed in world space by `affine` (`None`: by its spacing alone). An
    /// affine with non-finite entries or no extent on an axis is dropped.
    pub fn with_affine(mut self, affine: Option<Affine>) -> Self {
        self.affine = affine.filter(Affine::is_valid);
        self
    }

    /// Grid size (X, Y, Z); x varies fastest in voxel order.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Number of modelled voxels: the attribute rows, N = X·Y·Z or, masked, the foreground's F.
    pub fn voxel_count(&self) -> usize {
        self.attributes.nrows()
    }

    /// Number of grid voxels X·Y·Z, masked or not.
    pub fn grid_voxel_count(&self) -> usize {
        self.dims.iter().product()
    }

    /// The foreground when the volume is masked.
    pub fn foreground(&self) -> Option<&Foreground> {
        self.foreground.as_ref()
    }

    /// Per grid voxel its attribute row ([`Foreground::OUTSIDE`] for the background) when
    /// masked; `None` when row and voxel coincide.
    pub fn row_table(&self) -> Option<&[u32]> {
        self.foreground.as_ref().map(Foreground::row_table)
    }

    /// The grid voxel of attribute row `r`.
    pub fn voxel_of_row(&self, r: usize) -> usize {
        match &self.foreground {
            Some(f) => f.voxels()[r] as usize,
            None => r,
        }
    }

    /// Every attribute row once, brick by brick: the grid cut into `side`³ bricks (in x, y, z
    /// order), each brick's rows in voxel order. Work over rows in this order touches what
    /// neighbouring voxels share (their landmarks, their areas of influence) while it is in
    /// cache. `side` 0 is taken as 1.
    pub fn rows_by_brick(&self, side: usize) -> Vec<u32> {
        let side = side.max(1);
        let [nx, ny, nz] = self.dims;
        let per_axis = [nx.div_ceil(side), ny.div_ceil(side)];
        let brick_of = |v: usize| {
            let (x, y, z) = (v % nx, v / nx % ny, v / (nx * ny));
            x / side + per_axis[0] * (y / side + per_axis[1] * (z / side))
        };
        let bricks = per_axis[0] * per_axis[1] * nz.div_ceil(side);
        // A counting sort by brick keeps each brick's rows in row (= voxel) order.
        let mut start = vec![0usize; bricks + 1];
        let rows = self.voxel_count();
        for r in 0..rows {
            start[brick_of(self.voxel_of_row(r)) + 1] += 1;
        }
        for b in 0..bricks {
            start[b + 1] += start[b];
        }
        let mut order = vec![0u32; rows];
        for r in 0..rows {
            let b = brick_of(self.voxel_of_row(r));
            order[start[b]] = r as u32;
            start[b] += 1;
        }
        order
    }

    /// `per_row` (one value per attribute row) laid out on the grid, `outside` on the
    /// background: what a writer of a per-voxel NIfTI needs.
    pub fn scatter<T: Copy>(&self, per_row: &[T], outside: T) -> Vec<T> {
        match &self.foreground {
            None => per_row.to_vec(),
            Some(f) => f
                .row_table()
                .iter()
                .map(|&r| {
                    if r == Foreground::OUTSIDE {
                        outside
                    } else {
                        per_row[r as usize]
                    }
                })
                .collect(),
        }
    }

    /// Keeps only the voxels where `inside` (one flag per grid voxel) is true: their
    /// attribute rows and labels, in voxel order. A mask with every voxel inside leaves the
    /// volume as it is; an empty one is refused, as is masking twice.
    pub fn with_mask(self, inside: &[bool]) -> Result<Self, VolumeError> {
        if self.foreground.is_some() {
            return Err(VolumeError::InvalidParameter(
                "the volume is masked already".into(),
            ));
        }
        if inside.len() != self.grid_voxel_count() {
            return Err(VolumeError::ShapeMismatch(format!(
                "a mask of {} voxels for a {}×{}×{} grid of {} voxels",
                inside.len(),
                self.dims[0],
                self.dims[1],
                self.dims[2],
                self.grid_voxel_count()
            )));
        }
        if inside.iter().all(|&b| b) {
            return Ok(self);
        }
        let foreground = Foreground::from_inside(inside)?;
        let d = self.channel_count();
        let all = self.attributes_slice();
        let mut rows = Vec::with_capacity(foreground.len() * d);
        for &v in foreground.voxels() {
            let v = v as usize;
            rows.extend_from_slice(&all[v * d..(v + 1) * d]);
        }
        let attributes = Array2::from_shape_vec((foreground.len(), d), rows)
            .map_err(|e| VolumeError::ShapeMismatch(e.to_string()))?;
        let labels = self
            .labels
            .as_ref()
            .map(|l| foreground.voxels().iter().map(|&v| l[v as usize]).collect());
        Ok(Self {
            attributes,
            labels,
            foreground: Some(foreground),
            ..self
        })
    }

    /// Number of attributes D per voxel.
    pub fn channel_count(&self) -> usize {
        self.attributes.ncols()
    }

    /// Voxel spacing along x, y, z in [`Self::spacing_unit`].
    pub fn spacing(&self) -> [f32; 3] {
        self.spacing
    }

    /// Unit of [`Self::spacing`].
    pub fn spacing_unit(&self) -> SpacingUnit {
        self.spacing_unit
    }

    /// One name per channel.
    pub fn channel_names(&self) -> &[String] {
        &self.channel_names
    }

    /// The same volume with these channel names: one per channel, none empty, no two alike.
    pub fn with_channel_names(mut self, names: Vec<String>) -> Result<Self, VolumeError> {
        if names.len() != self.channel_count() {
            return Err(VolumeError::ShapeMismatch(format!(
                "{} channel names for {} channels",
                names.len(),
                self.channel_count()
            )));
        }
        if let Some(c) = names.iter().position(|n| n.trim().is_empty()) {
            return Err(VolumeError::InvalidParameter(format!(
                "channel {c} has an empty name"
            )));
        }
        for (c, n) in names.iter().enumerate() {
            if let Some(d) = names[..c].iter().position(|m| m == n) {
                return Err(VolumeError::InvalidParameter(format!(
                    "channels {d} and {c} are both named {n:?}"
                )));
            }
        }
        self.channel_names = names;
        Ok(self)
    }

    /// The N×D attribute block.
    pub fn attributes(&self) -> &Array2<f32> {
        &self.attributes
    }

    /// The attribute block as one contiguous slice, voxel-major.
    pub fn attributes_slice(&self) -> &[f32] {
        self.attributes
            .as_slice()
            .expect("attributes are kept in standard layout")
    }

    /// The D attributes of voxel `i`.
    pub fn voxel(&self, i: usize) -> ArrayView1<'_, f32> {
        self.attributes.row(i)
    }

    /// Ground-truth labels per voxel, when the data has them (the phantom does).
    pub fn labels(&self) -> Option<&[u32]> {
        self.labels.as_deref()
    }

    /// Attaches ground-truth labels (one per voxel).
    pub fn with_labels(mut self, labels: Vec<u32>) -> Result<Self, VolumeError> {
        if labels.len() != self.voxel_count() {
            return Err(VolumeError::ShapeMismatch(format!(
                "{} labels for {} voxels",
                labels.len(),
                self.voxel_count()
            )));
        }
        self.labels = Some(labels);
        Ok(self)
    }

    /// Linear voxel index of grid position (x, y, z).
    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        x + self.dims[0] * (y + self.dims[1] * z)
    }

    /// Per-channel (min, max) of the attributes as stored.
    pub fn channel_ranges(&self) -> Vec<[f32; 2]> {
        let d = self.channel_count();
        let mut ranges = vec![[f32::INFINITY, f32::NEG_INFINITY]; d];
        for row in self.attributes_slice().chunks_exact(d) {
            for (r, &v) in ranges.iter_mut().zip(row) {
                r[0] = r[0].min(v);
                r[1] = r[1].max(v);
            }
        }
        ranges
    }

    /// Rescales every channel in place. Constant channels become 0 instead of dividing by zero.
    pub fn normalise(&mut self, how: Normalisation) {
        let d = self.channel_count();
        let n = self.voxel_count() as f64;
        let (offset, scale): (Vec<f64>, Vec<f64>) = match how {
            Normalisation::None => return,
            Normalisation::MinMax => self
                .channel_ranges()
                .into_iter()
                .map(|[lo, hi]| {
                    // In f64: the span of ±3e38 overflows f32.
                    let span = hi as f64 - lo as f64;
                    (lo as f64, if span > 0.0 { 1.0 / span } else { 0.0 })
                })
                .unzip(),
            Normalisation::ZScore => {
                // Accumulate in f64: N can be millions and values can be large.
                let mut sum = vec![0f64; d];
                for row in self.attributes_slice().chunks_exact(d) {
                    for (s, &v) in sum.iter_mut().zip(row) {
                        *s += v as f64;
                    }
                }
                let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
                let mut var = vec![0f64; d];
                for row in self.attributes_slice().chunks_exact(d) {
                    for ((s, &v), m) in var.iter_mut().zip(row).zip(&mean) {
                        *s += (v as f64 - m).powi(2);
                    }
                }
                mean.iter()
                    .zip(&var)
                    .map(|(&m, &v)| {
                        let sd = (v / n).sqrt();
                        (m, if sd > 0.0 { 1.0 / sd } else { 0.0 })
                    })
                    .unzip()
            }
        };
        let block = self
            .attributes
            .as_slice_mut()
            .expect("attributes are kept in standard layout");
        for row in block.chunks_exact_mut(d) {
            for ((v, o), s) in row.iter_mut().zip(&offset).zip(&scale) {
                // Subtract in f64 so that huge magnitudes (1e30) do not overflow to inf.
                *v = ((*v as f64 - o) * s) as f32;
            }
        }
    }
}

/// X·Y·Z, or `None` when it overflows `usize`.
pub fn voxel_count(dims: [usize; 3]) -> Option<usize> {
    dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d))
}

/// The first axis (0 = x) whose spacing is not positive and finite, with a sentence naming
/// it. NIfTI headers and raw sidecars are held to this same rule.
pub(crate) fn spacing_problem(spacing: [f32; 3]) -> Option<(usize, String)> {
    let axis = spacing.iter().position(|s| !(s.is_finite() && *s > 0.0))?;
    Some((
        axis,
        format!(
            "the {} spacing is {}; a voxel spacing must be positive and finite",
            ["x", "y", "z"][axis],
            spacing[axis]
        ),
    ))
}

/// A temporary name beside `path` that no other writer uses (this process's id, a
/// per-process counter and the clock): `.partial-NAME-PID-COUNT-NANOS` with the dots of
/// `path`'s name made `_`, then `suffix`, the one extension (the nifti writer reads its
/// format from the name's extensions). Writers write there and rename it over `path`: two
/// writers of one output at once never share a file, and one killed mid-write leaves only
/// such a hidden file, which no reader opens.
pub(crate) fn temporary_path(path: &std::path::Path, suffix: &str) -> std::path::PathBuf {
    use std::sync::atomic::{AtomicU64, Ordering};
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.subsec_nanos());
    path.with_file_name(format!(
        ".partial-{}-{}-{}-{nanos}{suffix}",
        name.replace('.', "_"),
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    ))
}

/// Opens `path` for reading, refusing anything but a regular file (a FIFO or device would
/// block or never end).
pub(crate) fn open_regular(path: &std::path::Path) -> Result<std::fs::File, VolumeError> {
    let open = |source| VolumeError::Open {
        path: path.to_path_buf(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(open)?;
    if !meta.is_file() {
        return Err(VolumeError::Read {
            path: path.to_path_buf(),
            message: "not a regular file".into(),
        });
    }
    std::fs::File::open(path).map_err(open)
}

/// Refuses NaN/±Inf values (counting them, naming `source`) unless `replace`, which sets them
/// to 0.
pub fn handle_non_finite(
    values: &mut [f32],
    replace: bool,
    source: &std::path::Path,
) -> Result<(), VolumeError> {
    let bad = count_non_finite(values);
    if bad > 0 {
        if !replace {
            return Err(VolumeError::NonFinite {
                count: bad,
                what: source.display().to_string(),
            });
        }
        values
            .iter_mut()
            .filter(|v| !v.is_finite())
            .for_each(|v| *v = 0.0);
    }
    Ok(())
}

/// Counts NaN and ±Inf values.
pub fn count_non_finite(values: &[f32]) -> usize {
    values.iter().filter(|v| !v.is_finite()).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn volume(values: Vec<f32>, d: usize) -> Volume {
        let n = values.len() / d;
        Volume::new(
            [n, 1, 1],
            [1.0; 3],
            SpacingUnit::Unitless,
            (0..d).map(|c| format!("c{c}")).collect(),
            Array2::from_shape_vec((n, d), values).unwrap(),
            None,
        )
        .unwrap()
    }

    #[test]
    fn rows_by_brick_are_every_row_once_brick_by_brick_masked_or_not() {
        let dims = [5, 3, 4];
        let n = 60;
        let grid = Volume::new(
            dims,
            [1.0; 3],
            SpacingUnit::Unitless,
            vec!["a".into()],
            Array2::from_shape_vec((n, 1), (0..n).map(|v| v as f32).collect()).unwrap(),
            None,
        )
        .unwrap();
        let inside: Vec<bool> = (0..n).map(|v| v % 3 != 0).collect();
        let masked = grid.clone().with_mask(&inside).unwrap();
        for (volume, side) in [(&grid, 2), (&grid, 1), (&grid, 0), (&grid, 9), (&masked, 2)] {
            let order = volume.rows_by_brick(side);
            let mut sorted = order.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..volume.voxel_count() as u32).collect::<Vec<_>>());
            // Bricks never interleave and rows rise within a brick.
            let s = side.max(1);
            let key = |r: u32| {
                let v = volume.voxel_of_row(r as usize);
                let (x, y, z) = (v % 5 / s, v / 5 % 3 / s, v / 15 / s);
                (z, y, x, v)
            };
            assert!(
                order.windows(2).all(|w| key(w[0]) < key(w[1])),
                "side {side}"
            );
        }
        // A brick as large as the grid, or bricks of one voxel, are plain row order.
        assert_eq!(grid.rows_by_brick(9), (0..60).collect::<Vec<u32>>());
        assert_eq!(grid.rows_by_brick(1), (0..60).collect::<Vec<u32>>());
    }

    #[test]
    fn min_max_maps_to_unit_interval_and_constant_channels_to_zero() {
        let mut v = volume(vec![1.0, 5.0, 3.0, 5.0, 5.0, 5.0], 2);
        v.normalise(Normalisation::MinMax);
        assert_eq!(v.attributes_slice(), &[0.0, 0.0, 0.5, 0.0, 1.0, 0.0]);
    }

    #[test]
    fn z_score_has_zero_mean_unit_sd_and_constant_channels_to_zero() {
        let mut v = volume(vec![1.0, 7.0, 2.0, 7.0, 3.0, 7.0, 4.0, 7.0], 2);
        v.normalise(Normalisation::ZScore);
        let col: Vec<f32> = v.attributes().column(0).to_vec();
        let mean: f32 = col.iter().sum::<f32>() / 4.0;
        let sd = (col.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 4.0).sqrt();
        assert!(mean.abs() < 1e-6 && (sd - 1.0).abs() < 1e-5);
        assert!(v.attributes().column(1).iter().all(|&x| x == 0.0));
    }

    #[test]
    fn huge_and_tiny_magnitudes_stay_finite() {
        for how in [Normalisation::MinMax, Normalisation::ZScore] {
            let mut v = volume(vec![-3e38, 1e-30, 3e38, 3e-30, 0.0, 2e-30], 2);
            v.normalise(how);
            assert!(
                v.attributes_slice().iter().all(|x| x.is_finite()),
                "{how:?}"
            );
            // The tiny channel keeps its order after rescaling.
            let tiny: Vec<f32> = v.attributes().column(1).to_vec();
            assert!(tiny[0] < tiny[2] && tiny[2] < tiny[1], "{how:?}: {tiny:?}");
        }
    }

    #[test]
    fn new_rejects_bad_shapes_nan_and_spacing() {
        let a = || Array2::<f32>::zeros((4, 2));
        let names = || vec!["a".to_string(), "b".to_string()];
        let u = SpacingUnit::Unitless;
        assert!(matches!(
            Volume::new([2, 2, 0], [1.0; 3], u, names(), a(), None),
            Err(VolumeError::ZeroSizedDims { .. })
        ));
        assert!(Volume::new([2, 2, 2], [1.0; 3], u, names(), a(), None).is_err());
        assert!(Volume::new([2, 2, 1], [1.0; 3], u, vec![], a(), None).is_err());
        assert!(Volume::new([2, 2, 1], [0.0, 1.0, 1.0], u, names(), a(), None).is_err());
        assert!(Volume::new([2, 2, 1], [1.0; 3], u, names(), a(), Some(vec![0; 3])).is_err());
        let mut bad = a();
        bad[[1, 1]] = f32::NAN;
        bad[[2, 0]] = f32::INFINITY;
        match Volume::new([2, 2, 1], [1.0; 3], u, names(), bad, None) {
            Err(VolumeError::NonFinite { count, .. }) => assert_eq!(count, 2),
            other => panic!("expected NonFinite, got {other:?}"),
        }
    }

    #[test]
    fn temporary_names_are_unique_hidden_and_beside_the_output() {
        let out = std::path::Path::new("/some/dir/out.nii.gz");
        let (a, b) = (
            temporary_path(out, ".nii.gz"),
            temporary_path(out, ".nii.gz"),
        );
        assert_ne!(a, b);
        for t in [&a, &b] {
            assert_eq!(t.parent(), out.parent());
            let name = t.file_name().unwrap().to_string_lossy();
            assert!(name.starts_with(".partial-out_nii_gz-"), "{name}");
            assert_eq!(name.matches('.').count(), 3, "{name}");
            assert!(name.ends_with(".nii.gz"), "{name}");
        }
    }

    #[test]
    fn voxel_index_is_x_fastest() {
        let v = volume(vec![0.0; 6], 1);
        assert_eq!(v.index(3, 0, 0), 3);
        let v = Volume::new(
            [3, 2, 2],
            [1.0; 3],
            SpacingUnit::Mm,
            vec!["a".into()],
            Array2::zeros((12, 1)),
            None,
        )
        .unwrap();
        assert_eq!(v.index(1, 1, 1), 1 + 3 * (1 + 2));
    }
}
