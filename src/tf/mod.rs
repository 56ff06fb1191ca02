//! Transfer functions: widgets painted in a level's embedding coordinates, evaluated per landmark or as a raster.
//!
//! A [`TransferFunction`] is an ordered stack of [`Widget`]s (rectangle, ellipse, lasso), each
//! with an RGB colour and an opacity. A point of the embedding takes the colour and opacity of
//! the *topmost* widget that contains it (later widgets lie on top of earlier ones); no widget
//! means fully transparent. Topmost-wins rather than alpha blending between widgets because a
//! widget stands for "these landmarks are this class": a point under two widgets belongs to
//! the one painted last, and an opacity-0 widget on top erases what lies below it.
//!
//! From a TF come the two things the renderers read: one RGBA per landmark
//! ([`TransferFunction::landmark_colours`], full-data mode) and a raster over the embedding's
//! bounding box ([`TfRaster`], 2D-position mode). [`carry`] moves a TF to another level through
//! original voxel indices, [`labels`] builds the ground-truth TF of the phantom, and [`preset`]
//! reads and writes the JSON files a person edits.

pub mod carry;
mod error;
pub mod highlight;
pub mod labels;
pub mod preset;
pub mod raster;
pub mod segment;
pub mod unlabelled;

pub use error::TfError;
pub use raster::{Bounds, RasterFilter, TfRaster};

/// Straight (not premultiplied) RGBA, every channel in [0, 1].
pub type Rgba = [f32; 4];

/// Fully transparent: what a point under no widget gets.
pub const TRANSPARENT: Rgba = [0.0; 4];

/// Opacity of every landmark under [`random_landmark_colours`]. Not 1: with opaque samples
/// every ray would stop at its first sample, the frame would show only the volume's faces,
/// and wrong answers inside would not change a pixel.
pub const RANDOM_TF_OPACITY: f32 = 0.3;

/// Seed of `--tf random` (and of `bench`'s random-TF rows): one fixed palette, so that frames
/// of one level compare.
pub const RANDOM_TF_SEED: u64 = 0x5EED;

/// The worst-case TF for accuracy: every landmark its own colour, drawn from `seed` and the
/// landmark's index (the same on every run), at [`RANDOM_TF_OPACITY`]. Under a class TF a
/// wrong nearest landmark of the right class costs nothing; here every wrong answer shows.
pub fn random_landmark_colours(landmarks: usize, seed: u64) -> Vec<Rgba> {
    (0..landmarks as u64)
        .map(|l| {
            // SplitMix64 of (seed, landmark): independent of thread count and order.
            let mut z = seed ^ l.wrapping_mul(0x9E37_79B9_7F4A_7C15);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            let channel = |shift: u32| ((z >> shift) & 0xFF) as f32 / 255.0;
            [channel(0), channel(8), channel(16), RANDOM_TF_OPACITY]
        })
        .collect()
}

/// The region a widget covers, in embedding coordinates.
///
/// Widgets of zero area (a rectangle or ellipse with a zero side or radius, a lasso with fewer
/// than three distinct corners or all corners on a line) cover no point at all.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Shape {
    /// Axis-aligned rectangle between two opposite corners (given in any order); its edges
    /// belong to it.
    Rectangle {
        /// One corner.
        min: [f32; 2],
        /// The opposite corner.
        max: [f32; 2],
    },
    /// Ellipse with semi-axes `radii`, rotated counter-clockwise by `rotation_degrees`; its
    /// boundary belongs to it.
    Ellipse {
        /// Centre.
        centre: [f32; 2],
        /// Semi-axes along the (rotated) x and y directions, both ≥ 0.
        radii: [f32; 2],
        /// Counter-clockwise rotation in degrees.
        #[serde(default)]
        rotation_degrees: f32,
    },
    /// Closed polygon through `points` (the last joins the first). Inside is decided by the
    /// even-odd rule, so a self-intersecting lasso is well defined: regions wound over twice
    /// are outside, as in most painting programs.
    Lasso {
        /// Corners in drawing order.
        points: Vec<[f32; 2]>,
    },
}

