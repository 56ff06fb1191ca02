//! The comparison panel: which levels and modes go into the grid, and where it is written.

use super::{panel_height, OverlayState};
use crate::app::compare::ComparisonRequest;
use crate::app::intent::{OverlayVisible, RecordComparison};
use crate::app::level::{Levels, RenderMode};
use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy_egui::{egui, EguiContexts};
use std::path::PathBuf;

/// What the comparison panel reads and sends.
#[derive(SystemParam)]
pub struct ComparePanel<'w> {
    levels: Res<'w, Levels>,
    compare: Res<'w, ComparisonRequest>,
    record: MessageWriter<'w, RecordComparison>,
}

/// Draws the comparison panel.
pub fn compare_panel(
    mut contexts: EguiContexts,
    visible: Res<OverlayVisible>,
    mut state: ResMut<OverlayState>,
    mut p: ComparePanel,
) -> Result {
    if !visible.0 || p.levels.count() == 0 {
        return Ok(());
    }
    let ctx = contexts.ctx_mut()?;
    // Pinned to the bottom left, below the view panel, clear of the volume's middle.
    egui::Window::new("comparison grid")
        .anchor(egui::Align2::LEFT_BOTTOM, [8.0, -8.0])
        .max_height(panel_height(ctx))
        .default_width(360.0)
        .default_open(false)
        .show(ctx, |ui| {
            ui.label("the same view, each level × mode");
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
            if p.compare.running() {
                ui.horizontal(|ui| {
                    ui.spinner();
                    ui.label(p.compare.progress());
                });
            } else if ui.button("record comparison").clicked() {
                let count = p.levels.count();
                let levels: Vec<usize> = state
                    .compare_levels
                    .split(',')
                    .filter_map(|s| s.trim().parse().ok())
                    .filter(|&l| l >= 1 && l <= count)
                    .collect();
                let mut modes = Vec::new();
                if state.compare_full {
                    modes.push(RenderMode::Full);
                }
                if state.compare_position {
                    modes.push(RenderMode::Position);
                }
                p.record.write(RecordComparison {
                    levels,
                    modes,
                    out: PathBuf::from(&state.compare_out),
                });
            }
            if let Some(m) = p.compare.last_message() {
                ui.label(m);
            }
        });
    Ok(())
}
