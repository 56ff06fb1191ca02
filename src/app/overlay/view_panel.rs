//! The view panel: renderer mode, level, the GPU's NN search settings, the ray step, early
//! termination and clip box, and what the frame costs.

use super::compare_panel::{compare_section, ComparePanel};
use super::OverlayState;
use crate::app::agreement::SearchAgreement;
use crate::app::intent::{OverlayVisible, SaveSession, SetLevel, SetMode};
use crate::app::level::{LevelState, Levels, RenderMode, RendererMode};
use crate::app::material::{ExactSets, FullSearch, MarchSettings, NnSettings, ShownRenderer};
use crate::app::refine::Refinement;
use crate::app::session::SessionRestore;
use crate::app::volume::LoadedVolume;
use crate::render::cpu::ClipBox;
use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy_egui::{egui, EguiContexts};

/// What the view panel reads and sends.
#[derive(SystemParam)]
pub struct ViewPanel<'w> {
    renderer: Res<'w, RendererMode>,
    levels: Res<'w, Levels>,
    shown: Res<'w, ShownRenderer>,
    march: ResMut<'w, MarchSettings>,
    volume: Res<'w, LoadedVolume>,
    nn: ResMut<'w, NnSettings>,
    search: ResMut<'w, FullSearch>,
    exact_sets: Res<'w, ExactSets>,
    agreement: Res<'w, SearchAgreement>,
    time: Res<'w, Time<Real>>,
    modes: MessageWriter<'w, SetMode>,
    level_requests: MessageWriter<'w, SetLevel>,
    sessions: MessageWriter<'w, SaveSession>,
    restore: Res<'w, SessionRestore>,
    refinement: ResMut<'w, Refinement>,
}

/// Draws the view panel.
pub fn view_panel(
    mut contexts: EguiContexts,
    visible: Res<OverlayVisible>,
    mut state: ResMut<OverlayState>,
    mut p: ViewPanel,
    mut compare: ComparePanel,
) -> Result {
    let dt = p.time.delta_secs_f64() * 1e3;
    state.frame_ms = if state.frame_ms == 0.0 {
        dt
    } else {
        0.9 * state.frame_ms + 0.1 * dt
    };
    if !visible.0 {
        state.view_left = 0.0;
        return Ok(());
    }
    let ctx = contexts.ctx_mut()?;
    let mut root = super::root_ui(ctx, "view panel");
    let panel = egui::Panel::left("view panel")
        .resizable(true)
        .default_size(260.0)
        .min_size(200.0)
        .max_size(340.0)
        .show(&mut root, |ui| {
            egui::ScrollArea::vertical()
                .auto_shrink([false, false])
                .show(ui, |ui| {
                    ui.heading("hsne-volume");
                    mode_and_level(ui, &mut p);
                    build_progress(ui, &p.levels);
                    march_settings(ui, &mut p.march);
                    draft(ui, &mut p.refinement);
                    clip_box(ui, &mut p.march, p.volume.0.dims());
                    ui.label(format!(
                        "frame {:.1} ms  ·  showing {}",
                        state.frame_ms,
                        match p.shown.0 {
                            Some(r) if r.mode != RenderMode::Channel =>
                                format!("{:?}, level {}", r.mode, r.level),
                            Some(r) => format!("{:?}", r.mode),
                            None => "nothing yet".into(),
                        }
                    ));
                    ui.label(
                    "camera: drag orbit, right-drag pan, wheel zoom; R reset, 1–3 saved views; \
                     click the volume to pick a voxel",
                );
                    ui.separator();
                    session_row(ui, &mut state, &mut p);
                    compare_section(ui, &mut state, &mut compare);
                });
        });
    state.view_left = panel.response.rect.right();
    Ok(())
}

/// File → save session: everything set here, to reopen with `--session FILE`.
fn session_row(ui: &mut egui::Ui, state: &mut OverlayState, p: &mut ViewPanel) {
    ui.horizontal_wrapped(|ui| {
        ui.label("session");
        ui.text_edit_singleline(&mut state.session_path);
        if ui.button("save session").clicked() {
            p.sessions
                .write(SaveSession(std::path::PathBuf::from(&state.session_path)));
        }
    });
    if p.restore.busy() {
        ui.horizontal_wrapped(|ui| {
            ui.spinner();
            ui.label("restoring the session…");
        });
    }
    if let Some(m) = &p.restore.message {
        ui.label(m);
    }
}

/// What the background build is doing, with a bar when its stage counts its work.
fn build_progress(ui: &mut egui::Ui, levels: &Levels) {
    let Some(s) = levels.progress() else {
        return;
    };
    ui.label(format!("{} ({:.0} s)", s.name, s.seconds));
    if let Some(f) = s.fraction {
        ui.add(egui::ProgressBar::new(f).show_percentage());
    }
}

