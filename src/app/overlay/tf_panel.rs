//! The transfer-function panel: the shown level's embedding (or drill-down) as a scatter plot
//! with its TF widgets, the tools that draw and edit them, presets, drill-down and the
//! attribute profile of the selected widget's voxels.

use super::plot::{draw_shape, egui_colour, ramp, PlotFrame};
use super::profile::profile;
use super::shapes::{dragged_shape, moved, scaled, shape_bounds};
use super::{OverlayState, PointColour, Tool};
use crate::app::drill::{shown_points, DrillState, ShownPoints};
use crate::app::intent::{Brush, DrillBack, EditTf, OverlayVisible, StartDrill};
use crate::app::level::{Levels, RenderMode, RendererMode};
use crate::app::selection::Selection;
use crate::app::tf::{TfBase, TfColours, TfHistory, TfWidget};
use crate::app::volume::LoadedVolume;
use crate::pipeline::PreparedLevel;
use crate::tf::preset::Preset;
use crate::tf::{Bounds, Shape, TransferFunction, Widget};
use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy_egui::{egui, EguiContexts};
use std::path::PathBuf;

/// What the TF panel reads.
#[derive(SystemParam)]
pub struct TfView<'w, 's> {
    renderer: Res<'w, RendererMode>,
    levels: Res<'w, Levels>,
    colours: Res<'w, TfColours>,
    history: Res<'w, TfHistory>,
    base: Res<'w, TfBase>,
    volume: Res<'w, LoadedVolume>,
    drill: Res<'w, DrillState>,
    selection: Res<'w, Selection>,
    widgets: Query<'w, 's, (Entity, &'static TfWidget)>,
}

/// What the TF panel sends.
#[derive(SystemParam)]
pub struct TfSend<'w> {
    edits: MessageWriter<'w, EditTf>,
    drills: MessageWriter<'w, StartDrill>,
    backs: MessageWriter<'w, DrillBack>,
    brushes: MessageWriter<'w, Brush>,
}

/// What one frame of the panel works on: the shown level, its widgets in stacking order (none
/// when the TF lives on another level), and its data.
struct Shown<'a> {
    level: usize,
    list: Vec<(Entity, TfWidget)>,
    data: &'a PreparedLevel,
    points: ShownPoints<'a>,
    drilled: bool,
}

impl Shown<'_> {
    fn current(&self) -> Vec<Widget> {
        self.list.iter().map(|(_, w)| w.widget.clone()).collect()
    }

    fn find(&self, e: Entity) -> Option<&TfWidget> {
        self.list.iter().find(|(x, _)| *x == e).map(|(_, w)| w)
    }
}

/// Draws the TF panel.
pub fn tf_panel(
    mut contexts: EguiContexts,
    visible: Res<OverlayVisible>,
    mut state: ResMut<OverlayState>,
    p: TfView,
    mut send: TfSend,
) -> Result {
    if !visible.0 || p.levels.count() == 0 {
        state.tf_right = None;
        return Ok(());
    }
    let ctx = contexts.ctx_mut()?;
    let level = p.renderer.level;
    let data = p.levels.get(level);
    let mut root = super::root_ui(ctx, "transfer function panel");
    // On the right, so that it and the view panel on the left leave the middle to the volume.
    let panel = egui::Panel::right("transfer function panel")
        .resizable(true)
        .default_size(360.0)
        .min_size(240.0)
        .max_size(460.0)
        .show(&mut root, |ui| {
            egui::ScrollArea::vertical()
                .auto_shrink([false, false])
                .show(ui, |ui| {
                    ui.heading("transfer function");
                    let Some(data) = data.as_deref() else {
                        ui.label("(the embedding appears once the level is built)");
                        return;
                    };
                    let mut list: Vec<(Entity, TfWidget)> =
                        p.widgets.iter().map(|(e, w)| (e, w.clone())).collect();
                    list.sort_by_key(|(e, w)| (w.order, *e));
                    let drilled = p.drill.top().is_some_and(|v| v.level == level);
                    // The widgets live on the TF's home level; elsewhere the level shows them carried.
                    if p.base.home.is_some_and(|h| h != level) && !drilled {
                        list.clear();
                    }
                    let shown = Shown {
                        level,
                        list,
                        data,
                        points: shown_points(&p.drill, level, &data.embedding),
                        drilled,
                    };
                    breadcrumb(ui, &p, &mut send, &shown);
                    tools(ui, &mut state, p.volume.0.channel_count());
                    scatter_plot(ui, &mut state, &p, &mut send, &shown);
                    selection_details(ui, &p, &mut send, &shown);
                    widget_controls(ui, &mut state, &p, &mut send, &shown);
                    presets(ui, &mut state, &p, &mut send, &shown);
                    segmentation(ui, &mut state, &p, &shown);
                    profile_of_selection(ui, &mut state, &p, &shown);
                });
        });
    state.tf_right = Some(panel.response.rect.left());
    Ok(())
}

