//! The TF raster of the 2D-position renderer: RGBA texels over the embedding's bounding box.
//!
//! Texel (i, j) covers the cell `[min + i·w, min + (i+1)·w] × [min + j·h, …]`, so row 0 lies at
//! the box's *smallest* y. A TF raster is sampled at the cell centre; points outside the box
//! (or non-finite) are transparent, as in ManiVault.

use super::{Rgba, TfError, TransferFunction, TRANSPARENT};

/// ManiVault's TF raster resolution, the default side.
pub const DEFAULT_RESOLUTION: usize = 512;
/// Largest raster side accepted (16384² RGBA f32 is 4 GiB already).
pub const MAX_SIDE: usize = 16384;

/// An axis-aligned box in embedding coordinates with positive width and height.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Bounds {
    /// Smallest x and y.
    pub min: [f32; 2],
    /// Largest x and y.
    pub max: [f32; 2],
}

impl Bounds {
    /// The bounding box of `points`. An axis with zero extent (one landmark, or all on a line)
    /// is widened to the other axis's extent, or to ±0.5 when both are zero, so that the
    /// raster never divides by zero.
    pub fn of_points(points: &[[f32; 2]]) -> Result<Self, TfError> {
        if points.is_empty() {
            return Err(TfError::NoBounds("no positions"));
        }
        if points.iter().flatten().any(|c| !c.is_finite()) {
            return Err(TfError::NoBounds("a position is NaN or infinite"));
        }
        let mut min = [f32::INFINITY; 2];
        let mut max = [f32::NEG_INFINITY; 2];
        for p in points {
            for a in 0..2 {
                min[a] = min[a].min(p[a]);
                max[a] = max[a].max(p[a]);
            }
        }
        let extent = [max[0] - min[0], max[1] - min[1]];
        let fill = extent[0].max(extent[1]);
        let fill = if fill > 0.0 { fill } else { 1.0 };
        for a in 0..2 {
            if extent[a] <= 0.0 {
                min[a] -= fill / 2.0;
                max[a] += fill / 2.0;
            }
        }
        Ok(Self { min, max })
    }

    /// Width and height.
    pub fn size(&self) -> [f32; 2] {
        [self.max[0] - self.min[0], self.max[1] - self.min[1]]
    }

    /// Whether `p` lies in the box (edges included).
    pub fn contains(&self, p: [f32; 2]) -> bool {
        p[0] >= self.min[0] && p[0] <= self.max[0] && p[1] >= self.min[1] && p[1] <= self.max[1]
    }

    /// How far outside the box, per axis, a point still counts as on its edge:
    /// `64 ε · max(|min|, |max|)`. The box is the landmarks' own bounding box, so the extreme
    /// landmarks lie exactly on its edges, and an interpolated position between such voxels
    /// (a convex combination, exactly inside) can land a few ulps outside in f32. Without this
    /// slack those samples turned transparent or not by the rounding of the machine that drew
    /// them (CPU and GPU disagreed at a coarse level's edge landmarks).
    pub fn rounding_slack(&self) -> [f32; 2] {
        std::array::from_fn(|a| 64.0 * f32::EPSILON * self.min[a].abs().max(self.max[a].abs()))
    }

    /// `p` moved onto the box when it lies within [`Self::rounding_slack`] of it, `p` itself
    /// inside, `None` farther out (and for NaN).
    pub fn snap(&self, p: [f32; 2]) -> Option<[f32; 2]> {
        let slack = self.rounding_slack();
        let near = (0..2).all(|a| p[a] >= self.min[a] - slack[a] && p[a] <= self.max[a] + slack[a]);
        near.then(|| std::array::from_fn(|a| p[a].clamp(self.min[a], self.max[a])))
    }
}

/// How the 2D-position renderer reads the raster.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RasterFilter {
    /// The texel the point falls in (the default): widget edges stay as sharp as painted and
    /// the lookup is one read.
    #[default]
    Nearest,
    /// Bilinear between the four nearest texel centres, blended with premultiplied alpha so
    /// that a transparent neighbour fades a colour out instead of darkening it.
    Bilinear,
}

/// RGBA texels over a [`Bounds`] box.
#[derive(Debug, Clone, PartialEq)]
pub struct TfRaster {
    /// Texels along x.
    pub width: usize,
    /// Texels along y.
    pub height: usize,
    /// The box the raster covers.
    pub bounds: Bounds,
    /// Row-major, row 0 at the smallest y.
    pub texels: Vec<Rgba>,
}

fn check_size(width: usize, height: usize) -> Result<(), TfError> {
    if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
        return Err(TfError::RasterSize {
            width,
            height,
            max: MAX_SIDE,
        });
    }
    Ok(())
}

