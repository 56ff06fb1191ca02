//! Brute-force level maps: the exact nearest landmark of every voxel and of every cell centre,
//! for levels where voxels × landmarks is affordable and as the check of the searched maps.

use super::{interpolate, CellContext, LandmarkSet, SampleGrid};
use crate::dr::progress::{NoProgress, Progress};
use crate::volume::Volume;
use rayon::prelude::*;

/// The exact nearest landmark (Euclidean in attribute space, ties to the lower index) of every
/// voxel of the N × `channels` block `attributes`, by parallel brute force.
pub fn nearest_landmark_map(attributes: &[f32], landmarks: &LandmarkSet) -> Vec<u32> {
    nearest_landmark_map_with(attributes, landmarks, &NoProgress)
}

/// Voxels per parallel task of the brute-force maps, and per progress report.
pub(super) const MAP_CHUNK: usize = 1024;

/// [`nearest_landmark_map`], reporting voxels done to `progress`.
pub(super) fn nearest_landmark_map_with(
    attributes: &[f32],
    landmarks: &LandmarkSet,
    progress: &dyn Progress,
) -> Vec<u32> {
    let d = landmarks.channels().max(1);
    let mut out = vec![0u32; attributes.len() / d];
    out.par_chunks_mut(MAP_CHUNK).enumerate().for_each_init(
        Vec::new,
        |queries, (chunk, answers)| {
            let rows = chunk * MAP_CHUNK..chunk * MAP_CHUNK + answers.len();
            answers.copy_from_slice(&nearest_of_rows(attributes, landmarks, rows, queries));
            progress.advance(answers.len() as u64);
        },
    );
    out
}

/// The exact nearest landmark of each attribute row listed in `rows`, in parallel, reporting
/// rows done to `progress`.
pub(super) fn nearest_of_listed(
    attributes: &[f32],
    landmarks: &LandmarkSet,
    rows: &[u32],
    progress: &dyn Progress,
) -> Vec<u32> {
    rows.par_chunks(MAP_CHUNK)
        .map_init(Vec::new, |queries, chunk| {
            let found = nearest_of_rows(
                attributes,
                landmarks,
                chunk.iter().map(|&r| r as usize),
                queries,
            );
            progress.advance(chunk.len() as u64);
            found
        })
        .flatten_iter()
        .collect()
}

/// The exact nearest landmark of each attribute row of `rows` (N × channels block
/// `attributes`), by [`LandmarkSet::nearest_in_batches`]; `queries` is scratch space.
pub(super) fn nearest_of_rows(
    attributes: &[f32],
    landmarks: &LandmarkSet,
    rows: impl IntoIterator<Item = usize>,
    queries: &mut Vec<f32>,
) -> Vec<u32> {
    let (d, stride) = (landmarks.channels().max(1), landmarks.stride());
    queries.clear();
    for r in rows {
        let at = queries.len();
        queries.resize(at + stride, 0.0);
        landmarks.pad_into(&attributes[r * d..(r + 1) * d], &mut queries[at..]);
    }
    landmarks.nearest_in_batches(queries)
}

/// The exact nearest landmark of the centre of every trilinear cell, indexed by the cell's
/// first corner (its voxel of smallest x, y, z; [`super::CellContext::cell`]), one entry per
/// grid voxel. In a masked volume the centre averages the cell's inside corners
/// ([`SampleGrid::cell_centre`]); a cell with no corner inside gets landmark 0 (no sample
/// ever asks for it). The
/// centre's attributes are the average of the eight corners, computed exactly as the renderer
/// interpolates. This is the cell backend's extra candidate: in noisy data the corners'
/// nearest landmarks are scattered, while a sample, an average of corners, lies nearer the
/// local mean, which the centre's nearest landmark stands for.
pub fn cell_centre_map(volume: &Volume, landmarks: &LandmarkSet) -> Vec<u32> {
    cell_centre_map_with(volume, landmarks, &NoProgress)
}

/// [`cell_centre_map`], reporting cells done to `progress`.
pub(super) fn cell_centre_map_with(
    volume: &Volume,
    landmarks: &LandmarkSet,
    progress: &dyn Progress,
) -> Vec<u32> {
    let grid = SampleGrid::of(volume);
    let (attrs, d) = (volume.attributes_slice(), volume.channel_count());
    let mut out = vec![0u32; volume.grid_voxel_count()];
    let stride = landmarks.stride();
    out.par_chunks_mut(MAP_CHUNK).enumerate().for_each_init(
        || (Vec::new(), Vec::new()),
        |(queries, cells), (chunk, answers)| {
            queries.clear();
            cells.clear();
            for i in 0..answers.len() {
                let Some(ctx) = cell_centre_context(&grid, chunk * MAP_CHUNK + i) else {
                    continue;
                };
                let at = queries.len();
                queries.resize(at + stride, 0.0);
                interpolate(attrs, d, &ctx, &mut queries[at..]);
                cells.push(i);
            }
            for (&i, id) in cells.iter().zip(landmarks.nearest_in_batches(queries)) {
                answers[i] = id;
            }
            progress.advance(answers.len() as u64);
        },
    );
    out
}

/// The trilinear context of the centre of the cell whose first corner is voxel `v`, `None`
/// when all its corners are outside the mask.
#[inline]
pub(super) fn cell_centre_context(grid: &SampleGrid, v: usize) -> Option<CellContext> {
    let [x, y, _] = grid.cells.dims();
    let p = [(v % x) as f32, ((v / x) % y) as f32, (v / (x * y)) as f32];
    grid.cell_centre(grid.cells.context(p.map(|c| c + 0.5)))
}