fn breadcrumb(ui: &mut egui::Ui, p: &TfView, send: &mut TfSend, shown: &Shown) {
    let level = shown.level;
    ui.horizontal_wrapped(|ui| {
        let crumbs = p.drill.breadcrumb();
        if crumbs.is_empty() {
            ui.label(format!("embedding of level {level}"));
        } else {
            let mut text = format!("level {}", crumbs[0].0);
            for (_, l, n) in &crumbs {
                text += &format!(" › drill-down into level {l} ({n} landmarks)");
            }
            ui.label(text);
            if ui.button("back up").clicked() {
                send.backs.write(DrillBack);
            }
        }
        if p.drill.busy() {
            ui.spinner();
            ui.label("drilling down…");
        }
    });
    if let Some(m) = &p.drill.message {
        ui.colored_label(egui::Color32::LIGHT_RED, m);
    }
    if let Some(h) = p.base.home.filter(|&h| h != level && !shown.drilled) {
        ui.label(format!(
            "the TF is painted on level {h} and shown here carried; a new widget makes level \
             {level} its home"
        ));
    }
}

fn tools(ui: &mut egui::Ui, state: &mut OverlayState, channels: usize) {
    ui.horizontal_wrapped(|ui| {
        ui.selectable_value(&mut state.tool, Tool::Select, "select");
        ui.selectable_value(&mut state.tool, Tool::Rectangle, "rectangle");
        ui.selectable_value(&mut state.tool, Tool::Ellipse, "ellipse");
        ui.selectable_value(&mut state.tool, Tool::Lasso, "lasso");
    });
    ui.horizontal_wrapped(|ui| {
        ui.label("a drawn shape");
        ui.selectable_value(&mut state.brushing, false, "adds a widget");
        ui.selectable_value(&mut state.brushing, true, "brushes")
            .on_hover_text("highlights the voxels of the landmarks in it, without editing the TF");
    });
    ui.horizontal_wrapped(|ui| {
        ui.label("colour by");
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
            ui.add(egui::DragValue::new(&mut ch).range(0..=channels - 1));
            pc = PointColour::Attribute(ch);
        }
        state.point_colour = pc;
    });
    ui.add(egui::Slider::new(&mut state.point_size, 0.5..=6.0).text("point size"));
}

/// The selected widget, if it is among those shown.
fn selection(state: &OverlayState, shown: &Shown) -> Option<Entity> {
    state.selected.filter(|e| shown.find(*e).is_some())
}

