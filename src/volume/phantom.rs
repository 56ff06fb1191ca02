//! The built-in phantom: a procedural multivariate "tissue" volume with ground-truth labels.
//!
//! It is built to be a fair test of landmark-based transfer functions, not an easy one:
//! large classes and a rare one (< 0.5 % of voxels), thin tubes and a thin shell, a smooth
//! transition zone between two classes, a near-empty background, and two classes whose marker
//! profiles differ in only three channels. Every class has a distinct multi-channel marker
//! profile; voxels get Gaussian noise and a slow spatial drift on top, and each channel has its
//! own gain and offset like real marker intensities, so normalisation matters.
//!
//! Generation is deterministic for a seed and independent of the thread count: each z-slice
//! draws from its own ChaCha stream.

use super::{SpacingUnit, Volume, VolumeError};
use ndarray::Array2;
use rand::{seq::SliceRandom, Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

/// Names of the phantom's ground-truth classes, indexed by label.
pub const CLASS_NAMES: [&str; 7] = [
    "background",
    "tissue_a",
    "tissue_b",
    "shell",
    "vessel",
    "rare_cells",
    "tissue_a_variant",
];

/// Label of the near-empty background.
pub const BACKGROUND: u32 = 0;
/// Large class filling the body's left part.
pub const TISSUE_A: u32 = 1;
/// Large class filling the body's right part; meets [`TISSUE_A`] in a smooth transition zone.
pub const TISSUE_B: u32 = 2;
/// Thin spherical shell inside [`TISSUE_B`].
pub const SHELL: u32 = 3;
/// Thin tubes crossing the body.
pub const VESSEL: u32 = 4;
/// Small rare blobs, well under 0.5 % of the voxels.
pub const RARE_CELLS: u32 = 5;
/// A region inside [`TISSUE_A`] that differs from it in only three channels.
pub const TISSUE_A_VARIANT: u32 = 6;

/// Parameters of the phantom.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PhantomParams {
    /// Grid size (X, Y, Z).
    pub dims: [usize; 3],
    /// Attributes per voxel.
    pub channels: usize,
    /// Random seed: same seed, same volume.
    pub seed: u64,
}

impl PhantomParams {
    /// Default grid (110,592 voxels): `preprocess` builds its hierarchy in under a minute on
    /// two cores, so the first run reaches an interactive TF quickly.
    pub const DEFAULT_DIMS: [usize; 3] = [48, 48, 48];
    /// The thesis's Dataset 1 grid (5,941,250 voxels), for benchmarks.
    pub const THESIS_DIMS: [usize; 3] = [194, 175, 175];
    /// Default attribute count, like the thesis's 26-marker tissue data.
    pub const DEFAULT_CHANNELS: usize = 26;
    /// Default seed.
    pub const DEFAULT_SEED: u64 = 1;
}

impl Default for PhantomParams {
    fn default() -> Self {
        Self {
            dims: Self::DEFAULT_DIMS,
            channels: Self::DEFAULT_CHANNELS,
            seed: Self::DEFAULT_SEED,
        }
    }
}

const NOISE_SD: f32 = 0.04;
const DRIFT_AMPLITUDE: f32 = 0.03;

