//! Segmentation export (`export --segmentation`, the viewer's `export segmentation`): what a
//! person painted on a level's embedding, as a label volume on the data's grid and affine and
//! a table of every segment.

use super::PipelineError;
use crate::mapping::LevelMaps;
use crate::tf::segment::{landmark_widgets, segment_statistics, voxel_widgets, SegmentStatistics};
use crate::tf::TransferFunction;
use crate::volume::Volume;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Which renderer's rule assigns a voxel its landmark.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SegmentMode {
    /// Full-data mode: the voxel's nearest landmark in attribute space (the level maps').
    Full,
    /// 2D-position mode: the voxel's max-influence landmark.
    Position,
}

/// What [`write`] needs: the level's maps and embedding and the painted transfer function.
pub struct SegmentInput<'a> {
    /// The volume the hierarchy was built on (normalised).
    pub volume: &'a Volume,
    /// The same voxels as loaded, before normalisation, so that the table's means are in the
    /// data's units; `None`: the table gives the normalised values (its columns say so).
    pub raw: Option<&'a Volume>,
    /// The level's maps.
    pub maps: &'a LevelMaps,
    /// The level's embedding, one position per landmark.
    pub embedding: &'a [[f32; 2]],
    /// The transfer function painted on that embedding.
    pub tf: &'a TransferFunction,
    /// The rule.
    pub mode: SegmentMode,
}

/// The table's path beside `out`: `seg.nii.gz` → `seg.csv`.
pub fn table_path(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = [".nii.gz", ".nii"]
        .iter()
        .find_map(|ext| name.strip_suffix(ext))
        .unwrap_or(&name);
    out.with_file_name(format!("{stem}.csv"))
}

/// Writes the segmentation to `out` (3D NIfTI; 0 = no widget, and outside a mask) and its
/// table beside it ([`table_path`]); returns the segments' statistics.
pub fn write(input: &SegmentInput, out: &Path) -> Result<Vec<SegmentStatistics>, PipelineError> {
    let SegmentInput {
        volume,
        raw,
        maps,
        embedding,
        tf,
        mode,
    } = *input;
    let refuse = |why: String| Err(PipelineError::Segment(why));
    if tf.widgets.is_empty() {
        return refuse("the transfer function has no widgets: there is nothing to segment".into());
    }
    if mode == SegmentMode::Full && !maps.is_full() {
        return refuse(
            "full-data segmentation needs the level's full maps: show the level in full-data \
             mode first"
                .into(),
        );
    }
    if embedding.len() != maps.landmarks.len() {
        return refuse(format!(
            "the embedding has {} positions for {} landmarks",
            embedding.len(),
            maps.landmarks.len()
        ));
    }
    let values = raw.unwrap_or(volume);
    if values.voxel_count() != volume.voxel_count() {
        return refuse(format!(
            "the data as loaded has {} voxels, normalised {}",
            values.voxel_count(),
            volume.voxel_count()
        ));
    }
    let voxel_landmark = match mode {
        SegmentMode::Full => &maps.nearest,
        SegmentMode::Position => &maps.max_influence,
    };
    let segments = voxel_widgets(voxel_landmark, &landmark_widgets(tf, embedding))?;
    crate::volume::nifti_io::write_labels(volume, &segments, out)?;
    let voxel_volume = volume.spacing().iter().map(|&s| s as f64).product();
    let stats = segment_statistics(
        &segments,
        tf.widgets.len(),
        values.attributes_slice(),
        values.channel_count(),
        voxel_volume,
    );
    let table = table_path(out);
    let text = csv(&stats, tf, values, raw.is_none());
    std::fs::write(&table, text).map_err(|source| PipelineError::Io {
        path: table.clone(),
        source,
    })?;
    Ok(stats)
}

/// One row per segment: widget, shape, colour, opacity, voxels, volume, then every channel's
/// mean and standard deviation (`mean_normalised_…` when `normalised`).
fn csv(
    stats: &[SegmentStatistics],
    tf: &TransferFunction,
    values: &Volume,
    normalised: bool,
) -> String {
    let unit = match values.spacing_unit().symbol() {
        "" => "voxel_units".to_string(),
        "µm" => "um".to_string(),
        u => u.to_string(),
    };
    let mut text = format!("widget,kind,colour,opacity,voxels,volume_{unit}3");
    let of = if normalised { "_normalised" } else { "" };
    for prefix in ["mean", "std"] {
        for name in values.channel_names() {
            let _ = write!(text, ",{}", quoted(&format!("{prefix}{of}_{name}")));
        }
    }
    text.push('\n');
    for s in stats {
        let (kind, colour, opacity) = match s.widget.checked_sub(1) {
            None => ("none".to_string(), String::new(), String::new()),
            Some(i) => {
                let w = &tf.widgets[i as usize];
                let hex: String = w
                    .colour
                    .iter()
                    .map(|c| format!("{:02x}", (c.clamp(0.0, 1.0) * 255.0).round() as u8))
                    .collect();
                (
                    w.shape.kind().to_string(),
                    format!("#{hex}"),
                    w.opacity.to_string(),
                )
            }
        };
        let _ = write!(
            text,
            "{},{kind},{colour},{opacity},{},{}",
            s.widget, s.voxels, s.volume
        );
        for v in s.mean.iter().chain(&s.std) {
            let _ = write!(text, ",{v}");
        }
        text.push('\n');
    }
    text
}

/// A CSV field, quoted when it holds a comma, quote or line break.
fn quoted(field: &str) -> String {
    if field.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", field.replace('"', "\"\""))
    } else {
        field.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_sits_beside_the_segmentation() {
        assert_eq!(
            table_path(Path::new("out/seg.nii.gz")),
            Path::new("out/seg.csv")
        );
        assert_eq!(table_path(Path::new("seg.nii")), Path::new("seg.csv"));
        assert_eq!(table_path(Path::new("seg")), Path::new("seg.csv"));
    }

    #[test]
    fn fields_with_commas_are_quoted() {
        assert_eq!(quoted("mean_T1"), "mean_T1");
        assert_eq!(quoted("mean_a,b"), "\"mean_a,b\"");
        assert_eq!(quoted("x\"y"), "\"x\"\"y\"");
    }
}