fn scatter_plot(
    ui: &mut egui::Ui,
    state: &mut OverlayState,
    p: &TfView,
    send: &mut TfSend,
    shown: &Shown,
) {
    let Ok(bounds) = Bounds::of_points(shown.points.points) else {
        ui.label("this embedding has no extent");
        return;
    };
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
    draw_points(&painter, &frame, state, p, shown);
    let selected = selection(state, shown);
    for (e, w) in &shown.list {
        draw_shape(&painter, &frame, &w.widget, Some(*e) == selected);
    }
    draw_selection(&painter, &frame, state, p, shown);
    // The selected widget's resize handle: its bounding box's top-right corner.
    let handle = selected.and_then(|e| shown.find(e)).map(|w| {
        let (_, hi) = shape_bounds(&w.widget.shape);
        frame.to_screen([hi[0], hi[1]])
    });
    if let Some(h) = handle {
        painter.rect_filled(
            egui::Rect::from_center_size(h, egui::vec2(8.0, 8.0)),
            1.0,
            egui::Color32::WHITE,
        );
    }
    pointer_edits(ui, &response, &painter, &frame, handle, state, send, shown);
}

/// The brush's outline and brushed points, and a ring around the picked landmark.
fn draw_selection(
    painter: &egui::Painter,
    frame: &PlotFrame,
    state: &OverlayState,
    p: &TfView,
    shown: &Shown,
) {
    let lit = egui::Color32::from_rgb(255, 217, 26);
    if let Some(b) = p.selection.brush_on(shown.level) {
        super::plot::draw_outline(painter, frame, &b.shape, lit);
        let brushed: std::collections::HashSet<u32> = b.landmarks.iter().copied().collect();
        for (l, pos) in shown.points.iter().filter(|(l, _)| brushed.contains(l)) {
            let _ = l;
            painter.circle_filled(frame.to_screen(pos), state.point_size + 0.5, lit);
        }
    }
    let picked = p
        .selection
        .picked
        .as_ref()
        .filter(|k| k.level == shown.level);
    if let Some(l) = picked.and_then(|k| k.landmark) {
        if let Some((_, pos)) = shown.points.iter().find(|(m, _)| *m == l) {
            let at = frame.to_screen(pos);
            painter.circle_stroke(at, 7.0, egui::Stroke::new(2.5, egui::Color32::BLACK));
            painter.circle_stroke(at, 7.0, egui::Stroke::new(1.5, egui::Color32::WHITE));
        }
    }
}

/// The picked voxel's landmark and attributes, and the brush's size, under the plot.
fn selection_details(ui: &mut egui::Ui, p: &TfView, send: &mut TfSend, shown: &Shown) {
    let sel = &*p.selection;
    if let Some(b) = sel.brush_on(shown.level) {
        ui.horizontal_wrapped(|ui| {
            ui.label(format!(
                "brush: {} landmarks highlighted",
                b.landmarks.len()
            ));
            if ui.button("clear brush").clicked() {
                send.brushes.write(Brush(None));
            }
        });
    }
    match (&sel.picked, &sel.message) {
        (Some(k), _) => {
            egui::CollapsingHeader::new(format!(
                "picked voxel {:?} · landmark {} of level {}",
                k.voxel,
                k.landmark.map_or("none".into(), |l| l.to_string()),
                k.level
            ))
            .default_open(true)
            .show(ui, |ui| {
                egui::Grid::new("picked values")
                    .striped(true)
                    .show(ui, |ui| {
                        for (name, v) in &k.values {
                            ui.label(name);
                            ui.label(format!("{v:.4}"));
                            ui.end_row();
                        }
                    });
                ui.label("(normalised values)");
            });
        }
        (None, Some(m)) => {
            ui.label(format!("pick: {m}"));
        }
        _ => {
            ui.label("click the volume to pick a voxel");
        }
    }
}

