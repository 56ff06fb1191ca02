//! Frame settings and their bounds, shared by the CPU renderer and the viewer's GPU one: the
//! step and its limits, the ray parameter of each sample, and the step-corrected opacity.

use super::RenderError;
use crate::tf::Rgba;

/// The default step, in voxels (the thesis setting).
pub const DEFAULT_STEP: f32 = 0.5;
/// Rays stop once their accumulated opacity reaches this.
pub const DEFAULT_EARLY_TERMINATION: f32 = 0.99;
/// Largest image side.
pub const MAX_IMAGE_SIDE: u32 = 16384;
/// Smallest step, in voxels: below it a ray takes thousands of samples per voxel, and a step
/// near 0 would take effectively forever.
pub const MIN_STEP: f32 = 1e-3;
/// Most samples one ray may take (2²⁴): the longest path through the box divided by the step
/// must stay below it, so every frame is bounded. The GPU caps its rays at the same count.
pub const MAX_SAMPLES_PER_RAY: u64 = 1 << 24;

/// The `k`-th sample's ray parameter, `t0 + (k + ½)·step`, computed in f64 so that it keeps
/// advancing past 2²⁴ samples, where `k as f32` would stop changing.
#[inline]
pub fn sample_t(t0: f32, k: u64, step: f32) -> f32 {
    (t0 as f64 + (k as f64 + 0.5) * step as f64) as f32
}

/// Checks `step` against the bounds every renderer shares: finite, at least [`MIN_STEP`], and
/// at most [`MAX_SAMPLES_PER_RAY`] samples along the longest path through a `dims` box.
pub fn check_step(step: f32, dims: [usize; 3]) -> Result<(), String> {
    if !(step.is_finite() && step >= MIN_STEP) {
        return Err(format!(
            "step {step} voxels (must be finite and at least {MIN_STEP})"
        ));
    }
    let diagonal = dims
        .iter()
        .map(|&d| (d as f64 + 1.0).powi(2))
        .sum::<f64>()
        .sqrt();
    let samples = (diagonal / step as f64).ceil();
    if samples > MAX_SAMPLES_PER_RAY as f64 {
        return Err(format!(
            "step {step} voxels would take up to {samples:.0} samples per ray through this \
             {}×{}×{} volume (at most {MAX_SAMPLES_PER_RAY}); use a step of at least {:.4}",
            dims[0],
            dims[1],
            dims[2],
            diagonal / MAX_SAMPLES_PER_RAY as f64
        ));
    }
    Ok(())
}

/// Frame settings besides camera and mode.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RenderSettings {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Step between samples in voxels, at least [`MIN_STEP`].
    pub step: f32,
    /// Accumulated opacity at which a ray stops, in (0, 1]; 1.0 never stops a ray early.
    pub early_termination: f32,
    /// RGB behind the volume.
    pub background: [f32; 3],
    /// Keep the landmark (full mode) or voxel (nearest-voxel mode) of every composited sample,
    /// for [`super::metrics::sample_agreement`].
    pub record_samples: bool,
    /// The box of voxels the rays see (`None`: the whole volume).
    pub clip: Option<ClipBox>,
}

/// An axis-aligned box of voxels, `lo[a]..hi[a]` per axis: rays take only the samples whose
/// nearest voxel lies inside, so the rest of the volume is cut away.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ClipBox {
    /// First voxel kept per axis.
    pub lo: [usize; 3],
    /// One past the last voxel kept per axis.
    pub hi: [usize; 3],
}

impl ClipBox {
    /// The whole grid `dims`.
    pub fn whole(dims: [usize; 3]) -> Self {
        Self {
            lo: [0; 3],
            hi: dims,
        }
    }

    /// The box of per-axis ranges `spec` (`--clip`'s, as `--crop` writes them; an open end is
    /// the grid's edge) on the grid `dims`, checked.
    pub fn resolve(
        spec: &crate::volume::region::CropSpec,
        dims: [usize; 3],
    ) -> Result<Self, String> {
        let clip = Self {
            lo: std::array::from_fn(|a| spec[a].0.unwrap_or(0)),
            hi: std::array::from_fn(|a| spec[a].1.unwrap_or(dims[a])),
        };
        clip.check(dims)?;
        Ok(clip)
    }

