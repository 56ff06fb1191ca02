//! Widget geometry on the embedding plane: shapes dragged out, moved and resized.

use super::Tool;
use crate::tf::Shape;

/// The shape dragged from `a` to `b` with `tool`.
pub fn dragged_shape(tool: Tool, a: [f32; 2], b: [f32; 2]) -> Option<Shape> {
    let min = [a[0].min(b[0]), a[1].min(b[1])];
    let max = [a[0].max(b[0]), a[1].max(b[1])];
    match tool {
        Tool::Rectangle => Some(Shape::Rectangle { min, max }),
        Tool::Ellipse => Some(Shape::Ellipse {
            centre: [(min[0] + max[0]) / 2.0, (min[1] + max[1]) / 2.0],
            radii: [(max[0] - min[0]) / 2.0, (max[1] - min[1]) / 2.0],
            rotation_degrees: 0.0,
        }),
        _ => None,
    }
}

/// The shape's bounding box (min, max).
pub fn shape_bounds(shape: &Shape) -> ([f32; 2], [f32; 2]) {
    match shape {
        Shape::Rectangle { min, max } => (
            [min[0].min(max[0]), min[1].min(max[1])],
            [min[0].max(max[0]), min[1].max(max[1])],
        ),
        Shape::Ellipse {
            centre,
            radii,
            rotation_degrees,
        } => {
            let (s, c) = rotation_degrees.to_radians().sin_cos();
            let ex = ((radii[0] * c).powi(2) + (radii[1] * s).powi(2)).sqrt();
            let ey = ((radii[0] * s).powi(2) + (radii[1] * c).powi(2)).sqrt();
            (
                [centre[0] - ex, centre[1] - ey],
                [centre[0] + ex, centre[1] + ey],
            )
        }
        Shape::Lasso { points } => points.iter().fold(
            ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]),
            |(lo, hi), p| {
                (
                    [lo[0].min(p[0]), lo[1].min(p[1])],
                    [hi[0].max(p[0]), hi[1].max(p[1])],
                )
            },
        ),
    }
}

/// `shape` moved by `d`.
pub fn moved(shape: &Shape, d: [f32; 2]) -> Shape {
    let m = |p: [f32; 2]| [p[0] + d[0], p[1] + d[1]];
    match shape {
        Shape::Rectangle { min, max } => Shape::Rectangle {
            min: m(*min),
            max: m(*max),
        },
        Shape::Ellipse {
            centre,
            radii,
            rotation_degrees,
        } => Shape::Ellipse {
            centre: m(*centre),
            radii: *radii,
            rotation_degrees: *rotation_degrees,
        },
        Shape::Lasso { points } => Shape::Lasso {
            points: points.iter().map(|&p| m(p)).collect(),
        },
    }
}

/// `shape` scaled by `f` (per axis) about `anchor`.
pub fn scaled(shape: &Shape, anchor: [f32; 2], f: [f32; 2]) -> Shape {
    let s = |p: [f32; 2]| {
        [
            anchor[0] + (p[0] - anchor[0]) * f[0],
            anchor[1] + (p[1] - anchor[1]) * f[1],
        ]
    };
    match shape {
        Shape::Rectangle { min, max } => Shape::Rectangle {
            min: s(*min),
            max: s(*max),
        },
        Shape::Ellipse {
            centre,
            radii,
            rotation_degrees,
        } => Shape::Ellipse {
            centre: s(*centre),
            radii: [radii[0] * f[0].abs(), radii[1] * f[1].abs()],
            rotation_degrees: *rotation_degrees,
        },
        Shape::Lasso { points } => Shape::Lasso {
            points: points.iter().map(|&p| s(p)).collect(),
        },
    }
}
