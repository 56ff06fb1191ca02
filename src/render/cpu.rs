//! The CPU reference ray caster, both modes (METHOD.md section 6).
//!
//! Geometry: the renderer marches in *voxel coordinates*, where voxel `i`'s centre sits at `i`
//! and the volume's box spans `[-0.5, dims - 0.5]`; a world point `w` (box `[0, dims·spacing]`)
//! is `w / spacing - 0.5` there, so anisotropic spacing stretches the box as it should. A ray's
//! parameter is arc length in voxel coordinates, and the step Δs is measured in it: a step of
//! 0.5 advances half a voxel along any axis-aligned ray. Samples lie at segment midpoints,
//! `t_enter + (k + ½)·Δs` for every such `t < t_exit`, so an axis-aligned ray through X voxels
//! at Δs = 0.5 takes exactly 2X samples (and a step longer than twice the path takes none).
//! A camera inside the box starts its rays at the eye.
//!
//! Reconstruction is trilinear between voxel centres with clamp-to-edge (samples in the
//! outer half voxel take the face's values), over all D attributes (full mode) or over the
//! per-voxel 2D positions (position mode). Classification comes after interpolation: full mode
//! takes the RGBA of the sample's landmark, position mode looks the TF raster up (nearest by
//! default, bilinear on request, both on premultiplied texels). Compositing is front to back,
//! `C' += (1 − α')·αᵢ·cᵢ`, `α' += (1 − α')·αᵢ`, with `αᵢ = 1 − (1 − α_tf)^(Δs / 1 voxel)`
//! applied once per landmark (or texel) before the frame rather than per sample. Rays stop
//! once `α' ≥ early_termination` unless it is 1.0 or more; the background shows through
//! `(1 − α')`.
//!
//! Work is split into 16×16-pixel tiles run by rayon; every pixel is computed alone, so the
//! image does not depend on the thread count. Each ray is processed in chunks of samples
//! (8, 16, … up to 64 while early termination can stop it, 64 otherwise), stage by stage,
//! which is how the stage timings are taken: one clock read per stage and chunk (≈ 1 ns per
//! sample), summed over all threads, so the stage seconds add up to CPU time, not wall time.

use super::camera::Camera;
use super::settings::check_settings;
pub use super::settings::{
    check_step, corrected, sample_t, ClipBox, RenderSettings, DEFAULT_EARLY_TERMINATION,
    DEFAULT_STEP, MAX_IMAGE_SIDE, MAX_SAMPLES_PER_RAY, MIN_STEP,
};
use super::skip::{Occupancy, BRICK};
use super::RenderError;
use crate::mapping::{
    interpolate, padded_len, CellContext, LandmarkSet, LandmarkTree, NearestLandmark, SampleGrid,
    TreeClasses,
};
use crate::tf::{RasterFilter, Rgba, TfRaster};
use crate::volume::Volume;
use glam::Vec3;
use image::RgbImage;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Instant;

const TILE: u32 = 16;
const FIRST_CHUNK: usize = 8;
const MAX_CHUNK: usize = 64;
/// Cells a ray searches without a verdict at most after verdicts kept failing.
const MAX_BACKOFF: u32 = 64;

/// What colours a sample.
#[derive(Clone, Copy)]
pub enum Mode<'a> {
    /// Full-data mode: interpolate all attributes, find the sample's landmark with `backend`,
    /// take `colours[landmark]` (one RGBA per landmark).
    Full {
        /// The nearest-landmark search.
        backend: &'a dyn NearestLandmark,
        /// One RGBA per landmark.
        colours: &'a [Rgba],
    },
    /// 2D-position mode: interpolate the per-voxel embedding positions and look `raster` up.
    Position {
        /// One embedding position per voxel.
        positions: &'a [[f32; 2]],
        /// The TF raster.
        raster: &'a TfRaster,
        /// Raster filter.
        filter: RasterFilter,
        /// The cells that can show a sample under `raster` ([`super::skip`]): rays pass the
        /// others without interpolating; `None` samples every cell. It changes no pixel.
        skip: Option<&'a Occupancy>,
    },
    /// Ground truth: each sample takes `colours[labels[v]]` of its nearest voxel `v` (no
    /// interpolation), e.g. the phantom's labels under [`crate::tf::labels::LabelTf`].
    NearestVoxel {
        /// One class label per voxel.
        labels: &'a [u32],
        /// One RGBA per label; labels past the end are transparent.
        colours: &'a [Rgba],
    },
}

/// Counts and per-stage times of one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RenderStats {
    /// Rays cast (pixels).
    pub rays: u64,
    /// Rays that met the volume's box.
    pub rays_hit: u64,
    /// Samples composited.
    pub samples: u64,
    /// Samples whose attributes (full mode; the cell backend's uniform-cell shortcut skips
    /// the rest) or positions (position mode; empty-space skipping passes over the samples of
    /// unoccupied cells) were interpolated.
    pub interpolated: u64,
    /// Rays stopped by early termination.
    pub terminated_early: u64,
    /// Samples passed over by empty-space skipping in bricks of no occupied cell (not
    /// composited; samples in unoccupied cells of occupied bricks are composited as
    /// transparent without interpolation).
    #[serde(default)]
    pub skipped: u64,
    /// Cells judged by the tree backend's verdict ([`crate::mapping::TreeClasses`]): once per
    /// run of a ray's samples in one cell.
    #[serde(default)]
    pub cells_judged: u64,
    /// Samples whose colour such a verdict settled, composited without interpolation or
    /// search (transparent ones included).
    #[serde(default)]
    pub settled: u64,
    /// Pixel → ray, ray–box intersection (nanoseconds summed over threads).
    pub ray_setup_ns: u64,
    /// Sample positions, corner voxels and weights, trilinear reconstruction.
    pub interpolation_ns: u64,
    /// Nearest-landmark search (full), raster lookup (position) or nearest voxel (ground
    /// truth), with the colour fetch.
    pub classify_ns: u64,
    /// Front-to-back compositing, termination test and sample recording.
    pub compositing_ns: u64,
    /// Wall-clock seconds of the frame.
    pub wall_seconds: f64,
    /// Rayon threads that rendered it.
    pub threads: usize,
}