/// The marker profile (one level per channel, in [0, 1]) of every class.
fn class_profiles(channels: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>> {
    let mut profiles = Vec::with_capacity(CLASS_NAMES.len());
    // Background: almost empty in every channel.
    profiles.push(vec![0.02; channels]);
    let markers_per_class = (channels / 4).max(1);
    let mut order: Vec<usize> = (0..channels).collect();
    for class in 1..CLASS_NAMES.len() as u32 {
        if class == TISSUE_A_VARIANT {
            // Tissue A with three channels moved between low and high.
            let mut p = profiles[TISSUE_A as usize].clone();
            order.shuffle(rng);
            for &c in order.iter().take(3.min(channels)) {
                p[c] = if p[c] < 0.5 { p[c] + 0.6 } else { p[c] - 0.5 };
            }
            profiles.push(p);
            continue;
        }
        let mut p: Vec<f32> = (0..channels).map(|_| rng.random_range(0.08..0.3)).collect();
        order.shuffle(rng);
        for &c in order.iter().take(markers_per_class) {
            p[c] = rng.random_range(0.6..1.0);
        }
        // With one or two channels random marker choices can coincide; spread the levels so
        // that classes still differ.
        if channels <= 2 {
            p[0] = 0.15 + 0.13 * class as f32;
        }
        profiles.push(p);
    }
    profiles
}

/// A segment of a tube's centre line, in normalised [-1, 1]³ coordinates.
#[derive(Clone, Copy)]
struct Segment {
    a: [f32; 3],
    b: [f32; 3],
}

fn distance_to_segment(p: [f32; 3], s: &Segment) -> f32 {
    let ab = [s.b[0] - s.a[0], s.b[1] - s.a[1], s.b[2] - s.a[2]];
    let ap = [p[0] - s.a[0], p[1] - s.a[1], p[2] - s.a[2]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2];
    let t = if len2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = [ap[0] - t * ab[0], ap[1] - t * ab[1], ap[2] - t * ab[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

fn length(p: [f32; 3]) -> f32 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
}

fn sub(p: [f32; 3], c: [f32; 3]) -> [f32; 3] {
    [p[0] - c[0], p[1] - c[1], p[2] - c[2]]
}

/// The phantom's geometry: which class a point belongs to, and how far into the A→B
/// transition it lies.
struct Geometry {
    voxel: f32,
    tubes: Vec<Segment>,
    tube_radius: f32,
    rare_centres: Vec<[f32; 3]>,
    rare_radius: f32,
    shell_centre: [f32; 3],
    shell_radius: f32,
    shell_half_thickness: f32,
    variant_centre: [f32; 3],
    variant_radius: f32,
}

impl Geometry {
    fn new(dims: [usize; 3], rng: &mut ChaCha8Rng) -> Self {
        // Size of one voxel in normalised units along the finest axis, so that thin structures
        // stay at least a voxel or two thick at every grid size.
        let voxel = 2.0 / *dims.iter().max().unwrap() as f32;
        let mut tubes = Vec::new();
        // A helix-like vessel around the z axis and two wandering ones, as polylines.
        let turns = 10;
        for i in 0..turns {
            let t0 = i as f32 / turns as f32;
            let t1 = (i + 1) as f32 / turns as f32;
            let at = |t: f32| {
                let ang = t * std::f32::consts::TAU * 1.25;
                [0.55 * ang.cos(), 0.5 * ang.sin(), -0.7 + 1.4 * t]
            };
            tubes.push(Segment {
                a: at(t0),
                b: at(t1),
            });
        }
        for _ in 0..2 {
            let mut p: [f32; 3] = [
                rng.random_range(-0.6..-0.3),
                rng.random_range(-0.5..0.5),
                rng.random_range(-0.5..0.5),
            ];
            for _ in 0..4 {
                let q = [
                    (p[0] + rng.random_range(0.2..0.35)).min(0.75),
                    (p[1] + rng.random_range(-0.25..0.25)).clamp(-0.6, 0.6),
                    (p[2] + rng.random_range(-0.25..0.25)).clamp(-0.6, 0.6),
                ];
                tubes.push(Segment { a: p, b: q });
                p = q;
            }
        }
        let rare_radius = (0.055f32).max(1.3 * voxel);
        let rare_centres = (0..8)
            .map(|_| {
                [
                    rng.random_range(-0.6..0.6),
                    rng.random_range(-0.5..0.5),
                    rng.random_range(-0.55..0.55),
                ]
            })
            .collect();
        Self {
            voxel,
            tubes,
            tube_radius: (0.03f32).max(1.1 * voxel),
            rare_centres,
            rare_radius,
            shell_centre: [0.4, -0.15, 0.1],
            shell_radius: 0.28,
            shell_half_thickness: (0.025f32).max(0.8 * voxel),
            variant_centre: [-0.45, 0.25, -0.2],
            variant_radius: 0.2,
        }
    }

    /// The label at normalised position `p` and the weight of tissue B in the transition zone.
    fn classify(&self, p: [f32; 3]) -> (u32, f32) {
        let body = (p[0] / 0.88).powi(2) + (p[1] / 0.78).powi(2) + (p[2] / 0.82).powi(2);
        if body > 1.0 {
            return (BACKGROUND, 0.0);
        }
        for c in &self.rare_centres {
            if length(sub(p, *c)) <= self.rare_radius {
                return (RARE_CELLS, 0.0);
            }
        }
        if self
            .tubes
            .iter()
            .any(|s| distance_to_segment(p, s) <= self.tube_radius)
        {
            return (VESSEL, 0.0);
        }
        let r = length(sub(p, self.shell_centre));
        if (r - self.shell_radius).abs() <= self.shell_half_thickness {
            return (SHELL, 0.0);
        }
        if length(sub(p, self.variant_centre)) <= self.variant_radius {
            return (TISSUE_A_VARIANT, 0.0);
        }
        // A smooth logistic transition between A and B about 8 voxels (or 0.12) wide.
        let width = (0.06f32).max(2.0 * self.voxel);
        let w = 1.0 / (1.0 + (-(p[0] - 0.05) / width).exp());
        (if w < 0.5 { TISSUE_A } else { TISSUE_B }, w)
    }
}

/// Generates the phantom. Fails only on zero-sized dims, zero channels, or a size that would
/// not fit in memory.
pub fn generate(params: &PhantomParams) -> Result<Volume, VolumeError> {
    let [nx, ny, nz] = params.dims;
    if params.dims.contains(&0) {
        return Err(VolumeError::ZeroSizedDims { dims: params.dims });
    }
    if params.channels == 0 {
        return Err(VolumeError::InvalidParameter(
            "the phantom needs at least one channel".into(),
        ));
    }
    // In u128 and checked: three usize sides can overflow even u128.
    let voxels = (nx as u128)
        .checked_mul(ny as u128)
        .and_then(|v| v.checked_mul(nz as u128));
    super::check_allocation(
        &format!("a {nx}×{ny}×{nz} phantom with {} channels", params.channels),
        voxels.and_then(|v| v.checked_mul(params.channels as u128 * 4 + 4)),
    )?;
    let voxels = voxels.expect("checked by check_allocation") as usize;
    let d = params.channels;

    let mut setup_rng = ChaCha8Rng::seed_from_u64(params.seed);
    let profiles = class_profiles(d, &mut setup_rng);
    let geometry = Geometry::new(params.dims, &mut setup_rng);
    let gains: Vec<f32> = (0..d)
        .map(|c| 200.0 * (1u32 << (c % 5)) as f32 * setup_rng.random_range(0.8..1.25))
        .collect();
    let offsets: Vec<f32> = (0..d).map(|_| setup_rng.random_range(0.0..50.0)).collect();
    let drift_phase: Vec<[f32; 3]> = (0..d)
        .map(|_| {
            [
                setup_rng.random_range(0.0..6.3),
                setup_rng.random_range(0.0..6.3),
                setup_rng.random_range(0.0..6.3),
            ]
        })
        .collect();

    let mut attributes = vec![0f32; voxels * d];
    let mut labels = vec![0u32; voxels];
    let slice = nx * ny;
    let noise = Normal::new(0.0f32, NOISE_SD).expect("positive noise sd");
    attributes
        .par_chunks_mut(slice * d)
        .zip(labels.par_chunks_mut(slice))
        .enumerate()
        .for_each(|(z, (attr, lab))| {
            let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
            rng.set_stream(z as u64 + 1);
            let pz = (z as f32 + 0.5) / nz as f32 * 2.0 - 1.0;
            for y in 0..ny {
                let py = (y as f32 + 0.5) / ny as f32 * 2.0 - 1.0;
                for x in 0..nx {
                    let px = (x as f32 + 0.5) / nx as f32 * 2.0 - 1.0;
                    let i = x + nx * y;
                    let (label, w) = geometry.classify([px, py, pz]);
                    lab[i] = label;
                    let row = &mut attr[i * d..(i + 1) * d];
                    let a = &profiles[label as usize];
                    let b = &profiles[TISSUE_B as usize];
                    let tissue = label == TISSUE_A || label == TISSUE_B;
                    for c in 0..d {
                        let level = if tissue {
                            (1.0 - w) * profiles[TISSUE_A as usize][c] + w * b[c]
                        } else {
                            a[c]
                        };
                        let ph = drift_phase[c];
                        let drift = if label == BACKGROUND {
                            0.0
                        } else {
                            DRIFT_AMPLITUDE
                                * ((2.1 * px + ph[0]).sin()
                                    + (1.7 * py + ph[1]).sin()
                                    + (1.3 * pz + ph[2]).sin())
                                / 3.0
                        };
                        let v = level + drift + noise.sample(&mut rng);
                        row[c] = offsets[c] + gains[c] * v.max(0.0);
                    }
                }
            }
        });

    let channel_names = (0..d).map(|c| format!("marker_{c:02}")).collect();
    let attributes = Array2::from_shape_vec((voxels, d), attributes)
        .expect("buffer has N×D values by construction");
    Volume::new(
        params.dims,
        [1.0, 1.0, 1.0],
        SpacingUnit::Unitless,
        channel_names,
        attributes,
        Some(labels),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shares(v: &Volume) -> Vec<f64> {
        let mut counts = vec![0usize; CLASS_NAMES.len()];
        for &l in v.labels().unwrap() {
            counts[l as usize] += 1;
        }
        counts
            .iter()
            .map(|&c| c as f64 / v.voxel_count() as f64)
            .collect()
    }

    #[test]
    fn every_class_present_and_rare_class_is_rare() {
        for dims in [[32, 32, 32], [64, 64, 64], [48, 40, 36]] {
            let v = generate(&PhantomParams {
                dims,
                ..Default::default()
            })
            .unwrap();
            let s = shares(&v);
            for (c, share) in s.iter().enumerate() {
                assert!(*share > 0.0, "class {} missing at {dims:?}", CLASS_NAMES[c]);
            }
            assert!(s[RARE_CELLS as usize] < 0.005, "rare share {}", s[5]);
            assert!(s[BACKGROUND as usize] > 0.2 && s[TISSUE_A as usize] > 0.1);
        }
    }

    #[test]
    fn deterministic_for_a_seed_and_different_across_seeds() {
        let p = PhantomParams {
            dims: [20, 18, 16],
            channels: 5,
            seed: 7,
        };
        let a = generate(&p).unwrap();
        let b = generate(&p).unwrap();
        assert_eq!(a, b);
        let c = generate(&PhantomParams { seed: 8, ..p }).unwrap();
        assert_ne!(a.attributes(), c.attributes());
    }

    #[test]
    fn deterministic_on_one_and_two_threads() {
        let p = PhantomParams {
            dims: [24, 20, 16],
            channels: 6,
            seed: 3,
        };
        let run = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| generate(&p).unwrap())
        };
        assert_eq!(run(1), run(2));
    }

    #[test]
    fn variant_differs_from_tissue_a_in_exactly_three_channels() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let p = class_profiles(26, &mut rng);
        let a = &p[TISSUE_A as usize];
        let v = &p[TISSUE_A_VARIANT as usize];
        let differing = a
            .iter()
            .zip(v)
            .filter(|(x, y)| (*x - *y).abs() > 0.2)
            .count();
        assert_eq!(differing, 3);
    }

    #[test]
    fn tiny_grids_and_one_channel_work() {
        for dims in [[1, 1, 1], [1, 5, 7], [3, 1, 1]] {
            let v = generate(&PhantomParams {
                dims,
                channels: 1,
                seed: 0,
            })
            .unwrap();
            assert_eq!(v.voxel_count(), dims.iter().product::<usize>());
        }
        assert!(generate(&PhantomParams {
            dims: [0, 4, 4],
            ..Default::default()
        })
        .is_err());
        assert!(generate(&PhantomParams {
            channels: 0,
            ..Default::default()
        })
        .is_err());
    }
}