fn mode_and_level(ui: &mut egui::Ui, p: &mut ViewPanel) {
    ui.horizontal_wrapped(|ui| {
        ui.label("mode");
        let mut mode = p.renderer.mode;
        ui.selectable_value(&mut mode, RenderMode::Channel, "channel");
        if p.levels.count() > 0 {
            ui.selectable_value(&mut mode, RenderMode::Full, "full data");
            ui.selectable_value(&mut mode, RenderMode::Position, "2D position");
        }
        if mode != p.renderer.mode {
            p.modes.write(SetMode(mode));
        }
    });
    if p.levels.count() == 0 {
        return;
    }
    ui.horizontal_wrapped(|ui| {
        ui.label("level");
        let mut l = p.renderer.level;
        egui::ComboBox::from_id_salt("level")
            .selected_text(format!("{l}"))
            .show_ui(ui, |ui| {
                for i in 1..=p.levels.count() {
                    ui.selectable_value(&mut l, i, format!("level {i}"));
                }
            });
        if l != p.renderer.level {
            // The level starts building at once; the old picture stays meanwhile.
            p.level_requests.write(SetLevel(l));
        }
        // Full-data mode waits for the level's full maps, 2D-position mode only for its chain.
        match p.levels.state_for(p.renderer.mode, p.renderer.level) {
            LevelState::Ready => {
                let n = p
                    .levels
                    .get(p.renderer.level)
                    .map_or(0, |d| d.embedding.len());
                ui.label(format!("{n} landmarks"));
            }
            LevelState::Building(s) => {
                // No spinner: it would redraw the window every frame, taking a core from the
                // build on a software renderer (the text is refreshed once a second).
                ui.label(format!("⏳ building the level… {s:.0} s"));
            }
            LevelState::Failed(e) => {
                ui.colored_label(egui::Color32::LIGHT_RED, e);
            }
            LevelState::Absent => {}
        }
    });
    let mut exact = *p.search != FullSearch::Cell;
    ui.checkbox(&mut exact, "exact search (cell-exact sets)")
        .on_hover_text(
            "every sample scans its cell's candidate set, which holds its exact nearest landmark; \
         the sets of every cell are built once per level and kept in the cache (seconds on \
         small volumes, hours at millions of voxels; refused within seconds when they cannot \
         fit in memory), and cells whose sets show nothing under the TF are skipped",
        );
    if exact != (*p.search != FullSearch::Cell) {
        *p.search = if exact {
            FullSearch::CellExact { skip_empty: true }
        } else {
            FullSearch::Cell
        };
    }
    if exact {
        ui.label("every full-data sample gets its exact nearest landmark");
        if let Some(s) = p.exact_sets.progress() {
            ui.label(format!("{} ({:.0} s)", s.name, s.seconds));
            if let Some(f) = s.fraction {
                ui.add(egui::ProgressBar::new(f).show_percentage());
            }
        }
        ui.label("(exact and hnsw backends: `hsne-volume render` / `compare`)");
        return;
    }
    ui.horizontal_wrapped(|ui| {
        ui.label("NN search (GPU: cell)");
        let mut cell = p.nn.0;
        let mut beam = cell.beam as u32;
        ui.add(egui::Slider::new(&mut beam, 1..=16).text("list"));
        cell.beam = beam as usize;
        ui.checkbox(&mut cell.uniform_shortcut, "uniform cells")
            .on_hover_text("answer cells whose corners share one landmark without a search");
        ui.checkbox(&mut cell.ray_candidate, "previous sample")
            .on_hover_text("start from the previous sample's landmark on the ray");
        if cell != p.nn.0 {
            p.nn.0 = cell;
        }
    });
    // What the setting costs, measured on this view by the search's CPU twin.
    let (level, a) = (p.renderer.level, &p.agreement);
    match (a.for_setting(level, p.nn.0), &a.error) {
        (Some(m), _) => ui.label(format!(
            "agrees with exact search on {:.2} % of {} samples (CPU twin, this view)",
            100.0 * m.agreement,
            m.samples
        )),
        _ if p.renderer.mode != RenderMode::Full => {
            ui.label("(agreement: shown in full-data mode)")
        }
        (None, Some(e)) if a.running.is_none() => {
            ui.colored_label(egui::Color32::LIGHT_RED, format!("agreement: {e}"))
        }
        _ => ui.label("measuring the agreement with exact search…"),
    };
    ui.label("(exact and hnsw backends: `hsne-volume render` / `compare`)");
}

fn march_settings(ui: &mut egui::Ui, march: &mut ResMut<MarchSettings>) {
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
}

/// Draft frames: coarse all the time, not only while the camera moves.
fn draft(ui: &mut egui::Ui, refinement: &mut ResMut<Refinement>) {
    if refinement.coarse_factor <= 1.0 {
        return;
    }
    let mut on = refinement.draft;
    ui.checkbox(
        &mut on,
        format!("draft (×{} step)", refinement.coarse_factor),
    )
    .on_hover_text("coarse frames all the time; otherwise only while the camera moves");
    if on != refinement.draft {
        refinement.draft = on;
    }
}

/// The clip box: a switch and, per axis, the first and one-past-last voxel shown.
fn clip_box(ui: &mut egui::Ui, march: &mut ResMut<MarchSettings>, dims: [usize; 3]) {
    let mut on = march.clip.is_some();
    ui.checkbox(&mut on, "clip box (voxels)");
    let mut clip = march.clip.unwrap_or(ClipBox::whole(dims));
    if on {
        for (a, name) in ["x", "y", "z"].into_iter().enumerate() {
            // One slider per line: two side by side do not fit the panel.
            ui.add(
                egui::Slider::new(&mut clip.lo[a], 0..=dims[a] - 1).text(format!("{name} from")),
            );
            ui.add(egui::Slider::new(&mut clip.hi[a], 1..=dims[a]).text(format!("{name} to")));
            // The box keeps at least one voxel per axis: the bound not being dragged yields.
            if clip.lo[a] >= clip.hi[a] {
                if march.clip.is_some_and(|c| c.lo[a] != clip.lo[a]) {
                    clip.hi[a] = clip.lo[a] + 1;
                } else {
                    clip.lo[a] = clip.hi[a] - 1;
                }
            }
        }
    }
    let new = on.then_some(clip);
    if new != march.clip {
        march.clip = new;
    }
}