    /// The box in voxel coordinates (voxel i's centre at i): `lo − ½ .. hi − ½` per axis.
    pub fn voxel_bounds(&self) -> ([f32; 3], [f32; 3]) {
        (
            self.lo.map(|v| v as f32 - 0.5),
            self.hi.map(|v| v as f32 - 0.5),
        )
    }

    /// Checks the box against the grid `dims`: non-empty on each axis and inside the grid.
    pub fn check(&self, dims: [usize; 3]) -> Result<(), String> {
        for a in 0..3 {
            if self.lo[a] >= self.hi[a] || self.hi[a] > dims[a] {
                return Err(format!(
                    "clip box: the {} range {}:{} is empty or leaves the grid's 0:{}",
                    ["x", "y", "z"][a],
                    self.lo[a],
                    self.hi[a],
                    dims[a]
                ));
            }
        }
        Ok(())
    }

    /// The samples `k0..k1` (of step `step`, from the box entry `t0`) whose positions lie in
    /// the box, for the ray `o + t·d`; the CPU and GPU renderers share this rule.
    pub fn sample_range(&self, o: [f32; 3], d: [f32; 3], t0: f32, step: f32) -> (u64, u64) {
        let (lo, hi) = self.voxel_bounds();
        let (mut c0, mut c1) = (0.0f32, f32::INFINITY);
        for a in 0..3 {
            if d[a] == 0.0 {
                if o[a] < lo[a] || o[a] > hi[a] {
                    return (0, 0);
                }
                continue;
            }
            let inv = 1.0 / d[a];
            let (ta, tb) = ((lo[a] - o[a]) * inv, (hi[a] - o[a]) * inv);
            c0 = c0.max(ta.min(tb));
            c1 = c1.min(ta.max(tb));
        }
        if c0 >= c1 {
            return (0, 0);
        }
        // Sample k sits at t0 + (k + ½)·step: the first at or after c0, the last at or before c1.
        let k = |t: f32| (t - t0) as f64 / step as f64 - 0.5;
        let k0 = k(c0).ceil().max(0.0);
        let k1 = (k(c1).floor() + 1.0).max(0.0);
        (k0 as u64, (k1 as u64).max(k0 as u64))
    }
}

impl Default for RenderSettings {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
            step: DEFAULT_STEP,
            early_termination: DEFAULT_EARLY_TERMINATION,
            background: [0.0; 3],
            record_samples: false,
            clip: None,
        }
    }
}

/// Straight RGBA → premultiplied RGBA with the opacity corrected for a step of `step` voxels;
/// non-finite values count as 0 and everything is clamped to [0, 1].
pub fn corrected(c: Rgba, step: f32) -> [f32; 4] {
    let clean = |x: f32| {
        if x.is_finite() {
            x.clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    let a = clean(c[3]);
    // 1 − (1 − a)^Δs as −expm1(Δs·ln(1 − a)): exact for tiny a and Δs, where 1 − a rounds to
    // 1 in f32 and the power form gives 0.
    let a = if step == 1.0 {
        a
    } else {
        -(step as f64 * (-(a as f64)).ln_1p()).exp_m1() as f32
    };
    [clean(c[0]) * a, clean(c[1]) * a, clean(c[2]) * a, a]
}

/// Fails with [`RenderError::BadSettings`] when a frame setting is out of range.
pub(super) fn check_settings(s: &RenderSettings) -> Result<(), RenderError> {
    let bad = |why: String| Err(RenderError::BadSettings(why));
    if s.width == 0 || s.height == 0 || s.width > MAX_IMAGE_SIDE || s.height > MAX_IMAGE_SIDE {
        return bad(format!(
            "image size {}×{} (each side must be 1..={MAX_IMAGE_SIDE})",
            s.width, s.height
        ));
    }
    if !(s.step.is_finite() && s.step >= MIN_STEP) {
        return bad(format!(
            "step {} (must be finite and at least {MIN_STEP} voxels)",
            s.step
        ));
    }
    if !(s.early_termination > 0.0 && s.early_termination.is_finite()) {
        return bad(format!(
            "early termination {} (must be in (0, 1]; 1 disables it)",
            s.early_termination
        ));
    }
    if s.background.iter().any(|c| !c.is_finite()) {
        return bad("background colour must be finite".into());
    }
    Ok(())
}