fn draw_points(
    painter: &egui::Painter,
    frame: &PlotFrame,
    state: &OverlayState,
    p: &TfView,
    shown: &Shown,
) {
    let data = shown.data;
    let weights_max = data.weights.iter().cloned().fold(1.0f32, f32::max).ln_1p();
    let attrs = p.volume.0.attributes_slice();
    let d = p.volume.0.channel_count();
    let original = data.maps.landmarks.original_voxel();
    for (l, pos) in shown.points.iter() {
        let l = l as usize;
        let c = match state.point_colour {
            PointColour::Tf => p
                .colours
                .landmark_colours
                .get(l)
                .filter(|_| p.colours.level == shown.level)
                .map_or(egui::Color32::GRAY, |&c| egui_colour(c)),
            PointColour::Weight => {
                ramp(data.weights.get(l).map_or(0.0, |w| w.ln_1p() / weights_max))
            }
            PointColour::Attribute(ch) => ramp(attrs[original[l] as usize * d + ch.min(d - 1)]),
        };
        painter.circle_filled(frame.to_screen(pos), state.point_size, c);
    }
}

/// Pointer interaction with the plot's primary button: select, move and resize widgets, or
/// drag out a new one.
#[allow(clippy::too_many_arguments)]
fn pointer_edits(
    ui: &egui::Ui,
    response: &egui::Response,
    painter: &egui::Painter,
    frame: &PlotFrame,
    handle: Option<egui::Pos2>,
    state: &mut OverlayState,
    send: &mut TfSend,
    shown: &Shown,
) {
    let selected = selection(state, shown);
    let pointer = response.interact_pointer_pos();
    if response.drag_started_by(egui::PointerButton::Primary) {
        if let Some(s) = pointer {
            let at = frame.to_embedding(s);
            match state.tool {
                Tool::Select => {
                    let on_handle = handle.is_some_and(|h| h.distance(s) < 8.0);
                    let hit = if on_handle {
                        selected
                    } else {
                        top_widget_at(shown, at)
                    };
                    state.selected = hit;
                    if let Some(w) = hit.and_then(|e| shown.find(e)) {
                        send.edits.write(EditTf::Checkpoint);
                        state.moving = Some((at, w.widget.clone(), on_handle));
                    }
                }
                Tool::Lasso => state.lasso = vec![at],
                _ => state.drag_start = Some(at),
            }
        }
    }
    if response.dragged_by(egui::PointerButton::Primary) {
        if let Some(s) = pointer {
            drag(painter, frame, s, selected, state, send);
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
        if let Some(shape) = shape.clone().filter(|_| state.brushing) {
            send.brushes.write(Brush(Some(shape)));
        } else if let Some(shape) = shape {
            send.edits.write(EditTf::Add {
                widget: Widget::new(shape, state.colour, state.opacity),
                rehome: !shown.drilled,
            });
            state.selected = None;
        }
    }
    if response.clicked() && state.tool == Tool::Select {
        if let Some(s) = pointer {
            state.selected = top_widget_at(shown, frame.to_embedding(s));
        }
    }
}

fn top_widget_at(shown: &Shown, at: [f32; 2]) -> Option<Entity> {
    shown
        .list
        .iter()
        .rev()
        .find(|(_, w)| w.widget.shape.contains(at))
        .map(|(e, _)| *e)
}

/// One frame of a primary-button drag at screen position `s`.
fn drag(
    painter: &egui::Painter,
    frame: &PlotFrame,
    s: egui::Pos2,
    selected: Option<Entity>,
    state: &mut OverlayState,
    send: &mut TfSend,
) {
    let at = frame.to_embedding(s);
    match state.tool {
        Tool::Select => {
            if let (Some((start, original, resize)), Some(e)) = (state.moving.clone(), selected) {
                let shape = if resize {
                    let (lo, hi) = shape_bounds(&original.shape);
                    let f = [
                        ((at[0] - lo[0]) / (hi[0] - lo[0]).max(1e-6)).max(0.02),
                        ((at[1] - lo[1]) / (hi[1] - lo[1]).max(1e-6)).max(0.02),
                    ];
                    scaled(&original.shape, lo, f)
                } else {
                    moved(&original.shape, [at[0] - start[0], at[1] - start[1]])
                };
                send.edits.write(EditTf::Reshape(e, shape));
            }
        }
        Tool::Lasso => {
            if state
                .lasso
                .last()
                .is_none_or(|q| frame.to_screen(*q).distance(s) > 3.0)
            {
                state.lasso.push(at);
            }
            let pts: Vec<egui::Pos2> = state.lasso.iter().map(|&q| frame.to_screen(q)).collect();
            painter.add(egui::Shape::line(
                pts,
                egui::Stroke::new(1.5, egui::Color32::WHITE),
            ));
        }
        tool => {
            if let Some(shape) = state.drag_start.and_then(|a| dragged_shape(tool, a, at)) {
                let preview = Widget::new(shape, state.colour, state.opacity);
                draw_shape(painter, frame, &preview, true);
            }
        }
    }
}

/// New widgets' colour; the selected widget's colour, opacity, drill-down and deletion; undo,
/// redo and clear.
fn widget_controls(
    ui: &mut egui::Ui,
    state: &mut OverlayState,
    p: &TfView,
    send: &mut TfSend,
    shown: &Shown,
) {
    let level = shown.level;
    ui.horizontal_wrapped(|ui| {
        ui.label("new widget");
        ui.color_edit_button_rgb(&mut state.colour);
        ui.add(egui::Slider::new(&mut state.opacity, 0.0..=1.0).text("opacity"));
    });
    if let Some((e, w)) = selection(state, shown).and_then(|e| shown.find(e).map(|w| (e, w))) {
        let mut c = w.widget.colour;
        let mut o = w.widget.opacity;
        ui.horizontal_wrapped(|ui| {
            ui.label("selected");
            ui.color_edit_button_rgb(&mut c);
            ui.add(egui::Slider::new(&mut o, 0.0..=1.0).text("opacity"));
        });
        if c != w.widget.colour || o != w.widget.opacity {
            send.edits.write(EditTf::Restyle(e, c, o));
        }
        if level >= 2 && !p.drill.busy() && ui.button("drill down into the selection").clicked() {
            let colours = if p.colours.level == level {
                p.colours.landmark_colours.clone()
            } else {
                shown.data.landmark_colours.clone()
            };
            send.drills.write(StartDrill {
                level,
                selected: shown.points.inside(&w.widget.shape),
                colours,
            });
        }
        if ui.button("delete selected widget").clicked() {
            send.edits.write(EditTf::Delete(e));
            state.selected = None;
        }
    }
    ui.horizontal_wrapped(|ui| {
        let (can_undo, can_redo) = p.history.can();
        let undo = ui
            .add_enabled(can_undo, egui::Button::new("undo"))
            .clicked()
            || ui.input(|i| i.modifiers.command && i.key_pressed(egui::Key::Z));
        let redo = ui
            .add_enabled(can_redo, egui::Button::new("redo"))
            .clicked()
            || ui.input(|i| i.modifiers.command && i.key_pressed(egui::Key::Y));
        let clear = ui.button("clear").clicked() && !shown.list.is_empty();
        for (asked, edit) in [
            (undo, EditTf::Undo),
            (redo, EditTf::Redo),
            (clear, EditTf::Clear),
        ] {
            if asked {
                send.edits.write(edit);
                state.selected = None;
            }
        }
    });
}

fn presets(
    ui: &mut egui::Ui,
    state: &mut OverlayState,
    p: &TfView,
    send: &mut TfSend,
    shown: &Shown,
) {
    // Presets record the level and data they were painted on, and warn when loaded elsewhere.
    let dataset = || crate::pipeline::session::dataset_checksum(&p.volume.0);
    ui.horizontal_wrapped(|ui| {
        ui.label("preset");
        ui.text_edit_singleline(&mut state.preset_path);
    });
    ui.horizontal_wrapped(|ui| {
        let path = PathBuf::from(&state.preset_path);
        if ui.button("save").clicked() {
            let tf = TransferFunction::new(shown.current());
            let preset = Preset::new(format!("level {}", shown.level), &tf)
                .painted_on(shown.level, dataset());
            state.message = match preset.save(&path) {
                Ok(()) => format!("saved {}", path.display()),
                Err(e) => format!("cannot save: {e}"),
            };
        }
        if ui.button("load").clicked() {
            state.message = match Preset::load(&path) {
                Ok(preset) => {
                    send.edits.write(EditTf::Load(preset.widgets.clone()));
                    state.selected = None;
                    match preset.origin_warning(shown.level, &dataset()) {
                        Some(w) => {
                            warn!("{}: {w}", path.display());
                            format!("loaded {}; {w}", path.display())
                        }
                        None => format!("loaded {}", path.display()),
                    }
                }
                Err(e) => format!("cannot load: {e}"),
            };
        }
    });
    if !state.message.is_empty() {
        ui.label(state.message.clone());
    }
}

/// `export segmentation`: the shown level's widgets as a label volume and table.
fn segmentation(ui: &mut egui::Ui, state: &mut OverlayState, p: &TfView, shown: &Shown) {
    ui.horizontal_wrapped(|ui| {
        ui.label("segmentation");
        ui.text_edit_singleline(&mut state.segment_path);
    });
    // A drill-down's widgets lie on its own embedding, not the level's.
    let can = !shown.list.is_empty() && !shown.drilled && p.renderer.mode != RenderMode::Channel;
    if ui
        .add_enabled(can, egui::Button::new("export segmentation"))
        .on_disabled_hover_text(
            "needs widgets on the shown level, full or position mode, and no drill-down",
        )
        .clicked()
    {
        let out = PathBuf::from(&state.segment_path);
        state.message = match crate::app::tf::export_segmentation(
            &p.volume.0,
            shown.data,
            shown.current(),
            p.renderer.mode,
            &out,
        ) {
            Ok(m) => m,
            Err(e) => format!("cannot export the segmentation: {e}"),
        };
    }
}

fn profile_of_selection(ui: &mut egui::Ui, state: &mut OverlayState, p: &TfView, shown: &Shown) {
    let Some((e, w)) = selection(state, shown).and_then(|e| shown.find(e).map(|w| (e, w))) else {
        return;
    };
    let level = shown.level;
    let stale = state
        .profile
        .as_ref()
        .is_none_or(|(pe, pw, pl, _, _)| *pe != e || *pw != w.widget || *pl != level);
    if stale {
        let (stats, n) = profile(
            &p.volume.0,
            &shown.points,
            shown.data.embedding.len(),
            &shown.data.maps.max_influence,
            &w.widget,
        );
        state.profile = Some((e, w.widget.clone(), level, stats, n));
    }
    let Some((_, _, _, stats, n)) = &state.profile else {
        return;
    };
    ui.label(format!(
        "profile of the {n} voxels under the selected widget (mean ± sd)"
    ));
    let names = p.volume.0.channel_names();
    for (c, (m, sd)) in stats.iter().enumerate() {
        ui.horizontal_wrapped(|ui| {
            let name = names.get(c).cloned().unwrap_or_else(|| format!("ch {c}"));
            ui.add_sized(
                [70.0, 12.0],
                egui::Label::new(egui::RichText::new(name).small()),
            );
            let (r, painter) = ui.allocate_painter(egui::vec2(160.0, 10.0), egui::Sense::hover());
            let x = |v: f64| r.rect.left() + (v.clamp(0.0, 1.0) as f32) * r.rect.width();
            painter.rect_filled(r.rect, 0.0, egui::Color32::from_gray(30));
            painter.rect_filled(
                egui::Rect::from_x_y_ranges(x(m - sd)..=x(m + sd), r.rect.y_range()),
                0.0,
                egui::Color32::from_rgb(90, 120, 200),
            );
            painter.vline(
                x(*m),
                r.rect.y_range(),
                egui::Stroke::new(2.0, egui::Color32::WHITE),
            );
            ui.label(egui::RichText::new(format!("{m:.2} ± {sd:.2}")).small());
        });
    }
}
