//! The transfer function as ECS state: widgets are entities ([`TfWidget`]: shape, colour,
//! opacity, stacking order) painted on one level's embedding, the TF's *home* level, over a
//! base colouring (the labels TF on labelled data, or colours carried from another level).
//! Whenever a widget, the base or the shown level changes, [`TfColours`] is recomputed for the
//! shown level: one RGBA per landmark (full mode) and the raster (position mode); the material
//! uploads only that.
//!
//! Other levels show the TF carried from the home level (METHOD.md section 5): each of their
//! landmarks takes the colour its own voxel has under the home level's TF, through the home
//! level's max-influence map. Painting on another level makes it the new home: its carried
//! colours become its base and the old widgets (in the old embedding's coordinates) move to
//! the undo history.

use super::level::{LevelData, Levels, RendererMode};
use crate::tf::carry::{carry_colours, SourceMap};
use crate::tf::labels::LabelTf;
use crate::tf::{Rgba, TfRaster, TransferFunction, Widget};
use bevy::prelude::*;
use std::collections::HashMap;

/// One TF widget on the shown level's embedding; higher `order` lies on top.
#[derive(Component, Debug, Clone, PartialEq)]
pub struct TfWidget {
    /// Shape, colour and opacity.
    pub widget: Widget,
    /// Stacking order.
    pub order: u32,
}

/// The colours the renderer shows, for `level`; `generation` grows with every change.
#[derive(Resource, Debug, Clone, Default)]
pub struct TfColours {
    /// The level they belong to (0: none yet).
    pub level: usize,
    /// Bumped on every recomputation.
    pub generation: u64,
    /// One straight RGBA per landmark.
    pub landmark_colours: Vec<Rgba>,
    /// The position-mode raster.
    pub raster: Option<TfRaster>,
}

/// The TF's home level and the base colouring under its widgets.
#[derive(Resource, Debug, Clone, Default)]
pub struct TfBase {
    /// The level the widgets are painted on (`None`: no TF painted yet; every level shows its
    /// own labels colours).
    pub home: Option<usize>,
    /// Level → per-landmark base RGBA carried from another level.
    pub carried: HashMap<usize, Vec<Rgba>>,
    /// Bumped on every change.
    pub generation: u64,
}

impl TfBase {
    /// Makes `level` the home before painting on it: when the TF lives on another level, the
    /// colours `level` shows now (`shown`, carried) become its base. True when the old
    /// widgets must be cleared.
    pub fn rehome(&mut self, level: usize, shown: &TfColours) -> bool {
        match self.home {
            Some(h) if h == level => false,
            None => {
                self.home = Some(level);
                self.generation += 1;
                false
            }
            Some(_) => {
                if shown.level == level {
                    self.carried.insert(level, shown.landmark_colours.clone());
                }
                self.home = Some(level);
                self.generation += 1;
                true
            }
        }
    }
}

/// Undo/redo of the widget list.
#[derive(Resource, Debug, Clone, Default)]
pub struct TfHistory {
    undo: Vec<(usize, Vec<Widget>)>,
    redo: Vec<(usize, Vec<Widget>)>,
}

impl TfHistory {
    /// Remembers `widgets` (on `level`) before a change.
    pub fn push(&mut self, level: usize, widgets: Vec<Widget>) {
        self.undo.push((level, widgets));
        self.redo.clear();
    }

    /// The state to restore on undo, given the current one.
    pub fn undo(&mut self, level: usize, current: Vec<Widget>) -> Option<Vec<Widget>> {
        let (l, w) = self.undo.pop()?;
        if l != level {
            // The history of another level: widgets there used other coordinates.
            self.undo.clear();
            return None;
        }
        self.redo.push((level, current));
        Some(w)
    }

    /// The state to restore on redo, given the current one.
    pub fn redo(&mut self, level: usize, current: Vec<Widget>) -> Option<Vec<Widget>> {
        let (l, w) = self.redo.pop()?;
        if l != level {
            self.redo.clear();
            return None;
        }
        self.undo.push((level, current));
        Some(w)
    }

    /// Whether undo / redo have something.
    pub fn can(&self) -> (bool, bool) {
        (!self.undo.is_empty(), !self.redo.is_empty())
    }
}