impl RenderStats {
    fn add(&mut self, o: &RenderStats) {
        self.rays += o.rays;
        self.rays_hit += o.rays_hit;
        self.samples += o.samples;
        self.interpolated += o.interpolated;
        self.terminated_early += o.terminated_early;
        self.skipped += o.skipped;
        self.cells_judged += o.cells_judged;
        self.settled += o.settled;
        self.ray_setup_ns += o.ray_setup_ns;
        self.interpolation_ns += o.interpolation_ns;
        self.classify_ns += o.classify_ns;
        self.compositing_ns += o.compositing_ns;
    }

    /// Nanoseconds per composited sample over all stages (CPU time).
    pub fn ns_per_sample(&self) -> f64 {
        let total =
            self.ray_setup_ns + self.interpolation_ns + self.classify_ns + self.compositing_ns;
        total as f64 / self.samples.max(1) as f64
    }
}

/// The id of every composited sample, ray by ray.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SampleIds {
    /// Pixel `p`'s ids are `ids[offsets[p]..offsets[p + 1]]` (row-major pixels).
    pub offsets: Vec<usize>,
    /// Landmark (full mode) or voxel (nearest-voxel mode) ids, front to back; empty in
    /// position mode, which has no per-sample id.
    pub ids: Vec<u32>,
}

impl SampleIds {
    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Pixel `p`'s sample ids, front to back.
    pub fn pixel(&self, p: usize) -> &[u32] {
        &self.ids[self.offsets[p]..self.offsets[p + 1]]
    }
}

/// A rendered frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// 8-bit RGB, row 0 at the top.
    pub image: RgbImage,
    /// Counts and stage times.
    pub stats: RenderStats,
    /// Per-sample ids when [`RenderSettings::record_samples`] was set.
    pub samples: Option<SampleIds>,
}

/// Id recorded for a sample in empty space (outside a volume's mask).
pub const EMPTY_SAMPLE: u32 = u32::MAX;

/// The voxel grid and the ray–box tests.
#[derive(Debug, Clone, Copy)]
struct Grid<'a> {
    cells: SampleGrid<'a>,
    /// The foreground's box in voxel coordinates, when masked: samples outside it are empty
    /// space, so rays skip them.
    foreground: Option<([f32; 3], [f32; 3])>,
    /// The clip box: samples outside it are not taken.
    clip: Option<ClipBox>,
}

impl<'a> Grid<'a> {
    fn of(volume: &'a Volume) -> Self {
        let dims = volume.dims();
        Self {
            cells: SampleGrid::of(volume),
            foreground: volume.foreground().map(|f| {
                let bb = f.bounding_box(dims);
                (
                    bb.map(|[lo, _]| lo as f32 - 0.5),
                    bb.map(|[_, hi]| hi as f32 + 0.5),
                )
            }),
            clip: None,
        }
    }

    /// Entry and exit arc lengths of the ray `o + t·d` (unit `d`) through the volume's box,
    /// from t = 0 on; `None` when it misses.
    #[inline]
    fn intersect(&self, o: Vec3, d: Vec3) -> Option<(f32, f32)> {
        let dims = self.cells.cells.dims();
        let lo = [-0.5f32; 3];
        let hi = dims.map(|n| n as f32 - 0.5);
        intersect_box(o, d, lo, hi)
    }

    /// The samples `k0..k1` of the ray entering the volume at `t0` with `n` samples of
    /// `step` that may lie in the foreground (all of them when unmasked). A sample whose
    /// nearest voxel is outside the foreground's box is outside the mask, so nothing is lost;
    /// one sample of margin each side absorbs rounding.
    #[inline]
    fn sample_range(&self, o: Vec3, d: Vec3, t0: f32, n: u64, step: f32) -> (u64, u64) {
        let Some((lo, hi)) = self.foreground else {
            return (0, n);
        };
        let Some((f0, f1)) = intersect_box(o, d, lo, hi) else {
            return (0, 0);
        };
        let k = |t: f32| ((t - t0) as f64 / step as f64 - 0.5).max(0.0);
        let k0 = (k(f0).floor() as u64).saturating_sub(1).min(n);
        let k1 = ((k(f1).ceil() as u64).saturating_add(1)).min(n);
        (k0, k1.max(k0))
    }
}

/// Entry and exit arc lengths of the ray `o + t·d` through the box `lo..hi`, from t = 0 on.
#[inline]
fn intersect_box(o: Vec3, d: Vec3, lo: [f32; 3], hi: [f32; 3]) -> Option<(f32, f32)> {
    let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
    for a in 0..3 {
        let (lo, hi) = (lo[a], hi[a]);
        if d[a] == 0.0 {
            if o[a] < lo || o[a] > hi {
                return None;
            }
            continue;
        }
        let inv = 1.0 / d[a];
        let (mut ta, mut tb) = ((lo - o[a]) * inv, (hi - o[a]) * inv);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
    }
    (t0 < t1).then_some((t0, t1))
}

/// The mode with its colour tables corrected and premultiplied once per frame.
enum Prepared<'a> {
    Full {
        data: FullData<'a>,
        table: Vec<[f32; 4]>,
        /// Per landmark: whether its colour adds anything (not all four components 0).
        visible: Vec<bool>,
        /// Whether any landmark is visible.
        shows_any: bool,
        /// The tree backend's landmarks, tree and the table's colour classes over it, for
        /// cell verdicts.
        settling: Option<Settling<'a>>,
    },
    Position {
        positions: &'a [[f32; 2]],
        raster: &'a TfRaster,
        texels: Vec<[f32; 4]>,
        filter: RasterFilter,
        skip: Option<&'a Occupancy>,
    },
    NearestVoxel {
        labels: &'a [u32],
        table: Vec<[f32; 4]>,
    },
}