impl Shape {
    /// The shape's name, as its JSON `kind` tag spells it.
    pub fn kind(&self) -> &'static str {
        match self {
            Shape::Rectangle { .. } => "rectangle",
            Shape::Ellipse { .. } => "ellipse",
            Shape::Lasso { .. } => "lasso",
        }
    }

    /// Whether the shape covers point `p`.
    pub fn contains(&self, p: [f32; 2]) -> bool {
        match self {
            Shape::Rectangle { min, max } => {
                let (x0, x1) = (min[0].min(max[0]), min[0].max(max[0]));
                let (y0, y1) = (min[1].min(max[1]), min[1].max(max[1]));
                // A zero-width rectangle is a line: it covers nothing.
                x1 > x0 && y1 > y0 && p[0] >= x0 && p[0] <= x1 && p[1] >= y0 && p[1] <= y1
            }
            Shape::Ellipse {
                centre,
                radii,
                rotation_degrees,
            } => {
                if radii[0] <= 0.0 || radii[1] <= 0.0 {
                    return false;
                }
                let (s, c) = (-rotation_degrees.to_radians()).sin_cos();
                let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
                // Rotate the point into the ellipse's own frame.
                let (u, v) = (c * dx - s * dy, s * dx + c * dy);
                let (u, v) = (u / radii[0], v / radii[1]);
                u * u + v * v <= 1.0
            }
            Shape::Lasso { points } => lasso_contains(points, p),
        }
    }

    /// Every coordinate of the shape, for validation.
    fn coordinates(&self) -> Vec<f32> {
        match self {
            Shape::Rectangle { min, max } => vec![min[0], min[1], max[0], max[1]],
            Shape::Ellipse {
                centre,
                radii,
                rotation_degrees,
            } => vec![centre[0], centre[1], radii[0], radii[1], *rotation_degrees],
            Shape::Lasso { points } => points.iter().flatten().copied().collect(),
        }
    }
}

