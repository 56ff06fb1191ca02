//! The scatter plot's drawing: the mapping between embedding and screen, point colours and
//! widget outlines.

use crate::tf::{Bounds, Shape, Widget};
use bevy_egui::egui;

/// A TF colour as a point colour: opacity shown as 25–100 % alpha so that clear landmarks
/// stay visible.
pub fn egui_colour(c: [f32; 4]) -> egui::Color32 {
    let a = c[3].clamp(0.0, 1.0);
    egui::Color32::from_rgba_unmultiplied(
        (c[0].clamp(0.0, 1.0) * 255.0) as u8,
        (c[1].clamp(0.0, 1.0) * 255.0) as u8,
        (c[2].clamp(0.0, 1.0) * 255.0) as u8,
        ((0.25 + 0.75 * a) * 255.0) as u8,
    )
}

/// A blue–green–orange ramp over 0..1 for attribute and weight colouring.
pub fn ramp(v: f32) -> egui::Color32 {
    let v = v.clamp(0.0, 1.0);
    egui::Color32::from_rgb(
        (40.0 + 215.0 * v) as u8,
        (60.0 + 160.0 * (1.0 - (2.0 * v - 1.0).abs())) as u8,
        (200.0 * (1.0 - v) + 30.0) as u8,
    )
}

/// The plot's mapping between embedding and screen coordinates.
pub struct PlotFrame {
    /// The plot's screen rectangle.
    pub rect: egui::Rect,
    centre: [f32; 2],
    scale: f32,
}

impl PlotFrame {
    /// The frame showing `bounds` in `rect`, zoomed and panned.
    pub fn new(rect: egui::Rect, bounds: Bounds, zoom: f32, pan: egui::Vec2) -> Self {
        let [w, h] = bounds.size();
        let span = w.max(h).max(1e-6);
        let scale = rect.width().min(rect.height()) / span * 0.95 * zoom;
        let centre = [
            (bounds.min[0] + bounds.max[0]) / 2.0 - pan.x / scale,
            (bounds.min[1] + bounds.max[1]) / 2.0 + pan.y / scale,
        ];
        Self {
            rect,
            centre,
            scale,
        }
    }

    /// Embedding → screen.
    pub fn to_screen(&self, p: [f32; 2]) -> egui::Pos2 {
        let c = self.rect.center();
        egui::pos2(
            c.x + (p[0] - self.centre[0]) * self.scale,
            c.y - (p[1] - self.centre[1]) * self.scale,
        )
    }

    /// Screen → embedding.
    pub fn to_embedding(&self, s: egui::Pos2) -> [f32; 2] {
        let c = self.rect.center();
        [
            self.centre[0] + (s.x - c.x) / self.scale,
            self.centre[1] - (s.y - c.y) / self.scale,
        ]
    }
}

/// Draws widget `w`'s outline (and fill, for convex shapes); `selected` is drawn bold.
pub fn draw_shape(painter: &egui::Painter, frame: &PlotFrame, w: &Widget, selected: bool) {
    let fill = {
        let c = egui_colour(w.rgba());
        egui::Color32::from_rgba_unmultiplied(c.r(), c.g(), c.b(), 50)
    };
    let stroke = egui::Stroke::new(
        if selected { 2.5 } else { 1.2 },
        if selected {
            egui::Color32::WHITE
        } else {
            egui_colour(w.rgba())
        },
    );
    let outline = outline_of(frame, &w.shape);
    if outline.len() >= 3 {
        painter.add(egui::Shape::closed_line(outline.clone(), stroke));
        if !matches!(w.shape, Shape::Lasso { .. }) {
            painter.add(egui::Shape::convex_polygon(
                outline,
                fill,
                egui::Stroke::NONE,
            ));
        }
    }
}

/// The outline of `shape` in `colour`, without a fill (the brush).
pub fn draw_outline(
    painter: &egui::Painter,
    frame: &PlotFrame,
    shape: &Shape,
    colour: egui::Color32,
) {
    let outline = outline_of(frame, shape);
    if outline.len() >= 3 {
        painter.add(egui::Shape::closed_line(
            outline,
            egui::Stroke::new(2.0, colour),
        ));
    }
}

/// The screen polygon of `shape` (ellipses as 48 points).
fn outline_of(frame: &PlotFrame, shape: &Shape) -> Vec<egui::Pos2> {
    match shape {
        Shape::Rectangle { min, max } => [
            [min[0], min[1]],
            [max[0], min[1]],
            [max[0], max[1]],
            [min[0], max[1]],
        ]
        .iter()
        .map(|&p| frame.to_screen(p))
        .collect(),
        Shape::Ellipse {
            centre,
            radii,
            rotation_degrees,
        } => {
            let (s, c) = rotation_degrees.to_radians().sin_cos();
            (0..48)
                .map(|i| {
                    let t = i as f32 / 48.0 * std::f32::consts::TAU;
                    let (u, v) = (radii[0] * t.cos(), radii[1] * t.sin());
                    frame.to_screen([centre[0] + c * u - s * v, centre[1] + s * u + c * v])
                })
                .collect()
        }
        Shape::Lasso { points } => points.iter().map(|&p| frame.to_screen(p)).collect(),
    }
}