impl Prepared<'_> {
    /// The occupancy that rays may skip by.
    fn skip(&self) -> Option<&Occupancy> {
        match self {
            Prepared::Position { skip, .. } => *skip,
            _ => None,
        }
    }
}

fn mismatch(what: &'static str, expected: usize, found: usize) -> RenderError {
    RenderError::Mismatch {
        what,
        expected,
        found,
    }
}

impl<'a> Prepared<'a> {
    fn new(volume: &'a Volume, mode: &Mode<'a>, step: f32) -> Result<Self, RenderError> {
        let n = volume.voxel_count();
        let fix = |cs: &[Rgba]| cs.iter().map(|&c| corrected(c, step)).collect();
        Ok(match *mode {
            Mode::Full { backend, colours } => {
                if backend.channels() != volume.channel_count() {
                    return Err(mismatch(
                        "backend channels vs volume channels",
                        volume.channel_count(),
                        backend.channels(),
                    ));
                }
                if let Some(v) = backend.voxel_count() {
                    if v != n {
                        return Err(mismatch("backend voxel map vs volume voxels", n, v));
                    }
                }
                if let Some(c) = backend.cell_count() {
                    let cells = volume.grid_voxel_count();
                    if c != cells {
                        return Err(mismatch("backend cell map vs grid voxels", cells, c));
                    }
                }
                if colours.len() != backend.landmark_count() {
                    return Err(mismatch(
                        "landmark colours vs landmarks",
                        backend.landmark_count(),
                        colours.len(),
                    ));
                }
                let table: Vec<[f32; 4]> = fix(colours);
                let settling = backend.settling_tree().map(|(landmarks, tree)| {
                    Settling::new(landmarks, tree, &table, volume.grid_voxel_count())
                });
                Prepared::Full {
                    settling,
                    data: FullData {
                        backend,
                        attrs: volume.attributes_slice(),
                        channels: volume.channel_count(),
                        stride: padded_len(volume.channel_count()),
                    },
                    visible: colours
                        .iter()
                        .map(|&c| corrected(c, step) != [0.0; 4])
                        .collect(),
                    shows_any: colours.iter().any(|&c| corrected(c, step) != [0.0; 4]),
                    table,
                }
            }
            Mode::Position {
                positions,
                raster,
                filter,
                skip,
            } => {
                if let Some(o) = skip {
                    if o.dims() != volume.dims() {
                        return Err(mismatch(
                            "skipping occupancy cells vs grid voxels",
                            volume.grid_voxel_count(),
                            o.dims().iter().product(),
                        ));
                    }
                }
                if positions.len() != n {
                    return Err(mismatch("voxel positions vs voxels", n, positions.len()));
                }
                if raster.texels.len() != raster.width * raster.height || raster.texels.is_empty() {
                    return Err(mismatch(
                        "raster texels vs width × height",
                        raster.width * raster.height,
                        raster.texels.len(),
                    ));
                }
                Prepared::Position {
                    positions,
                    raster,
                    texels: fix(&raster.texels),
                    filter,
                    skip,
                }
            }
            Mode::NearestVoxel { labels, colours } => {
                if labels.len() != n {
                    return Err(mismatch("labels vs voxels", n, labels.len()));
                }
                // Labels past the palette are transparent (looked up, never padded to: a label
                // may be as large as 2³¹).
                let table: Vec<[f32; 4]> = fix(colours);
                Prepared::NearestVoxel { labels, table }
            }
        })
    }
}

/// Per-thread buffers of one chunk of samples.
struct Scratch {
    points: Vec<[f32; 3]>,
    ctxs: Vec<CellContext>,
    samples: Vec<f32>,
    ids: Vec<u32>,
    colours: Vec<[f32; 4]>,
    /// A cell verdict's padded rows (its centre and corners).
    verdict: Vec<f32>,
    /// The current ray's cells left to search without a verdict, and how many cells in a row
    /// the thread's verdicts have failed: verdicts back off where they keep failing (a TF of
    /// many colours) and resume at once where one succeeds.
    backoff: (u32, u32),
}

impl Scratch {
    fn new(stride: usize) -> Self {
        Self {
            points: vec![[0.0; 3]; MAX_CHUNK],
            ctxs: vec![CellContext::default(); MAX_CHUNK],
            // Padding lanes are never written, so they stay zero as the backends require.
            samples: vec![0.0; MAX_CHUNK * stride.max(1)],
            ids: vec![0; MAX_CHUNK],
            colours: vec![[0.0; 4]; MAX_CHUNK],
            verdict: vec![0.0; 9 * stride],
            backoff: (0, 0),
        }
    }
}

/// What full mode reads per sample.
struct FullData<'a> {
    backend: &'a dyn NearestLandmark,
    attrs: &'a [f32],
    channels: usize,
    stride: usize,
}

impl FullData<'_> {
    /// Interpolates the samples whose cell the backend needs; returns how many.
    fn interpolate_chunk(&self, ctxs: &[CellContext], samples: &mut [f32]) -> u64 {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                return unsafe { self.interpolate_chunk_avx2(ctxs, samples) };
            }
        }
        self.interpolate_chunk_generic(ctxs, samples)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn interpolate_chunk_avx2(&self, ctxs: &[CellContext], samples: &mut [f32]) -> u64 {
        // The generic loop compiled for 256-bit lanes; same arithmetic, same values.
        self.interpolate_chunk_generic(ctxs, samples)
    }

    #[inline(always)]
    fn interpolate_chunk_generic(&self, ctxs: &[CellContext], samples: &mut [f32]) -> u64 {
        let mut count = 0;
        for (ctx, out) in ctxs.iter().zip(samples.chunks_exact_mut(self.stride)) {
            if self.backend.needs_sample(ctx) {
                interpolate(self.attrs, self.channels, ctx, out);
                count += 1;
            }
        }
        count
    }
}

/// Nanosecond lap timer: one clock read per stage boundary.
struct Lap(Instant);