/// The widgets in stacking order.
pub fn widget_list(widgets: &Query<(Entity, &TfWidget)>) -> Vec<(Entity, TfWidget)> {
    let mut list: Vec<(Entity, TfWidget)> = widgets.iter().map(|(e, w)| (e, w.clone())).collect();
    list.sort_by_key(|(e, w)| (w.order, *e));
    list
}

/// Replaces the widget entities `existing` with `widgets` (in that order).
pub fn set_widgets(
    commands: &mut Commands,
    existing: impl IntoIterator<Item = Entity>,
    widgets: &[Widget],
) {
    for e in existing {
        commands.entity(e).despawn();
    }
    for (i, w) in widgets.iter().enumerate() {
        commands.spawn(TfWidget {
            widget: w.clone(),
            order: i as u32,
        });
    }
}

/// Owns the TF state and recomputes [`TfColours`].
pub struct TfPlugin;

impl Plugin for TfPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<TfColours>()
            .init_resource::<TfBase>()
            .init_resource::<TfHistory>()
            .add_systems(Update, recompute_colours);
    }
}

/// The position-mode raster of per-landmark `colours` on `data`'s embedding (the level's own
/// raster if it cannot be made).
fn raster_of(data: &LevelData, colours: &[Rgba]) -> TfRaster {
    LabelTf::raster(&data.embedding, colours, data.raster.width)
        .unwrap_or_else(|_| data.raster.clone())
}

/// The home level's per-landmark colours: its widgets over its base.
fn home_colours(data: &LevelData, base: &TfBase, level: usize, tf: &TransferFunction) -> Vec<Rgba> {
    let base_colours = base.carried.get(&level).unwrap_or(&data.landmark_colours);
    tf.colours_over(&data.embedding, base_colours)
}

/// The home level's raster: its widgets painted over its base raster.
fn home_raster(data: &LevelData, base: &TfBase, level: usize, tf: &TransferFunction) -> TfRaster {
    match base.carried.get(&level) {
        Some(c) => tf.raster_over(&raster_of(data, c)),
        None => tf.raster_over(&data.raster),
    }
}

#[allow(clippy::too_many_arguments)]
fn recompute_colours(
    renderer: Res<RendererMode>,
    levels: Res<Levels>,
    base: Res<TfBase>,
    mut colours: ResMut<TfColours>,
    widgets: Query<(Entity, &TfWidget)>,
    changed: Query<(), Changed<TfWidget>>,
    mut removed: RemovedComponents<TfWidget>,
    drill: Res<super::drill::DrillState>,
    mut seen_base: Local<(u64, u64)>,
) {
    let level = renderer.level;
    let Some(data) = levels.get(level) else {
        return;
    };
    let widget_change = !changed.is_empty() || removed.read().count() > 0;
    let base_change = (base.generation, drill.generation) != *seen_base;
    if colours.level == level && !widget_change && !base_change && colours.generation > 0 {
        return;
    }
    let tf = TransferFunction::new(
        widget_list(&widgets)
            .into_iter()
            .map(|(_, w)| w.widget)
            .collect(),
    );
    let home = base.home.unwrap_or(level);
    let drilled = drill.top().filter(|v| v.level == level);
    let (landmark_colours, raster) = if let Some(view) = drilled {
        let c = super::drill::drill_colours(view, data.embedding.len(), &tf);
        let raster = raster_of(&data, &c);
        (c, raster)
    } else if home == level {
        (
            home_colours(&data, &base, level, &tf),
            home_raster(&data, &base, level, &tf),
        )
    } else {
        let Some(home_data) = levels.get(home) else {
            return;
        };
        match carry_colours(
            &home_colours(&home_data, &base, home, &tf),
            SourceMap::Landmarks(&home_data.maps.max_influence),
            data.maps.landmarks.original_voxel(),
        ) {
            Ok(c) => {
                let raster = raster_of(&data, &c);
                (c, raster)
            }
            Err(e) => {
                error!("cannot carry the TF from level {home} to level {level}: {e}");
                return;
            }
        }
    };
    *seen_base = (base.generation, drill.generation);
    colours.landmark_colours = landmark_colours;
    colours.raster = Some(raster);
    colours.level = level;
    colours.generation += 1;
}
