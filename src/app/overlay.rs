//! The egui overlay: renderer, level and step pickers, frame statistics, the shown level's
//! landmark embedding as a scatter plot on which TF widgets are drawn, selected, moved,
//! resized and deleted, colour and opacity pickers, undo/redo, TF presets, the attribute
//! profile of the voxels under the selected widget, and the comparison button.

use super::compare::ComparisonRequest;
use super::drill::{shown_points, DrillBack, DrillState, ShownPoints};
use super::level::{LevelState, Levels, RenderMode, RendererMode};
use super::material::{MarchSettings, NnSettings, ShownRenderer};
use super::tf::{set_widgets, TfBase, TfColours, TfHistory, TfWidget};
use super::volume::LoadedVolume;
use crate::tf::preset::Preset;
use crate::tf::{Bounds, Shape, TransferFunction, Widget};
use bevy::prelude::*;
use bevy_egui::{egui, EguiContexts, EguiPrimaryContextPass};
use std::path::PathBuf;

/// Whether the overlay is drawn (hidden while comparison screenshots are taken).
#[derive(Resource, Debug, Clone, Copy)]
pub struct OverlayVisible(pub bool);

/// Drawing tool on the scatter plot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Tool {
    /// Click selects the top widget; dragging moves it; its corner handle resizes it.
    #[default]
    Select,
    /// Drag a rectangle.
    Rectangle,
    /// Drag an ellipse's bounding box.
    Ellipse,
    /// Drag a free-hand polygon.
    Lasso,
}

/// What colours the scatter plot's points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PointColour {
    /// The current TF.
    #[default]
    Tf,
    /// One attribute of the landmark.
    Attribute(usize),
    /// The landmark's weight (log scale).
    Weight,
}

/// The attribute profile of one widget's voxels: the widget (entity, shape, level) it was
/// computed for, mean and sd per channel, and the voxel count.
type Profile = (Entity, Widget, usize, Vec<(f64, f64)>, usize);

/// The overlay's editing state.
#[derive(Resource, Debug, Clone)]
pub struct OverlayState {
    tool: Tool,
    colour: [f32; 3],
    opacity: f32,
    point_size: f32,
    point_colour: PointColour,
    zoom: f32,
    pan: egui::Vec2,
    selected: Option<Entity>,
    drag_start: Option<[f32; 2]>,
    lasso: Vec<[f32; 2]>,
    moving: Option<([f32; 2], Widget, bool)>,
    preset_path: String,
    message: String,
    compare_levels: String,
    compare_full: bool,
    compare_position: bool,
    compare_out: String,
    frame_ms: f64,
    profile: Option<Profile>,
}

impl Default for OverlayState {
    fn default() -> Self {
        Self {
            tool: Tool::Rectangle,
            colour: [0.9, 0.3, 0.2],
            opacity: 0.6,
            point_size: 2.0,
            point_colour: PointColour::Tf,
            zoom: 1.0,
            pan: egui::Vec2::ZERO,
            selected: None,
            drag_start: None,
            lasso: Vec::new(),
            moving: None,
            preset_path: "tf.json".into(),
            message: String::new(),
            compare_levels: "1,2,3".into(),
            compare_full: true,
            compare_position: true,
            compare_out: "comparison.png".into(),
            frame_ms: 0.0,
            profile: None,
        }
    }
}

/// Draws the overlay.
pub struct OverlayPlugin;

impl Plugin for OverlayPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<OverlayState>()
            .insert_resource(OverlayVisible(true))
            .add_systems(EguiPrimaryContextPass, overlay)
            .add_systems(Update, keep_camera_off_the_overlay);
    }
}

/// The orbit camera ignores the pointer while egui uses it.
fn keep_camera_off_the_overlay(
    wants: Option<Res<bevy_egui::input::EguiWantsInput>>,
    mut cameras: Query<&mut bevy_panorbit_camera::PanOrbitCamera>,
) {
    let busy = wants.is_some_and(|w| w.wants_any_pointer_input());
    for mut c in &mut cameras {
        if c.enabled == busy {
            c.enabled = !busy;
        }
    }
}