impl Lap {
    #[inline]
    fn lap(&mut self, into: &mut u64) {
        let now = Instant::now();
        *into += now.duration_since(self.0).as_nanos() as u64;
        self.0 = now;
    }
}

/// Everything one ray needs, shared by all pixels of the frame.
struct Marcher<'a> {
    grid: Grid<'a>,
    prepared: Prepared<'a>,
    step: f32,
    terminate: Option<f32>,
    record: bool,
    /// Whether cell verdicts may settle samples (off while recording every sample's
    /// landmark, and for a pick, which reports the landmark).
    settle: bool,
}

impl Marcher<'_> {
    /// Marches one ray (voxel-coordinate origin `o`, unit direction `d`) and returns its
    /// premultiplied RGBA; appends the ids of its samples to `ids` when recording.
    fn march(
        &self,
        o: Vec3,
        d: Vec3,
        s: &mut Scratch,
        stats: &mut RenderStats,
        ids: &mut Vec<u32>,
        lap: &mut Lap,
    ) -> [f32; 4] {
        self.march_until(o, d, s, stats, ids, lap, |_, _, _| false)
    }

    /// [`Self::march`], calling `stop(k, s, i)` after compositing sample `k` of the ray (entry
    /// `i` of the chunk in `s`); the ray ends when it returns true.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn march_until(
        &self,
        o: Vec3,
        d: Vec3,
        s: &mut Scratch,
        stats: &mut RenderStats,
        ids: &mut Vec<u32>,
        lap: &mut Lap,
        mut stop: impl FnMut(u64, &Scratch, usize) -> bool,
    ) -> [f32; 4] {
        let mut acc = [0.0f32; 4];
        let Some((t0, t1)) = self.grid.intersect(o, d) else {
            lap.lap(&mut stats.ray_setup_ns);
            return acc;
        };
        stats.rays_hit += 1;
        let n = (((t1 - t0) as f64 / self.step as f64) - 0.5)
            .ceil()
            .max(0.0) as u64;
        let (mut k, mut n) = self.grid.sample_range(o, d, t0, n, self.step);
        if let Some(clip) = &self.grid.clip {
            let (c0, c1) = clip.sample_range(o.into(), d.into(), t0, self.step);
            (k, n) = (k.max(c0), n.min(c1).max(k.max(c0)));
        }
        lap.lap(&mut stats.ray_setup_ns);
        let mut previous = None;
        // A ray starts judging at once; the run of failures carries over from the thread's
        // rays before (a TF whose verdicts keep failing does so on every ray).
        s.backoff.0 = 0;
        let mut chunk = if self.terminate.is_some() {
            FIRST_CHUNK
        } else {
            MAX_CHUNK
        };
        let skip = self.prepared.skip();
        while k < n {
            if let Some(occupancy) = skip {
                let next = self.next_occupied(occupancy, o, d, t0, k, n);
                stats.skipped += next - k;
                k = next;
                if k >= n {
                    break;
                }
            }
            let m = chunk.min((n - k) as usize);
            for (i, p) in s.points[..m].iter_mut().enumerate() {
                let t = sample_t(t0, k + i as u64, self.step);
                *p = (o + d * t).into();
            }
            self.classify(m, s, &mut previous, stats, lap);
            let mut done = false;
            for i in 0..m {
                let c = s.colours[i];
                let rest = 1.0 - acc[3];
                acc[0] += rest * c[0];
                acc[1] += rest * c[1];
                acc[2] += rest * c[2];
                acc[3] += rest * c[3];
                stats.samples += 1;
                if self.record {
                    ids.push(s.ids[i]);
                }
                if self.terminate.is_some_and(|tau| acc[3] >= tau) {
                    stats.terminated_early += 1;
                    done = true;
                    break;
                }
                if stop(k + i as u64, s, i) {
                    done = true;
                    break;
                }
            }
            lap.lap(&mut stats.compositing_ns);
            if done {
                break;
            }
            k += m as u64;
            chunk = (chunk * 2).min(MAX_CHUNK);
        }
        acc
    }

    /// Whether full-data rays skip the cells whose candidate sets show nothing: when the
    /// backend has such sets and the frame does not record every sample's landmark (a
    /// skipped sample has none, and the reference comparison counts them all).
    fn skips_full(&self, data: &FullData<'_>) -> bool {
        !self.record && data.backend.has_cell_candidates()
    }

    /// Interpolation and classification of the first `m` points of `s`: fills `s.colours`
    /// (premultiplied, corrected) and `s.ids`.
    #[inline]
    fn classify(
        &self,
        m: usize,
        s: &mut Scratch,
        previous: &mut Option<u32>,
        stats: &mut RenderStats,
        lap: &mut Lap,
    ) {
        match &self.prepared {
            Prepared::Full {
                data,
                table,
                settling: Some(settling),
                ..
            } if self.settle => {
                self.classify_settled(data, (table, settling), m, s, previous, stats, lap);
            }
            Prepared::Full {
                data,
                table,
                visible,
                shows_any,
                ..
            } if self.grid.cells.is_masked() || self.skips_full(data) => {
                let skip = self.skips_full(data).then_some(Visibility {
                    visible,
                    shows_any: *shows_any,
                });
                self.classify_sparse_full(data, (table, skip), m, s, previous, stats, lap);
            }
            Prepared::Full { data, table, .. } => {
                for (ctx, p) in s.ctxs[..m].iter_mut().zip(&s.points[..m]) {
                    *ctx = self.grid.cells.cells.context(*p);
                }
                let samples = &mut s.samples[..m * data.stride];
                stats.interpolated += data.interpolate_chunk(&s.ctxs[..m], samples);
                lap.lap(&mut stats.interpolation_ns);
                data.backend
                    .nearest_batch(samples, &s.ctxs[..m], &mut s.ids[..m], *previous);
                *previous = Some(s.ids[m - 1]);
                for (c, &id) in s.colours[..m].iter_mut().zip(&s.ids[..m]) {
                    *c = table[id as usize];
                }
                lap.lap(&mut stats.classify_ns);
            }
            Prepared::Position {
                positions,
                raster,
                texels,
                filter,
                skip,
            } => {
                let mut uv = [[0.0f32; 2]; MAX_CHUNK];
                let mut empty = [false; MAX_CHUNK];
                for ((q, p), out) in uv[..m].iter_mut().zip(&s.points[..m]).zip(&mut empty) {
                    let Some(ctx) = self.grid.cells.context(*p) else {
                        *out = true;
                        continue;
                    };
                    if skip.is_some_and(|o| !o.cell(ctx.cell)) {
                        *out = true;
                        continue;
                    }
                    stats.interpolated += 1;
                    let mut e = [0.0f32; 2];
                    for (&c, &w) in ctx.corners.iter().zip(&ctx.weights) {
                        let pos = positions[c as usize];
                        e[0] += w * pos[0];
                        e[1] += w * pos[1];
                    }
                    *q = e;
                }
                lap.lap(&mut stats.interpolation_ns);
                for ((c, q), &out) in s.colours[..m].iter_mut().zip(&uv[..m]).zip(&empty) {
                    *c = [0.0; 4];
                    if out {
                        continue;
                    }
                    if let Some(taps) = raster.taps(*q, *filter) {
                        for (t, w) in taps {
                            let x = texels[t];
                            for (o, v) in c.iter_mut().zip(x) {
                                *o += w * v;
                            }
                        }
                    }
                }
                lap.lap(&mut stats.classify_ns);
            }
            Prepared::NearestVoxel { labels, table } => {
                lap.lap(&mut stats.interpolation_ns);
                for ((c, id), p) in s.colours[..m]
                    .iter_mut()
                    .zip(&mut s.ids[..m])
                    .zip(&s.points[..m])
                {
                    let Some(row) = self.grid.cells.nearest_row(*p) else {
                        (*id, *c) = (EMPTY_SAMPLE, [0.0; 4]);
                        continue;
                    };
                    *id = row;
                    *c = table
                        .get(labels[row as usize] as usize)
                        .copied()
                        .unwrap_or([0.0; 4]);
                }
                lap.lap(&mut stats.classify_ns);
            }
        }
    }
}