impl TfRaster {
    /// Evaluates `tf` at every texel centre.
    pub fn from_tf(
        tf: &TransferFunction,
        bounds: Bounds,
        width: usize,
        height: usize,
    ) -> Result<Self, TfError> {
        use rayon::prelude::*;
        check_size(width, height)?;
        let [w, h] = bounds.size();
        let mut texels = vec![TRANSPARENT; width * height];
        texels
            .par_chunks_mut(width)
            .enumerate()
            .for_each(|(j, row)| {
                let y = bounds.min[1] + (j as f32 + 0.5) / height as f32 * h;
                for (i, t) in row.iter_mut().enumerate() {
                    let x = bounds.min[0] + (i as f32 + 0.5) / width as f32 * w;
                    *t = tf.evaluate([x, y]);
                }
            });
        Ok(Self {
            width,
            height,
            bounds,
            texels,
        })
    }

    /// A raster from one colour per landmark, for TFs that exist only per landmark (the labels
    /// TF, a TF carried from another level): every texel takes the colour of its nearest
    /// landmark (distance in texel units, ties to the lower index) provided that landmark lies
    /// within `radius` texels of the texel centre; farther texels stay transparent, so the
    /// raster shows where the embedding has landmarks and nothing else. Built by splatting each
    /// landmark into the disc around it, O(L·radius²).
    pub fn from_landmark_colours(
        embedding: &[[f32; 2]],
        colours: &[Rgba],
        bounds: Bounds,
        width: usize,
        height: usize,
        radius: f32,
    ) -> Result<Self, TfError> {
        check_size(width, height)?;
        if colours.len() != embedding.len() {
            return Err(TfError::LengthMismatch {
                what: "landmark colours vs embedding positions",
                expected: embedding.len(),
                found: colours.len(),
            });
        }
        let radius = if radius.is_finite() {
            radius.max(0.0)
        } else {
            0.0
        };
        let [bw, bh] = bounds.size();
        let mut best = vec![(f32::INFINITY, u32::MAX); width * height];
        for (l, p) in embedding.iter().enumerate() {
            if !p[0].is_finite() || !p[1].is_finite() {
                continue;
            }
            let u = (p[0] - bounds.min[0]) / bw * width as f32;
            let v = (p[1] - bounds.min[1]) / bh * height as f32;
            let i0 = (u - radius - 0.5).floor().max(0.0) as usize;
            let j0 = (v - radius - 0.5).floor().max(0.0) as usize;
            let i1 = ((u + radius - 0.5).ceil().max(-1.0) as i64).min(width as i64 - 1);
            let j1 = ((v + radius - 0.5).ceil().max(-1.0) as i64).min(height as i64 - 1);
            for j in j0 as i64..=j1 {
                for i in i0 as i64..=i1 {
                    let (du, dv) = (i as f32 + 0.5 - u, j as f32 + 0.5 - v);
                    let d = du * du + dv * dv;
                    let cell = &mut best[j as usize * width + i as usize];
                    if d <= radius * radius && (d, l as u32) < *cell {
                        *cell = (d, l as u32);
                    }
                }
            }
        }
        let texels = best
            .iter()
            .map(|&(_, l)| colours.get(l as usize).copied().unwrap_or(TRANSPARENT))
            .collect();
        Ok(Self {
            width,
            height,
            bounds,
            texels,
        })
    }

    /// The texels (index into [`Self::texels`]) and weights that `filter` blends at point
    /// `p`, or `None` outside the box (farther than its rounding slack, [`Bounds::snap`]). Nearest gives one texel of weight 1 (the other three
    /// taps have weight 0); bilinear gives the four texels around `p` with clamp-to-edge.
    /// Shared by [`Self::sample`] and the renderer, which blends its own copy of the texels.
    #[inline]
    pub fn taps(&self, p: [f32; 2], filter: RasterFilter) -> Option<[(usize, f32); 4]> {
        let p = self.bounds.snap(p)?;
        let [bw, bh] = self.bounds.size();
        let u = (p[0] - self.bounds.min[0]) / bw * self.width as f32;
        let v = (p[1] - self.bounds.min[1]) / bh * self.height as f32;
        let at = |i: usize, j: usize| j.min(self.height - 1) * self.width + i.min(self.width - 1);
        Some(match filter {
            RasterFilter::Nearest => {
                let t = at(u as usize, v as usize);
                [(t, 1.0), (t, 0.0), (t, 0.0), (t, 0.0)]
            }
            RasterFilter::Bilinear => {
                let u = (u - 0.5).clamp(0.0, (self.width - 1) as f32);
                let v = (v - 0.5).clamp(0.0, (self.height - 1) as f32);
                let (i, j) = (u as usize, v as usize);
                let (fu, fv) = (u - i as f32, v - j as f32);
                [
                    (at(i, j), (1.0 - fu) * (1.0 - fv)),
                    (at(i + 1, j), fu * (1.0 - fv)),
                    (at(i, j + 1), (1.0 - fu) * fv),
                    (at(i + 1, j + 1), fu * fv),
                ]
            }
        })
    }

    /// The RGBA at embedding point `p`; transparent outside the box.
    pub fn sample(&self, p: [f32; 2], filter: RasterFilter) -> Rgba {
        let Some(taps) = self.taps(p, filter) else {
            return TRANSPARENT;
        };
        if filter == RasterFilter::Nearest {
            return self.texels[taps[0].0];
        }
        let mut out = [0.0f32; 4];
        for (t, w) in taps {
            let t = self.texels[t];
            let wa = w * t[3];
            out[0] += wa * t[0];
            out[1] += wa * t[1];
            out[2] += wa * t[2];
            out[3] += wa;
        }
        if out[3] > 0.0 {
            [out[0] / out[3], out[1] / out[3], out[2] / out[3], out[3]]
        } else {
            TRANSPARENT
        }
    }

