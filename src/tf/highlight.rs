//! The selection highlight: brushed landmarks (or the brushed region of the embedding) drawn
//! in one bright colour over whatever the transfer function gives them, as the thesis marks a
//! selection in its linked views (its Fig 5.3). The TF itself is not changed.

use super::{Rgba, Shape, TfRaster};

/// The highlight's colour.
pub const HIGHLIGHT: [f32; 3] = [1.0, 0.85, 0.1];

/// The least opacity a highlighted colour has, so that a selection shows where the TF hides it.
pub const MIN_OPACITY: f32 = 0.5;

/// `c` highlighted: mostly the highlight colour, at least [`MIN_OPACITY`] opaque.
pub fn highlight(c: Rgba) -> Rgba {
    let mix = |a: f32, h: f32| 0.25 * a + 0.75 * h;
    [
        mix(c[0], HIGHLIGHT[0]),
        mix(c[1], HIGHLIGHT[1]),
        mix(c[2], HIGHLIGHT[2]),
        c[3].max(MIN_OPACITY),
    ]
}

/// Per-landmark colours with `selected` landmarks highlighted (ids past the end are ignored).
pub fn highlight_landmarks(colours: &[Rgba], selected: &[u32]) -> Vec<Rgba> {
    let mut out = colours.to_vec();
    for &l in selected {
        if let Some(c) = out.get_mut(l as usize) {
            *c = highlight(*c);
        }
    }
    out
}

/// `raster` with the texels whose centre lies in `shape` highlighted (the texel-centre rule of
/// [`TfRaster::from_tf`], so a widget of the same shape covers exactly these texels).
pub fn highlight_raster(raster: &TfRaster, shape: &Shape) -> TfRaster {
    let mut out = raster.clone();
    let [w, h] = raster.bounds.size();
    for (j, row) in out.texels.chunks_mut(raster.width).enumerate() {
        let y = raster.bounds.min[1] + (j as f32 + 0.5) / raster.height as f32 * h;
        for (i, t) in row.iter_mut().enumerate() {
            let x = raster.bounds.min[0] + (i as f32 + 0.5) / raster.width as f32 * w;
            if shape.contains([x, y]) {
                *t = highlight(*t);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tf::{Bounds, TransferFunction, Widget};

    #[test]
    fn highlighted_landmarks_are_visible_and_the_rest_unchanged() {
        let colours = vec![[0.1, 0.2, 0.3, 0.0], [0.5, 0.5, 0.5, 0.9], [0.0; 4]];
        let out = highlight_landmarks(&colours, &[0, 1, 7]);
        assert_eq!(out[2], colours[2]);
        assert_eq!(
            out[0][3], MIN_OPACITY,
            "a hidden landmark shows when brushed"
        );
        assert_eq!(out[1][3], 0.9, "an opaque one keeps its opacity");
        assert!(out[0][0] > 0.7 && out[1][2] < 0.5);
    }

    #[test]
    fn the_highlighted_texels_are_those_a_widget_of_the_shape_covers() {
        let bounds = Bounds::of_points(&[[0.0, 0.0], [10.0, 5.0]]).unwrap();
        let shape = Shape::Ellipse {
            centre: [4.0, 2.0],
            radii: [3.0, 1.5],
            rotation_degrees: 20.0,
        };
        let base = TfRaster::from_tf(&TransferFunction::default(), bounds, 40, 20).unwrap();
        let widget = TransferFunction::new(vec![Widget::new(shape.clone(), [1.0; 3], 1.0)]);
        let covered = TfRaster::from_tf(&widget, bounds, 40, 20).unwrap();
        let lit = highlight_raster(&base, &shape);
        let mut n = 0;
        for (l, c) in lit.texels.iter().zip(&covered.texels) {
            assert_eq!(l[3] > 0.0, c[3] > 0.0);
            n += usize::from(c[3] > 0.0);
        }
        assert!(n > 20 && n < 800, "{n} texels");
    }
}