impl Marcher<'_> {
    /// The first sample from `k` on (before `n`) whose brick holds an occupied cell: each
    /// empty brick is left at once, at the first sample past its exit face less a margin that
    /// absorbs the rounding of sample positions, then the landing sample's brick is looked up
    /// as the classification will see it. Every sample passed over lies in an empty brick.
    fn next_occupied(
        &self,
        occupancy: &Occupancy,
        o: Vec3,
        d: Vec3,
        t0: f32,
        mut k: u64,
        n: u64,
    ) -> u64 {
        let dims = occupancy.dims();
        let bricks = dims.map(|n| n.div_ceil(BRICK));
        // The cell index per axis as VoxelGrid::context takes it (clamped to the grid).
        let cell = |x: f32, dim: usize| {
            let hi = dim - 1;
            if hi == 0 {
                0
            } else {
                (x.clamp(0.0, hi as f32) as usize).min(hi - 1)
            }
        };
        while k < n {
            let p: [f32; 3] = (o + d * sample_t(t0, k, self.step)).into();
            let b = [0, 1, 2].map(|a| cell(p[a], dims[a]) / BRICK);
            if occupancy.brick(b) {
                return k;
            }
            let mut exit = f64::INFINITY;
            for a in 0..3 {
                // The last brick along an axis holds every point past the grid (clamped), the
                // first every point before it: no exit face there.
                let face = if d[a] > 0.0 && b[a] + 1 < bricks[a] {
                    ((b[a] + 1) * BRICK) as f64
                } else if d[a] < 0.0 && b[a] > 0 {
                    (b[a] * BRICK) as f64
                } else {
                    continue;
                };
                exit = exit.min((face - o[a] as f64) / d[a] as f64);
            }
            if !exit.is_finite() {
                return n;
            }
            let scale = 1.0 + o.abs().max_element() as f64 + exit.abs();
            let margin = 1e-4 * scale;
            let target = ((exit - margin - t0 as f64) / self.step as f64 - 0.5).ceil();
            k = (target.max(0.0) as u64).max(k + 1).min(n);
        }
        n
    }

    /// Full mode in a masked volume, or with empty-space skipping (`visible`: per landmark,
    /// whether it shows): the samples in the foreground, and in cells whose candidate set
    /// holds a visible landmark, are interpolated and searched as one batch (so a backend
    /// sees consecutive samples of the ray); the others are transparent with id
    /// [`EMPTY_SAMPLE`]. Skipping changes no pixel: the set holds each sample's exact nearest
    /// landmark, so a cell whose set shows nothing has only transparent samples.
    #[allow(clippy::too_many_arguments)]
    fn classify_sparse_full(
        &self,
        data: &FullData<'_>,
        (table, visible): (&[[f32; 4]], Option<Visibility<'_>>),
        m: usize,
        s: &mut Scratch,
        previous: &mut Option<u32>,
        stats: &mut RenderStats,
        lap: &mut Lap,
    ) {
        let mut slots = [0usize; MAX_CHUNK];
        let mut inside = 0;
        // Consecutive samples mostly share a cell: its verdict is kept. Under a TF that shows
        // no landmark no set needs building.
        let mut last: Option<(u32, bool)> = None;
        for (i, p) in s.points[..m].iter().enumerate() {
            let Some(ctx) = self.grid.cells.context(*p) else {
                continue;
            };
            if let Some(Visibility { visible, shows_any }) = visible {
                let shows = shows_any
                    && match last {
                        Some((cell, shows)) if cell == ctx.cell => shows,
                        _ => {
                            let shows = data
                                .backend
                                .cell_candidates(ctx.cell)
                                .is_none_or(|set| set.iter().any(|&l| visible[l as usize]));
                            last = Some((ctx.cell, shows));
                            shows
                        }
                    };
                if !shows {
                    continue;
                }
            }
            s.ctxs[inside] = ctx;
            slots[inside] = i;
            inside += 1;
        }
        let samples = &mut s.samples[..inside * data.stride];
        stats.interpolated += data.interpolate_chunk(&s.ctxs[..inside], samples);
        lap.lap(&mut stats.interpolation_ns);
        let mut found = [0u32; MAX_CHUNK];
        if inside > 0 {
            data.backend
                .nearest_batch(samples, &s.ctxs[..inside], &mut found[..inside], *previous);
            *previous = Some(found[inside - 1]);
        }
        s.colours[..m].fill([0.0; 4]);
        s.ids[..m].fill(EMPTY_SAMPLE);
        for (&slot, &id) in slots[..inside].iter().zip(&found[..inside]) {
            s.ids[slot] = id;
            s.colours[slot] = table[id as usize];
        }
        lap.lap(&mut stats.classify_ns);
    }
}