    /// The raster as an 8-bit RGBA image with y pointing up (row 0 of the image is the box's
    /// largest y), for looking at it.
    pub fn to_image(&self) -> image::RgbaImage {
        image::RgbaImage::from_fn(self.width as u32, self.height as u32, |x, y| {
            let t = self.texels[(self.height - 1 - y as usize) * self.width + x as usize];
            image::Rgba(t.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Shape, Widget};
    use super::*;

    #[test]
    fn a_point_rounded_just_past_the_edge_reads_the_edge_texel() {
        // The extreme landmarks lie on the box's edges; f32 interpolation between voxels at
        // such a landmark can land an ulp or two outside.
        for scale in [1e-30f32, 1e-3, 1.0, 250.0, 1e30] {
            let pts = [[-scale, -scale], [scale, 0.5 * scale]];
            let colours = [[1.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0]];
            let bounds = Bounds::of_points(&pts).unwrap();
            let r = TfRaster::from_landmark_colours(&pts, &colours, bounds, 8, 8, 1.0).unwrap();
            let past = [
                f32::from_bits(bounds.max[0].to_bits() + 2),
                bounds.max[1] * (1.0 + 2.0 * f32::EPSILON),
            ];
            let edge = r.sample(bounds.max, RasterFilter::Nearest);
            assert_eq!(edge, [0.0, 0.0, 1.0, 1.0], "scale {scale}");
            for filter in [RasterFilter::Nearest, RasterFilter::Bilinear] {
                assert_eq!(
                    r.sample(past, filter),
                    r.sample(bounds.max, filter),
                    "scale {scale}"
                );
            }
            // Farther out, and NaN, stay outside.
            let size = bounds.size();
            let far = [bounds.max[0] + 0.01 * size[0], bounds.max[1]];
            assert_eq!(r.sample(far, RasterFilter::Nearest), TRANSPARENT);
            assert_eq!(
                r.sample([f32::NAN, 0.0], RasterFilter::Nearest),
                TRANSPARENT
            );
            assert!(bounds.snap(far).is_none());
        }
    }

    #[test]
    fn degenerate_bounds_are_widened() {
        let b = Bounds::of_points(&[[1.0, 2.0]]).unwrap();
        assert_eq!(b.min, [0.5, 1.5]);
        assert_eq!(b.max, [1.5, 2.5]);
        let b = Bounds::of_points(&[[0.0, 0.0], [4.0, 0.0]]).unwrap();
        assert_eq!(b.size(), [4.0, 4.0]);
        assert!(Bounds::of_points(&[]).is_err());
        assert!(Bounds::of_points(&[[f32::NAN, 0.0]]).is_err());
    }

    #[test]
    fn raster_matches_tf_inside_and_is_transparent_outside() {
        let tf = TransferFunction::new(vec![Widget::new(
            Shape::Rectangle {
                min: [0.0, 0.0],
                max: [0.5, 1.0],
            },
            [1.0, 0.0, 0.0],
            1.0,
        )]);
        let b = Bounds {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
        };
        let r = TfRaster::from_tf(&tf, b, 4, 4).unwrap();
        assert_eq!(
            r.sample([0.1, 0.9], RasterFilter::Nearest),
            [1.0, 0.0, 0.0, 1.0]
        );
        assert_eq!(r.sample([0.9, 0.9], RasterFilter::Nearest), TRANSPARENT);
        assert_eq!(r.sample([1.0, 1.0], RasterFilter::Nearest), TRANSPARENT);
        assert_eq!(r.sample([-0.1, 0.5], RasterFilter::Nearest), TRANSPARENT);
        // Bilinear at the boundary between red and transparent: half the opacity, same colour.
        let mid = r.sample([0.5, 0.5], RasterFilter::Bilinear);
        assert!((mid[3] - 0.5).abs() < 1e-6 && mid[0] == 1.0, "{mid:?}");
        assert!(TfRaster::from_tf(&tf, b, 0, 4).is_err());
    }

    #[test]
    fn splat_takes_nearest_landmark_within_radius() {
        let pts = [[0.0, 0.0], [1.0, 1.0]];
        let colours = [[1.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0]];
        let b = Bounds::of_points(&pts).unwrap();
        let r = TfRaster::from_landmark_colours(&pts, &colours, b, 8, 8, 2.0).unwrap();
        assert_eq!(r.sample([0.05, 0.05], RasterFilter::Nearest), colours[0]);
        assert_eq!(r.sample([0.95, 0.95], RasterFilter::Nearest), colours[1]);
        assert_eq!(r.sample([0.95, 0.05], RasterFilter::Nearest), TRANSPARENT);
        assert!(TfRaster::from_landmark_colours(&pts, &colours[..1], b, 8, 8, 2.0).is_err());
    }
}