fn egui_colour(c: [f32; 4]) -> egui::Color32 {
    let a = c[3].clamp(0.0, 1.0);
    egui::Color32::from_rgba_unmultiplied(
        (c[0].clamp(0.0, 1.0) * 255.0) as u8,
        (c[1].clamp(0.0, 1.0) * 255.0) as u8,
        (c[2].clamp(0.0, 1.0) * 255.0) as u8,
        ((0.25 + 0.75 * a) * 255.0) as u8,
    )
}

fn ramp(v: f32) -> egui::Color32 {
    let v = v.clamp(0.0, 1.0);
    egui::Color32::from_rgb(
        (40.0 + 215.0 * v) as u8,
        (60.0 + 160.0 * (1.0 - (2.0 * v - 1.0).abs())) as u8,
        (200.0 * (1.0 - v) + 30.0) as u8,
    )
}

/// The plot's mapping between embedding and screen coordinates.
struct PlotFrame {
    rect: egui::Rect,
    centre: [f32; 2],
    scale: f32,
}

impl PlotFrame {
    fn new(rect: egui::Rect, bounds: Bounds, zoom: f32, pan: egui::Vec2) -> Self {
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

    fn to_screen(&self, p: [f32; 2]) -> egui::Pos2 {
        let c = self.rect.center();
        egui::pos2(
            c.x + (p[0] - self.centre[0]) * self.scale,
            c.y - (p[1] - self.centre[1]) * self.scale,
        )
    }

    fn to_embedding(&self, s: egui::Pos2) -> [f32; 2] {
        let c = self.rect.center();
        [
            self.centre[0] + (s.x - c.x) / self.scale,
            self.centre[1] - (s.y - c.y) / self.scale,
        ]
    }
}

/// The shape dragged from `a` to `b` with `tool`.
fn dragged_shape(tool: Tool, a: [f32; 2], b: [f32; 2]) -> Option<Shape> {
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

fn draw_shape(painter: &egui::Painter, frame: &PlotFrame, w: &Widget, selected: bool) {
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
    let outline: Vec<egui::Pos2> = match &w.shape {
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
    };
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

/// The attribute profile (mean, sd per channel) of the voxels whose max-influence landmark
/// lies under `widget` in the plot (`shown`, points of a level of `landmarks`), and their
/// count.
fn profile(
    volume: &crate::volume::Volume,
    shown: &ShownPoints<'_>,
    landmarks: usize,
    max_influence: &[u32],
    widget: &Widget,
) -> (Vec<(f64, f64)>, usize) {
    let mut inside = vec![false; landmarks];
    for l in shown.inside(&widget.shape) {
        inside[l as usize] = true;
    }
    let d = volume.channel_count();
    let attrs = volume.attributes_slice();
    let mut sum = vec![0.0f64; d];
    let mut sq = vec![0.0f64; d];
    let mut n = 0usize;
    for (v, &l) in max_influence.iter().enumerate() {
        if inside.get(l as usize).copied().unwrap_or(false) {
            n += 1;
            for (c, &x) in attrs[v * d..(v + 1) * d].iter().enumerate() {
                sum[c] += x as f64;
                sq[c] += (x as f64) * (x as f64);
            }
        }
    }
    let stats = (0..d)
        .map(|c| {
            if n == 0 {
                return (0.0, 0.0);
            }
            let mean = sum[c] / n as f64;
            (mean, (sq[c] / n as f64 - mean * mean).max(0.0).sqrt())
        })
        .collect();
    (stats, n)
}

#[allow(clippy::too_many_arguments)]
fn overlay(
    mut contexts: EguiContexts,
    mut commands: Commands,
    visible: Res<OverlayVisible>,
    mut state: ResMut<OverlayState>,
    mut renderer: ResMut<RendererMode>,
    mut levels: ResMut<Levels>,
    mut march: ResMut<MarchSettings>,
    shown: Res<ShownRenderer>,
    colours: Res<TfColours>,
    mut history: ResMut<TfHistory>,
    mut base: ResMut<TfBase>,
    volume: Res<LoadedVolume>,
    time: Res<Time<Real>>,
    mut widget_mut: Query<(Entity, &mut TfWidget)>,
    mut compare: ResMut<ComparisonRequest>,
    (mut drill, mut drill_back, mut nn): (
        ResMut<DrillState>,
        ResMut<DrillBack>,
        ResMut<NnSettings>,
    ),
) -> Result {
    let dt = time.delta_secs_f64() * 1e3;
    state.frame_ms = if state.frame_ms == 0.0 {
        dt
    } else {
        0.9 * state.frame_ms + 0.1 * dt
    };
    if !visible.0 {
        return Ok(());
    }
    let ctx = contexts.ctx_mut()?;
    let mut list: Vec<(Entity, TfWidget)> =
        widget_mut.iter().map(|(e, w)| (e, w.clone())).collect();
    list.sort_by_key(|(e, w)| (w.order, *e));
    let all_entities: Vec<Entity> = list.iter().map(|(e, _)| *e).collect();
    let level = renderer.level;
    // The widgets live on the TF's home level; elsewhere the level shows them carried.
    let home = base.home;
    let drilled_here = drill.top().is_some_and(|v| v.level == level);
    if home.is_some_and(|h| h != level) && !drilled_here {
        list.clear();
    }
    let current: Vec<Widget> = list.iter().map(|(_, w)| w.widget.clone()).collect();
    let data = levels.get(level);
    let mut replace: Option<Vec<Widget>> = None;
    // Started after the window is drawn (the plot borrows the drill-down state).
    let mut start_drill: Option<(Vec<u32>, Vec<crate::tf::Rgba>)> = None;

    let height = (ctx.content_rect().height() - 24.0).max(200.0);
    egui::Window::new("hsne-volume")
        .default_pos([8.0, 8.0])
        .default_width(360.0)
        .default_height(height)
        .max_height(height)
        .vscroll(true)
        .show(ctx, |ui| {
            {
                ui.heading("hsne-volume");
                // Renderer, level, step.
                ui.horizontal(|ui| {
                    ui.label("mode");
                    let mut mode = renderer.mode;
                    ui.selectable_value(&mut mode, RenderMode::Channel, "channel");
                    if levels.count() > 0 {
                        ui.selectable_value(&mut mode, RenderMode::Full, "full data");
                        ui.selectable_value(&mut mode, RenderMode::Position, "2D position");
                    }
                    if mode != renderer.mode {
                        renderer.mode = mode;
                    }
                });
                if levels.count() > 0 {
                    ui.horizontal(|ui| {
                        ui.label("level");
                        let mut l = renderer.level;
                        egui::ComboBox::from_id_salt("level")
                            .selected_text(format!("{l}"))
                            .show_ui(ui, |ui| {
                                for i in 1..=levels.count() {
                                    ui.selectable_value(&mut l, i, format!("level {i}"));
                                }
                            });
                        if l != renderer.level {
                            renderer.level = l;
                            // Start building at once; the old picture stays meanwhile.
                            levels.request(l);
                        }
                        match levels.state(renderer.level) {
                            LevelState::Ready => {
                                ui.label(format!(
                                    "{} landmarks",
                                    data.as_ref().map_or(0, |d| d.embedding.len())
                                ));
                            }
                            LevelState::Building(s) => {
                                ui.spinner();
                                ui.label(format!(
                                    "loading the level (hierarchy, embedding, maps)… {s:.0} s"
                                ));
                            }
                            LevelState::Failed(e) => {
                                ui.colored_label(egui::Color32::LIGHT_RED, e);
                            }
                            LevelState::Absent => {}
                        }
                    });
                    ui.horizontal(|ui| {
                        ui.label("NN search (GPU: cell)");
                        let mut p = nn.0;
                        let mut beam = p.beam as u32;
                        ui.add(egui::Slider::new(&mut beam, 1..=16).text("list"));
                        p.beam = beam as usize;
                        ui.checkbox(&mut p.uniform_shortcut, "uniform cells")
                            .on_hover_text(
                                "answer cells whose corners share one landmark without a search",
                            );
                        ui.checkbox(&mut p.ray_candidate, "previous sample")
                            .on_hover_text("start from the previous sample's landmark on the ray");
                        if p != nn.0 {
                            nn.0 = p;
                        }
                    });
                    ui.label("(exact and hnsw backends: `hsne-volume render` / `compare`)");
                }
                let mut step = march.step;
                ui.add(
                    egui::Slider::new(&mut step, 0.05..=4.0)
                        .logarithmic(true)
                        .text("step (voxels)"),
                );
                let mut tau = march.early_termination;
                ui.add(egui::Slider::new(&mut tau, 0.5..=1.0).text("early termination"));
                if step != march.step || tau != march.early_termination {
                    march.step = step;
                    march.early_termination = tau;
                }
                ui.label(format!(
                    "frame {:.1} ms  ·  showing {}",
                    state.frame_ms,
                    match shown.0 {
                        Some(r) if r.mode != RenderMode::Channel =>
                            format!("{:?}, level {}", r.mode, r.level),
                        Some(r) => format!("{:?}", r.mode),
                        None => "nothing yet".into(),
                    }
                ));
                ui.label(
                    "camera: drag orbit, right-drag pan, wheel zoom; R reset, 1–3 saved views",
                );
                ui.separator();

                let Some(data) = data.as_ref() else {
                    ui.label("(the embedding appears once a level is shown)");
                    return;
                };
                // The points shown: the level's landmarks, or a drill-down's.
                let shown = shown_points(&drill, level, &data.embedding);
                let drilled = drill.top().filter(|v| v.level == level).is_some();
                let Ok(bounds) = Bounds::of_points(shown.points) else {
                    ui.label("this embedding has no extent");
                    return;
                };
                ui.horizontal_wrapped(|ui| {
                    let crumbs = drill.breadcrumb();
                    if crumbs.is_empty() {
                        ui.label(format!("embedding of level {level}"));
                    } else {
                        let mut text = format!("level {}", crumbs[0].0);
                        for (_, l, n) in &crumbs {
                            text += &format!(" › drill-down into level {l} ({n} landmarks)");
                        }
                        ui.label(text);
                        if ui.button("back up").clicked() {
                            drill_back.0 = true;
                        }
                    }
                    if drill.busy() {
                        ui.spinner();
                        ui.label("drilling down…");
                    }
                });
                if let Some(m) = &drill.message {
                    ui.colored_label(egui::Color32::LIGHT_RED, m);
                }
                if let Some(h) = home.filter(|&h| h != level && !drilled) {
                    ui.label(format!(
                    "the TF is painted on level {h} and shown here carried; a new widget makes \
                     level {level} its home"
                ));
                }
                // Tools.
                ui.horizontal(|ui| {
                    ui.selectable_value(&mut state.tool, Tool::Select, "select");
                    ui.selectable_value(&mut state.tool, Tool::Rectangle, "rectangle");
                    ui.selectable_value(&mut state.tool, Tool::Ellipse, "ellipse");
                    ui.selectable_value(&mut state.tool, Tool::Lasso, "lasso");
                });
                ui.horizontal(|ui| {
                    ui.label("colour by");
                    let d = volume.0.channel_count();
                    let mut pc = state.point_colour;
                    ui.selectable_value(&mut pc, PointColour::Tf, "TF");
                    ui.selectable_value(&mut pc, PointColour::Weight, "weight");
                    let mut ch = match pc {
                        PointColour::Attribute(c) => c,
                        _ => 0,
                    };
                    let is_attr = matches!(pc, PointColour::Attribute(_));
                    if ui.selectable_label(is_attr, "attribute").clicked() {
                        pc = PointColour::Attribute(ch);
                    }
                    if is_attr {
                        ui.add(egui::DragValue::new(&mut ch).range(0..=d - 1));
                        pc = PointColour::Attribute(ch);
                    }
                    state.point_colour = pc;
                });
                ui.add(egui::Slider::new(&mut state.point_size, 0.5..=6.0).text("point size"));

                // The scatter plot.
                let side = ui.available_width().min(420.0);
                let (response, painter) =
                    ui.allocate_painter(egui::vec2(side, side), egui::Sense::click_and_drag());
                painter.rect_filled(response.rect, 4.0, egui::Color32::from_gray(18));
                if response.hovered() {
                    let scroll = ui.input(|i| i.smooth_scroll_delta.y);
                    if scroll != 0.0 {
                        state.zoom = (state.zoom * (scroll * 0.005).exp()).clamp(0.2, 50.0);
                    }
                }
                if response.dragged_by(egui::PointerButton::Secondary)
                    || response.dragged_by(egui::PointerButton::Middle)
                {
                    state.pan += response.drag_delta();
                }
                let frame = PlotFrame::new(response.rect, bounds, state.zoom, state.pan);
                let painter = painter.with_clip_rect(response.rect);
                let weights_max = data.weights.iter().cloned().fold(1.0f32, f32::max).ln_1p();
                let attrs = volume.0.attributes_slice();
                let d = volume.0.channel_count();
                let original = data.maps.landmarks.original_voxel();
                for (l, p) in shown.iter() {
                    let l = l as usize;
                    let c = match state.point_colour {
                        PointColour::Tf => colours
                            .landmark_colours
                            .get(l)
                            .filter(|_| colours.level == level)
                            .map_or(egui::Color32::GRAY, |&c| egui_colour(c)),
                        PointColour::Weight => {
                            ramp(data.weights.get(l).map_or(0.0, |w| w.ln_1p() / weights_max))
                        }
                        PointColour::Attribute(ch) => {
                            ramp(attrs[original[l] as usize * d + ch.min(d - 1)])
                        }
                    };
                    painter.circle_filled(frame.to_screen(p), state.point_size, c);
                }
                let selected = state.selected.filter(|e| list.iter().any(|(x, _)| x == e));
                for (e, w) in &list {
                    draw_shape(&painter, &frame, &w.widget, Some(*e) == selected);
                }
                // The selected widget's resize handle: its bounding box's top-right corner.
                let handle = selected
                    .and_then(|e| list.iter().find(|(x, _)| *x == e))
                    .map(|(_, w)| {
                        let (lo, hi) = shape_bounds(&w.widget.shape);
                        (frame.to_screen([hi[0], hi[1]]), lo)
                    });
                if let Some((h, _)) = handle {
                    painter.rect_filled(
                        egui::Rect::from_center_size(h, egui::vec2(8.0, 8.0)),
                        1.0,
                        egui::Color32::WHITE,
                    );
                }

                // Pointer interaction (primary button).
                let pointer = response.interact_pointer_pos();
                if response.drag_started_by(egui::PointerButton::Primary) {
                    if let Some(s) = pointer {
                        let p = frame.to_embedding(s);
                        match state.tool {
                            Tool::Select => {
                                let on_handle = handle.is_some_and(|(h, _)| h.distance(s) < 8.0);
                                let hit = if on_handle {
                                    selected
                                } else {
                                    list.iter()
                                        .rev()
                                        .find(|(_, w)| w.widget.shape.contains(p))
                                        .map(|(e, _)| *e)
                                };
                                state.selected = hit;
                                if let Some((_, w)) =
                                    hit.and_then(|e| list.iter().find(|(x, _)| *x == e))
                                {
                                    history.push(level, current.clone());
                                    state.moving = Some((p, w.widget.clone(), on_handle));
                                }
                            }
                            Tool::Lasso => state.lasso = vec![p],
                            _ => state.drag_start = Some(p),
                        }
                    }
                }
                if response.dragged_by(egui::PointerButton::Primary) {
                    if let Some(s) = pointer {
                        let p = frame.to_embedding(s);
                        match state.tool {
                            Tool::Select => {
                                if let (Some((start, original, resize)), Some(e)) =
                                    (state.moving.clone(), selected)
                                {
                                    if let Ok((_, mut w)) = widget_mut.get_mut(e) {
                                        w.widget.shape = if resize {
                                            let (lo, hi) = shape_bounds(&original.shape);
                                            let f = [
                                                ((p[0] - lo[0]) / (hi[0] - lo[0]).max(1e-6))
                                                    .max(0.02),
                                                ((p[1] - lo[1]) / (hi[1] - lo[1]).max(1e-6))
                                                    .max(0.02),
                                            ];
                                            let _ = start;
                                            scaled(&original.shape, lo, f)
                                        } else {
                                            moved(
                                                &original.shape,
                                                [p[0] - start[0], p[1] - start[1]],
                                            )
                                        };
                                    }
                                }
                            }
                            Tool::Lasso => {
                                if state
                                    .lasso
                                    .last()
                                    .is_none_or(|q| frame.to_screen(*q).distance(s) > 3.0)
                                {
                                    state.lasso.push(p);
                                }
                                let pts: Vec<egui::Pos2> =
                                    state.lasso.iter().map(|&q| frame.to_screen(q)).collect();
                                painter.add(egui::Shape::line(
                                    pts,
                                    egui::Stroke::new(1.5, egui::Color32::WHITE),
                                ));
                            }
                            tool => {
                                if let Some(shape) =
                                    state.drag_start.and_then(|a| dragged_shape(tool, a, p))
                                {
                                    let preview = Widget::new(shape, state.colour, state.opacity);
                                    draw_shape(&painter, &frame, &preview, true);
                                }
                            }
                        }
                    }
                }
                if response.drag_stopped_by(egui::PointerButton::Primary) {
                    let end = pointer
                        .or(ui.input(|i| i.pointer.latest_pos()))
                        .map(|s| frame.to_embedding(s));
                    let shape = match state.tool {
                        Tool::Select => {
                            state.moving = None;
                            None
                        }
                        Tool::Lasso => {
                            let pts = std::mem::take(&mut state.lasso);
                            (pts.len() >= 3).then_some(Shape::Lasso { points: pts })
                        }
                        tool => state
                            .drag_start
                            .take()
                            .zip(end)
                            .and_then(|(a, b)| dragged_shape(tool, a, b)),
                    };
                    if let Some(shape) = shape {
                        let mut next = if !drilled && base.rehome(level, &colours) {
                            Vec::new()
                        } else {
                            current.clone()
                        };
                        next.push(Widget::new(shape, state.colour, state.opacity));
                        history.push(level, current.clone());
                        replace = Some(next);
                    }
                }
                if response.clicked() && state.tool == Tool::Select {
                    if let Some(s) = pointer {
                        let p = frame.to_embedding(s);
                        state.selected = list
                            .iter()
                            .rev()
                            .find(|(_, w)| w.widget.shape.contains(p))
                            .map(|(e, _)| *e);
                    }
                }

                // New widgets' colour, the selected widget's colour and opacity.
                ui.horizontal(|ui| {
                    ui.label("new widget");
                    ui.color_edit_button_rgb(&mut state.colour);
                    ui.add(egui::Slider::new(&mut state.opacity, 0.0..=1.0).text("opacity"));
                });
                if let Some(e) = selected {
                    if let Ok((_, mut w)) = widget_mut.get_mut(e) {
                        let mut c = w.widget.colour;
                        let mut o = w.widget.opacity;
                        ui.horizontal(|ui| {
                            ui.label("selected");
                            ui.color_edit_button_rgb(&mut c);
                            ui.add(egui::Slider::new(&mut o, 0.0..=1.0).text("opacity"));
                        });
                        if c != w.widget.colour || o != w.widget.opacity {
                            w.widget.colour = c;
                            w.widget.opacity = o;
                        }
                        if level >= 2
                            && !drill.busy()
                            && ui.button("drill down into the selection").clicked()
                        {
                            let sel = shown.inside(&w.widget.shape);
                            let shown_colours = if colours.level == level {
                                colours.landmark_colours.clone()
                            } else {
                                data.landmark_colours.clone()
                            };
                            start_drill = Some((sel, shown_colours));
                        }
                        if ui.button("delete selected widget").clicked() {
                            history.push(level, current.clone());
                            commands.entity(e).despawn();
                            state.selected = None;
                        }
                    }
                }
                ui.horizontal(|ui| {
                    let (can_undo, can_redo) = history.can();
                    let undo = ui
                        .add_enabled(can_undo, egui::Button::new("undo"))
                        .clicked()
                        || ui.input(|i| i.modifiers.command && i.key_pressed(egui::Key::Z));
                    let redo = ui
                        .add_enabled(can_redo, egui::Button::new("redo"))
                        .clicked()
                        || ui.input(|i| i.modifiers.command && i.key_pressed(egui::Key::Y));
                    if undo {
                        if let Some(w) = history.undo(level, current.clone()) {
                            replace = Some(w);
                        }
                    }
                    if redo {
                        if let Some(w) = history.redo(level, current.clone()) {
                            replace = Some(w);
                        }
                    }
                    if ui.button("clear").clicked() && !current.is_empty() {
                        history.push(level, current.clone());
                        replace = Some(Vec::new());
                    }
                });
                ui.horizontal(|ui| {
                    ui.label("preset");
                    ui.text_edit_singleline(&mut state.preset_path);
                });
                ui.horizontal(|ui| {
                    let path = PathBuf::from(&state.preset_path);
                    if ui.button("save").clicked() {
                        let tf = TransferFunction::new(current.clone());
                        state.message = match Preset::new(format!("level {level}"), &tf).save(&path)
                        {
                            Ok(()) => format!("saved {}", path.display()),
                            Err(e) => format!("cannot save: {e}"),
                        };
                    }
                    if ui.button("load").clicked() {
                        state.message = match Preset::load(&path).and_then(|p| {
                            let tf = p.transfer_function();
                            tf.validate().map(|_| tf)
                        }) {
                            Ok(tf) => {
                                history.push(level, current.clone());
                                base.rehome(level, &colours);
                                replace = Some(tf.widgets);
                                format!("loaded {}", path.display())
                            }
                            Err(e) => format!("cannot load: {e}"),
                        };
                    }
                });
                if !state.message.is_empty() {
                    ui.label(state.message.clone());
                }

                // Attribute profile of the selected widget.
                if let Some((e, w)) = selected.and_then(|e| list.iter().find(|(x, _)| *x == e)) {
                    let stale = state.profile.as_ref().is_none_or(|(pe, pw, pl, _, _)| {
                        *pe != *e || *pw != w.widget || *pl != level
                    });
                    if stale {
                        let (stats, n) = profile(
                            &volume.0,
                            &shown,
                            data.embedding.len(),
                            &data.maps.max_influence,
                            &w.widget,
                        );
                        state.profile = Some((*e, w.widget.clone(), level, stats, n));
                    }
                    if let Some((_, _, _, stats, n)) = &state.profile {
                        ui.label(format!(
                            "profile of the {n} voxels under the selected widget (mean ± sd)"
                        ));
                        let names = volume.0.channel_names();
                        for (c, (m, sd)) in stats.iter().enumerate() {
                            ui.horizontal(|ui| {
                                let name =
                                    names.get(c).cloned().unwrap_or_else(|| format!("ch {c}"));
                                ui.add_sized(
                                    [70.0, 12.0],
                                    egui::Label::new(egui::RichText::new(name).small()),
                                );
                                let (r, p) = ui.allocate_painter(
                                    egui::vec2(160.0, 10.0),
                                    egui::Sense::hover(),
                                );
                                let x = |v: f64| {
                                    r.rect.left() + (v.clamp(0.0, 1.0) as f32) * r.rect.width()
                                };
                                p.rect_filled(r.rect, 0.0, egui::Color32::from_gray(30));
                                p.rect_filled(
                                    egui::Rect::from_x_y_ranges(
                                        x(m - sd)..=x(m + sd),
                                        r.rect.y_range(),
                                    ),
                                    0.0,
                                    egui::Color32::from_rgb(90, 120, 200),
                                );
                                p.vline(
                                    x(*m),
                                    r.rect.y_range(),
                                    egui::Stroke::new(2.0, egui::Color32::WHITE),
                                );
                                ui.label(egui::RichText::new(format!("{m:.2} ± {sd:.2}")).small());
                            });
                        }
                    }
                }
                ui.separator();
                // Comparison screenshots.
                ui.label("comparison grid (same view, each level × mode)");
                ui.horizontal(|ui| {
                    ui.label("levels");
                    ui.text_edit_singleline(&mut state.compare_levels);
                });
                ui.horizontal(|ui| {
                    ui.checkbox(&mut state.compare_full, "full data");
                    ui.checkbox(&mut state.compare_position, "2D position");
                });
                ui.horizontal(|ui| {
                    ui.label("out");
                    ui.text_edit_singleline(&mut state.compare_out);
                });
                if compare.running() {
                    ui.horizontal(|ui| {
                        ui.spinner();
                        ui.label(compare.progress());
                    });
                } else if ui.button("record comparison").clicked() {
                    let levels_list: Vec<usize> = state
                        .compare_levels
                        .split(',')
                        .filter_map(|s| s.trim().parse().ok())
                        .filter(|&l| l >= 1 && l <= levels.count())
                        .collect();
                    let mut modes = Vec::new();
                    if state.compare_full {
                        modes.push(RenderMode::Full);
                    }
                    if state.compare_position {
                        modes.push(RenderMode::Position);
                    }
                    match compare.start(levels_list, modes, PathBuf::from(&state.compare_out)) {
                        Ok(()) => state.message.clear(),
                        Err(e) => state.message = e,
                    }
                }
                if let Some(m) = compare.last_message() {
                    ui.label(m);
                }
            }
        });
    if let Some((selected, shown_colours)) = start_drill {
        drill.start(&levels, level, selected, shown_colours);
    }
    if let Some(next) = replace {
        set_widgets(&mut commands, all_entities, &next);
        state.selected = None;
    }
    Ok(())
}