impl Marcher<'_> {
    /// Full mode with the tree backend's cell verdicts: a sample whose cell is settled (every
    /// sample the cell can hold has its exact answer in the class of the ray's previous
    /// answer, [`LandmarkTree::settles`]) takes that class's colour without interpolation or
    /// search. A cell the previous answer does not settle has its first sample searched, and
    /// is judged once more by that answer when its class differs; the rest of an unsettled
    /// cell is searched. The class's landmarks share their colour bit for bit, so no pixel
    /// changes.
    #[allow(clippy::too_many_arguments)]
    fn classify_settled(
        &self,
        data: &FullData<'_>,
        (table, settling): (&[[f32; 4]], &Settling<'_>),
        m: usize,
        s: &mut Scratch,
        previous: &mut Option<u32>,
        stats: &mut RenderStats,
        lap: &mut Lap,
    ) {
        s.colours[..m].fill([0.0; 4]);
        s.ids[..m].fill(EMPTY_SAMPLE);
        let mut counts = (0u64, 0u64);
        // The current cell and its verdict: `Some(h)` settled in `h`'s class, `None` searched.
        let mut cell: Option<(u32, Option<u32>)> = None;
        for i in 0..m {
            let Some(ctx) = self.grid.cells.context(s.points[i]) else {
                continue;
            };
            let settled = match cell {
                Some((c, v)) if c == ctx.cell => v,
                _ if let Some(v) = settling.known(ctx.cell) => {
                    cell = Some((ctx.cell, v));
                    v
                }
                _ if s.backoff.0 > 0 => {
                    s.backoff.0 -= 1;
                    cell = Some((ctx.cell, None));
                    None
                }
                _ => {
                    stats.cells_judged += 1;
                    let v = previous.filter(|&h| settling.settles(data, &ctx, h, &mut s.verdict));
                    cell = Some((ctx.cell, v));
                    if v.is_none() {
                        let id =
                            settling.search(data, &ctx, &mut s.samples, *previous, &mut counts);
                        stats.interpolated += 1;
                        (s.ids[i], s.colours[i]) = (id, table[id as usize]);
                        // Judged again by its own answer at a ray's start, or where a ray has
                        // just crossed into another class (not amid a run of failures).
                        let crossed = previous
                            .is_none_or(|h| s.backoff.1 == 0 && !settling.same_class(h, id));
                        let retry = crossed && settling.settles(data, &ctx, id, &mut s.verdict);
                        cell = Some((ctx.cell, retry.then_some(id)));
                        // Unsettled is kept only once the cell's own answer has been tried: a
                        // verdict that failed on another class's hint says little.
                        if crossed {
                            settling.remember(ctx.cell, retry.then_some(id));
                        }
                        s.backoff = if retry {
                            (0, 0)
                        } else {
                            // One failure is a boundary crossed; a run of them, a TF of many
                            // colours: 0, 1, 2, 4, … cells without a verdict.
                            let streak = s.backoff.1.saturating_add(1);
                            let skip = match streak {
                                1 => 0,
                                n => (1u32 << (n - 2).min(31)).min(MAX_BACKOFF),
                            };
                            (skip, streak)
                        };
                        *previous = Some(id);
                        continue;
                    }
                    settling.remember(ctx.cell, v);
                    s.backoff = (0, 0);
                    v
                }
            };
            if let Some(h) = settled {
                s.colours[i] = table[h as usize];
                stats.settled += 1;
                continue;
            }
            let id = settling.search(data, &ctx, &mut s.samples, *previous, &mut counts);
            stats.interpolated += 1;
            (s.ids[i], s.colours[i]) = (id, table[id as usize]);
            *previous = Some(id);
        }
        settling.tree.add_counts(counts);
        lap.lap(&mut stats.classify_ns);
    }
}

/// The tree backend's landmarks and tree, with the frame's colour classes summarised over it:
/// landmarks whose corrected, premultiplied colours are equal bit for bit share a class.
struct Settling<'a> {
    landmarks: &'a LandmarkSet,
    tree: &'a LandmarkTree,
    classes: TreeClasses,
    /// Per grid cell, what the frame's verdicts found: [`UNJUDGED`], [`UNSETTLED`] (no
    /// verdict settled it, after a retry with the cell's own answer), or `h + 2` for a cell
    /// settled in landmark `h`'s class. A settled cell is settled for every ray (the verdict
    /// is a fact about the cell, whatever hint proved it), so rays share them; which ray
    /// judges first changes only the time, never a pixel.
    verdicts: Vec<AtomicU32>,
}

/// A cell no verdict has judged yet.
const UNJUDGED: u32 = 0;
/// A cell whose verdicts failed.
const UNSETTLED: u32 = 1;

impl<'a> Settling<'a> {
    fn new(
        landmarks: &'a LandmarkSet,
        tree: &'a LandmarkTree,
        table: &[[f32; 4]],
        cells: usize,
    ) -> Self {
        let mut seen = std::collections::HashMap::new();
        let class_of: Vec<u32> = table
            .iter()
            .map(|c| {
                let next = seen.len() as u32;
                *seen.entry(c.map(f32::to_bits)).or_insert(next)
            })
            .collect();
        Self {
            landmarks,
            tree,
            classes: tree.classes(&class_of),
            verdicts: (0..cells).map(|_| AtomicU32::new(UNJUDGED)).collect(),
        }
    }

