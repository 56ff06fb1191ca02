//! The comparison panel: which levels and modes go into the grid, and where it is written.

use super::OverlayState;
use crate::app::compare::ComparisonRequest;
use crate::app::intent::RecordComparison;
use crate::app::level::{Levels, RenderMode};
use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy_egui::egui;
use std::path::PathBuf;

/// What the comparison panel reads and sends.
#[derive(SystemParam)]
pub struct ComparePanel<'w> {
    levels: Res<'w, Levels>,
    compare: Res<'w, ComparisonRequest>,
    record: MessageWriter<'w, RecordComparison>,
}

/// Draws the comparison section of the left panel (collapsed at first).
pub fn compare_section(ui: &mut egui::Ui, state: &mut OverlayState, p: &mut ComparePanel) {
    if p.levels.count() == 0 {
        return;
    }
    egui::CollapsingHeader::new("comparison grid")
        .default_open(false)
        .show(ui, |ui| {
            ui.label("the same view, each level × mode");
            ui.horizontal_wrapped(|ui| {
                ui.label("levels");
                ui.text_edit_singleline(&mut state.compare_levels);
            });
            ui.horizontal_wrapped(|ui| {
                ui.checkbox(&mut state.compare_full, "full data");
                ui.checkbox(&mut state.compare_position, "2D position");
            });
            ui.horizontal_wrapped(|ui| {
                ui.label("out");
                ui.text_edit_singleline(&mut state.compare_out);
            });
            if p.compare.running() {
                ui.horizontal_wrapped(|ui| {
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
}