/// Even-odd point-in-polygon test with half-open edges, so that a point on a shared edge is
/// counted once and collinear (zero-area) lassos contain nothing.
fn lasso_contains(points: &[[f32; 2]], p: [f32; 2]) -> bool {
    if points.len() < 3 {
        return false;
    }
    let mut inside = false;
    let mut j = points.len() - 1;
    for i in 0..points.len() {
        let (a, b) = (points[i], points[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// One painted region: a shape, its colour and its opacity.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Widget {
    /// The region, with its `kind` tag flattened into the widget's JSON object.
    #[serde(flatten)]
    pub shape: Shape,
    /// RGB in [0, 1].
    pub colour: [f32; 3],
    /// Opacity per voxel of path length, in [0, 1] (the renderer corrects it for its step).
    pub opacity: f32,
}

impl Widget {
    /// A widget of `shape` with `colour` and `opacity`.
    pub fn new(shape: Shape, colour: [f32; 3], opacity: f32) -> Self {
        Self {
            shape,
            colour,
            opacity,
        }
    }

    /// The widget's RGBA.
    pub fn rgba(&self) -> Rgba {
        [self.colour[0], self.colour[1], self.colour[2], self.opacity]
    }
}

/// An ordered stack of widgets; later widgets lie on top.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct TransferFunction {
    /// Bottom first.
    pub widgets: Vec<Widget>,
}

impl TransferFunction {
    /// A TF with `widgets`, bottom first.
    pub fn new(widgets: Vec<Widget>) -> Self {
        Self { widgets }
    }

    /// The RGBA at embedding point `p`: the topmost widget containing it, else transparent.
    pub fn evaluate(&self, p: [f32; 2]) -> Rgba {
        self.widgets
            .iter()
            .rev()
            .find(|w| w.shape.contains(p))
            .map_or(TRANSPARENT, Widget::rgba)
    }

    /// One RGBA per landmark, evaluated at its embedding position (full-data mode). A
    /// landmark with a non-finite position is transparent.
    /// The top widget covering `p`, if any.
    pub fn top_widget(&self, p: [f32; 2]) -> Option<&Widget> {
        self.widgets.iter().rev().find(|w| w.shape.contains(p))
    }

    /// Per-landmark RGBA with the widgets painted over `base` (a TF carried from another
    /// level, or the labels TF): a landmark under a widget takes the top widget's colour, the
    /// others keep their base colour.
    pub fn colours_over(&self, embedding: &[[f32; 2]], base: &[Rgba]) -> Vec<Rgba> {
        embedding
            .iter()
            .zip(base)
            .map(|(&p, &b)| self.top_widget(p).map_or(b, Widget::rgba))
            .collect()
    }

    /// The raster `base` with the widgets painted over it, texel centre by texel centre (as
    /// [`TfRaster::from_tf`] evaluates them).
    pub fn raster_over(&self, base: &TfRaster) -> TfRaster {
        let mut out = base.clone();
        if self.widgets.is_empty() {
            return out;
        }
        let [w, h] = base.bounds.size();
        for (j, row) in out.texels.chunks_mut(base.width).enumerate() {
            let y = base.bounds.min[1] + (j as f32 + 0.5) / base.height as f32 * h;
            for (i, t) in row.iter_mut().enumerate() {
                let x = base.bounds.min[0] + (i as f32 + 0.5) / base.width as f32 * w;
                if let Some(widget) = self.top_widget([x, y]) {
                    *t = widget.rgba();
                }
            }
        }
        out
    }

    /// Every point's RGBA under this TF alone (transparent where no widget covers it).
    pub fn landmark_colours(&self, embedding: &[[f32; 2]]) -> Vec<Rgba> {
        embedding.iter().map(|&p| self.evaluate(p)).collect()
    }

    /// Checks every widget: finite coordinates, colour and opacity in [0, 1], radii ≥ 0.
    pub fn validate(&self) -> Result<(), TfError> {
        for (i, w) in self.widgets.iter().enumerate() {
            if w.shape.coordinates().iter().any(|c| !c.is_finite()) {
                return Err(TfError::NonFinite {
                    widget: i,
                    field: "coordinates",
                });
            }
            if let Shape::Ellipse { radii, .. } = &w.shape {
                if let Some(&r) = radii.iter().find(|r| **r < 0.0) {
                    return Err(TfError::OutOfRange {
                        widget: i,
                        field: "radii",
                        value: r,
                    });
                }
            }
            for (field, v) in [
                ("colour", w.colour[0]),
                ("colour", w.colour[1]),
                ("colour", w.colour[2]),
                ("opacity", w.opacity),
            ] {
                if !v.is_finite() {
                    return Err(TfError::NonFinite { widget: i, field });
                }
                if !(0.0..=1.0).contains(&v) {
                    return Err(TfError::OutOfRange {
                        widget: i,
                        field,
                        value: v,
                    });
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn random_colours_are_reproducible_and_distinct() {
        let a = random_landmark_colours(1000, 3);
        assert_eq!(a, random_landmark_colours(1000, 3));
        assert_ne!(a, random_landmark_colours(1000, 4));
        let mut distinct: Vec<[u32; 3]> = a
            .iter()
            .map(|c| [c[0].to_bits(), c[1].to_bits(), c[2].to_bits()])
            .collect();
        distinct.sort_unstable();
        distinct.dedup();
        assert!(distinct.len() > 990, "{}", distinct.len());
        assert!(a.iter().all(|c| c[3] == RANDOM_TF_OPACITY));
    }

    #[test]
    fn widgets_paint_over_a_base_and_leave_the_rest() {
        let red = [1.0, 0.0, 0.0, 1.0];
        let grey = [0.5, 0.5, 0.5, 0.2];
        let tf = TransferFunction::new(vec![Widget::new(
            Shape::Rectangle {
                min: [0.0, 0.0],
                max: [1.0, 1.0],
            },
            [1.0, 0.0, 0.0],
            1.0,
        )]);
        let pts = [[0.5, 0.5], [2.0, 2.0]];
        assert_eq!(tf.colours_over(&pts, &[grey, grey]), vec![red, grey]);
        let base = TfRaster::from_tf(
            &TransferFunction::default(),
            Bounds {
                min: [0.0, 0.0],
                max: [4.0, 4.0],
            },
            4,
            4,
        )
        .unwrap();
        let over = tf.raster_over(&base);
        // Texel (0, 0) has its centre at (0.5, 0.5): inside; (3, 3) outside.
        assert_eq!(over.texels[0], red);
        assert_eq!(over.texels[15], [0.0; 4]);
        assert_eq!(TransferFunction::default().raster_over(&base), base);
    }

    #[test]
    fn topmost_widget_wins_and_outside_is_transparent() {
        let tf = TransferFunction::new(vec![
            Widget::new(
                Shape::Rectangle {
                    min: [0.0, 0.0],
                    max: [2.0, 2.0],
                },
                [1.0, 0.0, 0.0],
                0.5,
            ),
            Widget::new(
                Shape::Ellipse {
                    centre: [2.0, 2.0],
                    radii: [1.0, 1.0],
                    rotation_degrees: 0.0,
                },
                [0.0, 1.0, 0.0],
                1.0,
            ),
        ]);
        assert_eq!(tf.evaluate([0.5, 0.5]), [1.0, 0.0, 0.0, 0.5]);
        assert_eq!(tf.evaluate([1.8, 1.8]), [0.0, 1.0, 0.0, 1.0]);
        assert_eq!(tf.evaluate([-1.0, 0.5]), TRANSPARENT);
    }

    #[test]
    fn rotated_ellipse() {
        let e = Shape::Ellipse {
            centre: [0.0, 0.0],
            radii: [2.0, 0.5],
            rotation_degrees: 90.0,
        };
        assert!(e.contains([0.0, 1.9]));
        assert!(!e.contains([1.9, 0.0]));
    }

    #[test]
    fn zero_area_widgets_cover_nothing() {
        let shapes = [
            Shape::Rectangle {
                min: [0.0, 0.0],
                max: [0.0, 1.0],
            },
            Shape::Ellipse {
                centre: [0.0, 0.0],
                radii: [0.0, 1.0],
                rotation_degrees: 0.0,
            },
            Shape::Lasso {
                points: vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]],
            },
            Shape::Lasso {
                points: vec![[0.0, 0.0], [1.0, 1.0]],
            },
            Shape::Lasso { points: vec![] },
        ];
        for s in &shapes {
            for p in [[0.0, 0.0], [0.0, 0.5], [1.0, 1.0], [0.5, 0.5]] {
                assert!(!s.contains(p), "{s:?} contains {p:?}");
            }
        }
    }

    #[test]
    fn self_intersecting_lasso_uses_even_odd() {
        // A bow tie: two triangles meeting at (1, 1).
        let bow = Shape::Lasso {
            points: vec![[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 2.0]],
        };
        assert!(bow.contains([0.2, 1.0]));
        assert!(bow.contains([1.8, 1.0]));
        assert!(!bow.contains([1.0, 0.2]));
        assert!(!bow.contains([1.0, 1.8]));
        // A pentagram: the centre pentagon is wound twice, so it is outside.
        let star: Vec<[f32; 2]> = (0..5)
            .map(|k| {
                let a = (90.0 + 144.0 * k as f32).to_radians();
                [a.cos(), a.sin()]
            })
            .collect();
        let star = Shape::Lasso { points: star };
        assert!(!star.contains([0.0, 0.0]));
        assert!(star.contains([0.0, 0.8]));
    }

    #[test]
    fn validation_catches_nan_and_range() {
        let mut tf = TransferFunction::new(vec![Widget::new(
            Shape::Rectangle {
                min: [0.0, f32::NAN],
                max: [1.0, 1.0],
            },
            [0.5; 3],
            0.5,
        )]);
        assert!(matches!(tf.validate(), Err(TfError::NonFinite { .. })));
        tf.widgets[0].shape = Shape::Rectangle {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
        };
        tf.widgets[0].opacity = 1.5;
        assert!(matches!(
            tf.validate(),
            Err(TfError::OutOfRange {
                field: "opacity",
                ..
            })
        ));
    }
}