    /// What an earlier verdict found for `cell`: `Some(Some(h))` settled in `h`'s class,
    /// `Some(None)` unsettled, `None` not judged.
    #[inline]
    fn known(&self, cell: u32) -> Option<Option<u32>> {
        match self.verdicts.get(cell as usize)?.load(Ordering::Relaxed) {
            UNJUDGED => None,
            UNSETTLED => Some(None),
            v => Some(Some(v - 2)),
        }
    }

    /// Records a verdict on `cell`; a failure never overwrites a success.
    #[inline]
    fn remember(&self, cell: u32, settled: Option<u32>) {
        let Some(slot) = self.verdicts.get(cell as usize) else {
            return;
        };
        match settled {
            Some(h) if h < u32::MAX - 2 => slot.store(h + 2, Ordering::Relaxed),
            Some(_) => {}
            None => {
                let _ = slot.compare_exchange(
                    UNJUDGED,
                    UNSETTLED,
                    Ordering::Relaxed,
                    Ordering::Relaxed,
                );
            }
        }
    }

    /// Whether `ctx`'s cell is settled in `hint`'s class.
    #[inline]
    fn settles(
        &self,
        data: &FullData<'_>,
        ctx: &CellContext,
        hint: u32,
        scratch: &mut [f32],
    ) -> bool {
        let d = data.channels;
        // A cell's inside corners are its context's distinct rows (an outside corner repeats
        // an inside one's).
        let mut rows = [0u32; 8];
        let mut k = 0;
        for &r in &ctx.corners {
            if !rows[..k].contains(&r) {
                rows[k] = r;
                k += 1;
            }
        }
        let corners: [&[f32]; 8] = rows.map(|r| &data.attrs[r as usize * d..(r as usize + 1) * d]);
        self.tree
            .settles(self.landmarks, &self.classes, &corners[..k], hint, scratch)
    }

    /// Whether landmarks `a` and `b` share a class.
    fn same_class(&self, a: u32, b: u32) -> bool {
        self.classes.of(a) == self.classes.of(b)
    }

    /// The exact answer of the sample `ctx` interpolates (into `buffer`), counting the
    /// search into `counts` (searches, lanes scanned).
    #[inline]
    fn search(
        &self,
        data: &FullData<'_>,
        ctx: &CellContext,
        buffer: &mut [f32],
        hint: Option<u32>,
        counts: &mut (u64, u64),
    ) -> u32 {
        let sample = &mut buffer[..data.stride];
        interpolate(data.attrs, data.channels, ctx, sample);
        let ((id, _), lanes) = self.tree.nearest_counted(self.landmarks, sample, hint);
        counts.0 += 1;
        counts.1 += lanes;
        id
    }
}

/// Which landmarks show under the frame's TF, for full-data empty-space skipping.
#[derive(Clone, Copy)]
struct Visibility<'a> {
    /// Per landmark: whether its colour adds anything.
    visible: &'a [bool],
    /// Whether any landmark does.
    shows_any: bool,
}

struct TileOut {
    x0: u32,
    y0: u32,
    w: u32,
    pixels: Vec<[u8; 3]>,
    counts: Vec<usize>,
    ids: Vec<u32>,
    stats: RenderStats,
    /// The pool thread that rendered the tile (`None` outside a pool).
    thread: Option<usize>,
}

impl<'a> Marcher<'a> {
    /// The marcher and pixel-to-ray mapping of a frame, after checking its settings.
    fn new(
        volume: &'a Volume,
        camera: &Camera,
        mode: &Mode<'a>,
        settings: &RenderSettings,
    ) -> Result<(Self, super::camera::RayGenerator), RenderError> {
        check_settings(settings)?;
        let dims = volume.dims();
        check_step(settings.step, dims).map_err(RenderError::BadSettings)?;
        let rays = camera.rays(settings.width, settings.height)?;
        if let Some(clip) = &settings.clip {
            clip.check(dims).map_err(RenderError::BadSettings)?;
        }
        let marcher = Marcher {
            grid: Grid {
                clip: settings.clip,
                ..Grid::of(volume)
            },
            prepared: Prepared::new(volume, mode, settings.step)?,
            step: settings.step,
            terminate: (settings.early_termination < 1.0).then_some(settings.early_termination),
            record: settings.record_samples && !matches!(mode, Mode::Position { .. }),
            settle: !settings.record_samples,
        };
        Ok((marcher, rays))
    }
}

/// The first visible sample of one pixel's ray: what a click on that pixel picks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Pick {
    /// The pixel (x, y), row 0 at the top.
    pub pixel: [u32; 2],
    /// The sample's index along the ray, counted from the volume's entry.
    pub sample: u64,
    /// Its position in voxel coordinates (voxel `i`'s centre at `i`).
    pub point: [f32; 3],
    /// Its nearest voxel.
    pub voxel: [usize; 3],
    /// Its landmark in full mode (its voxel's row in nearest-voxel mode); `None` in position
    /// mode, whose samples have a 2D position instead.
    pub landmark: Option<u32>,
    /// Its opacity after the step correction, above 0 by definition.
    pub opacity: f32,
}

/// The first sample along pixel `pixel`'s ray whose colour is not fully transparent, as
/// [`render`] would composite it (same samples, clip box, mask and early termination);
/// `None` when every sample of the ray is transparent or it misses the volume.
pub fn pick(
    volume: &Volume,
    camera: &Camera,
    mode: &Mode<'_>,
    settings: &RenderSettings,
    pixel: [u32; 2],
) -> Result<Option<Pick>, RenderError> {
    let (mut marcher, rays) = Marcher::new(volume, camera, mode, settings)?;
    marcher.settle = false;
    if pixel[0] >= settings.width || pixel[1] >= settings.height {
        return Err(RenderError::BadSettings(format!(
            "pixel {},{} lies outside the {}×{} image",
            pixel[0], pixel[1], settings.width, settings.height
        )));
    }
    let spacing = Vec3::from(volume.spacing());
    let (o, dir) = rays.ray(pixel[0], pixel[1]);
    let (ov, dv) = (o / spacing - Vec3::splat(0.5), (dir / spacing).normalize());
    let mut scratch = Scratch::new(padded_len(volume.channel_count()));
    let (mut stats, mut lap, mut ids) = (RenderStats::default(), Lap(Instant::now()), Vec::new());
    let dims = volume.dims();
    let full = !matches!(mode, Mode::Position { .. });
    let mut found = None;
    marcher.march_until(
        ov,
        dv,
        &mut scratch,
        &mut stats,
        &mut ids,
        &mut lap,
        |k, s, i| {
            let c = s.colours[i];
            if c[3] <= 0.0 {
                return false;
            }
            let p = s.points[i];
            found = Some(Pick {
                pixel,
                sample: k,
                point: p,
                voxel: std::array::from_fn(|a| (p[a].round().max(0.0) as usize).min(dims[a] - 1)),
                landmark: full.then_some(s.ids[i]),
                opacity: c[3],
            });
            true
        },
    );
    Ok(found)
}

/// Renders one frame of `volume` seen by `camera`, coloured by `mode`.
pub fn render(
    volume: &Volume,
    camera: &Camera,
    mode: &Mode<'_>,
    settings: &RenderSettings,
) -> Result<Frame, RenderError> {
    let clock = Instant::now();
    let (marcher, rays) = Marcher::new(volume, camera, mode, settings)?;
    let spacing = Vec3::from(volume.spacing());
    let stride = padded_len(volume.channel_count());
    let (w, h) = (settings.width, settings.height);
    let tiles: Vec<(u32, u32)> = (0..h.div_ceil(TILE))
        .flat_map(|ty| (0..w.div_ceil(TILE)).map(move |tx| (tx * TILE, ty * TILE)))
        .collect();
    let bg = settings.background;
    let outs: Vec<TileOut> = tiles
        .par_iter()
        .map_init(
            || Scratch::new(stride),
            |scratch, &(x0, y0)| {
                let (tw, th) = (TILE.min(w - x0), TILE.min(h - y0));
                let mut out = TileOut {
                    x0,
                    y0,
                    w: tw,
                    pixels: Vec::with_capacity((tw * th) as usize),
                    counts: Vec::new(),
                    ids: Vec::new(),
                    stats: RenderStats::default(),
                    thread: rayon::current_thread_index(),
                };
                let mut lap = Lap(Instant::now());
                for y in y0..y0 + th {
                    for x in x0..x0 + tw {
                        let (o, dir) = rays.ray(x, y);
                        // World → voxel coordinates; the direction is renormalised there so
                        // that arc length is measured in voxels.
                        let ov = o / spacing - Vec3::splat(0.5);
                        let dv = (dir / spacing).normalize();
                        let before = out.ids.len();
                        let c =
                            marcher.march(ov, dv, scratch, &mut out.stats, &mut out.ids, &mut lap);
                        out.stats.rays += 1;
                        if marcher.record {
                            out.counts.push(out.ids.len() - before);
                        }
                        let rest = 1.0 - c[3];
                        out.pixels.push(std::array::from_fn(|i| {
                            ((c[i] + rest * bg[i]).clamp(0.0, 1.0) * 255.0).round() as u8
                        }));
                    }
                }
                out
            },
        )
        .collect();
    let mut image = RgbImage::new(w, h);
    let mut stats = RenderStats::default();
    for t in &outs {
        stats.add(&t.stats);
        for (i, px) in t.pixels.iter().enumerate() {
            let (x, y) = (t.x0 + i as u32 % t.w, t.y0 + i as u32 / t.w);
            image.put_pixel(x, y, image::Rgb(*px));
        }
    }
    let samples = settings.record_samples.then(|| gather_ids(&outs, w, h));
    stats.wall_seconds = clock.elapsed().as_secs_f64();
    // The threads that rendered tiles, not the pool's size: a frame of one tile runs on one.
    let mut ran: Vec<Option<usize>> = outs.iter().map(|t| t.thread).collect();
    ran.sort_unstable();
    ran.dedup();
    stats.threads = ran.len().max(1);
    Ok(Frame {
        image,
        stats,
        samples,
    })
}

/// Reorders the tiles' sample ids into row-major pixel order.
fn gather_ids(outs: &[TileOut], w: u32, h: u32) -> SampleIds {
    let pixels = (w * h) as usize;
    let mut counts = vec![0usize; pixels];
    let mut starts = Vec::with_capacity(outs.len());
    for t in outs {
        let mut at = 0;
        let mut tile_starts = Vec::with_capacity(t.counts.len());
        for (i, &c) in t.counts.iter().enumerate() {
            let (x, y) = (t.x0 + i as u32 % t.w, t.y0 + i as u32 / t.w);
            counts[(y * w + x) as usize] = c;
            tile_starts.push(at);
            at += c;
        }
        starts.push(tile_starts);
    }
    let mut offsets = Vec::with_capacity(pixels + 1);
    offsets.push(0);
    for c in &counts {
        offsets.push(offsets.last().copied().unwrap_or(0) + c);
    }
    let mut ids = vec![0u32; *offsets.last().unwrap_or(&0)];
    for (t, tile_starts) in outs.iter().zip(&starts) {
        for (i, (&c, &s)) in t.counts.iter().zip(tile_starts).enumerate() {
            let (x, y) = (t.x0 + i as u32 % t.w, t.y0 + i as u32 / t.w);
            let at = offsets[(y * w + x) as usize];
            ids[at..at + c].copy_from_slice(&t.ids[s..s + c]);
        }
    }
    SampleIds { offsets, ids }
}
