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

use super::intent::{EditTf, ViewerSet};
use super::level::{Levels, RendererMode};
use crate::pipeline::PreparedLevel;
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

/// The colours the renderer shows, for `level`; Bevy's change detection tells the material
/// when they change.
#[derive(Resource, Debug, Clone, Default)]
pub struct TfColours {
    /// The level they belong to (0: none yet).
    pub level: usize,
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
    /// The level a drill-down view shows, while one is open: its widgets are painted on the
    /// drill-down's own embedding and never move the home.
    pub drilled: Option<usize>,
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
                false
            }
            Some(_) => {
                if shown.level == level {
                    self.carried.insert(level, shown.landmark_colours.clone());
                }
                self.home = Some(level);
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

/// The transfer function of the widgets, in stacking order.
pub fn widget_tf(widgets: &Query<(Entity, &TfWidget)>) -> TransferFunction {
    TransferFunction::new(
        widget_list(widgets)
            .into_iter()
            .map(|(_, w)| w.widget)
            .collect(),
    )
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
            .add_systems(
                Update,
                (apply_tf_edits, recompute_colours)
                    .chain()
                    .in_set(ViewerSet::Tf),
            );
    }
}

/// Applies [`EditTf`] messages to the widgets of the shown level, keeping the undo history.
fn apply_tf_edits(
    mut commands: Commands,
    mut edits: MessageReader<EditTf>,
    renderer: Res<RendererMode>,
    mut widgets: Query<(Entity, &mut TfWidget)>,
    mut history: ResMut<TfHistory>,
    mut base: ResMut<TfBase>,
    colours: Res<TfColours>,
) {
    let level = renderer.level;
    for edit in edits.read() {
        let mut list: Vec<(Entity, TfWidget)> =
            widgets.iter().map(|(e, w)| (e, w.clone())).collect();
        list.sort_by_key(|(e, w)| (w.order, *e));
        let entities: Vec<Entity> = list.iter().map(|(e, _)| *e).collect();
        // Widgets of another home level are not this level's: an edit here starts afresh.
        let shown_here = base.home.is_none_or(|h| h == level) || base.drilled == Some(level);
        let current: Vec<Widget> = if shown_here {
            list.into_iter().map(|(_, w)| w.widget).collect()
        } else {
            Vec::new()
        };
        let replace = match edit {
            EditTf::Add { widget, rehome } => {
                let mut next = if *rehome && base.rehome(level, &colours) {
                    Vec::new()
                } else {
                    current.clone()
                };
                next.push(widget.clone());
                history.push(level, current);
                Some(next)
            }
            EditTf::Load(loaded) => {
                history.push(level, current);
                base.rehome(level, &colours);
                Some(loaded.clone())
            }
            EditTf::Clear => (!current.is_empty()).then(|| {
                history.push(level, current);
                Vec::new()
            }),
            EditTf::Undo => history.undo(level, current),
            EditTf::Redo => history.redo(level, current),
            EditTf::Checkpoint => {
                history.push(level, current);
                None
            }
            EditTf::Delete(e) => {
                history.push(level, current);
                if let Ok(mut entity) = commands.get_entity(*e) {
                    entity.despawn();
                }
                None
            }
            EditTf::Reshape(e, shape) => {
                if let Ok((_, mut w)) = widgets.get_mut(*e) {
                    w.widget.shape = shape.clone();
                }
                None
            }
            EditTf::Restyle(e, colour, opacity) => {
                if let Ok((_, mut w)) = widgets.get_mut(*e) {
                    w.widget.colour = *colour;
                    w.widget.opacity = *opacity;
                }
                None
            }
        };
        if let Some(next) = replace {
            set_widgets(&mut commands, entities, &next);
        }
    }
}

/// The position-mode raster of per-landmark `colours` on `data`'s embedding (the level's own
/// raster if it cannot be made).
pub fn raster_of(data: &PreparedLevel, colours: &[Rgba]) -> TfRaster {
    LabelTf::raster(&data.embedding, colours, data.raster.width)
        .unwrap_or_else(|_| data.raster.clone())
}

/// The home level's per-landmark colours: its widgets over its base.
fn home_colours(
    data: &PreparedLevel,
    base: &TfBase,
    level: usize,
    tf: &TransferFunction,
) -> Vec<Rgba> {
    let base_colours = base.carried.get(&level).unwrap_or(&data.landmark_colours);
    tf.colours_over(&data.embedding, base_colours)
}

/// The home level's raster: its widgets painted over its base raster.
fn home_raster(
    data: &PreparedLevel,
    base: &TfBase,
    level: usize,
    tf: &TransferFunction,
) -> TfRaster {
    match base.carried.get(&level) {
        Some(c) => tf.raster_over(&raster_of(data, c)),
        None => tf.raster_over(&data.raster),
    }
}

/// Recomputes [`TfColours`] for the shown level when its widgets, the base or the level
/// change. A drill-down view's colours are the drill-down plugin's, computed after these.
pub fn recompute_colours(
    renderer: Res<RendererMode>,
    levels: Res<Levels>,
    base: Res<TfBase>,
    mut colours: ResMut<TfColours>,
    widgets: Query<(Entity, &TfWidget)>,
    changed: Query<(), Changed<TfWidget>>,
    mut removed: RemovedComponents<TfWidget>,
) {
    let level = renderer.level;
    let Some(data) = levels.get(level) else {
        return;
    };
    let widget_change = !changed.is_empty() || removed.read().count() > 0;
    if colours.level == level && !widget_change && !base.is_changed() && colours.raster.is_some() {
        return;
    }
    let tf = widget_tf(&widgets);
    let home = base.home.unwrap_or(level);
    let (landmark_colours, raster) = if home == level {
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
    colours.landmark_colours = landmark_colours;
    colours.raster = Some(raster);
    colours.level = level;
}

/// Writes the segmentation of `widgets` on level `level` (its data `data`) by `mode`'s rule to
/// `out`, with the table beside it (the overlay's `export segmentation` and the script's
/// `segment`); returns what was written, or why nothing was. The table gives normalised values:
/// the viewer holds only the normalised data (`hsne-volume export --segmentation` gives them in
/// the data's units).
pub fn export_segmentation(
    volume: &crate::volume::Volume,
    data: &crate::pipeline::PreparedLevel,
    widgets: Vec<Widget>,
    mode: super::level::RenderMode,
    out: &std::path::Path,
) -> Result<String, String> {
    use crate::pipeline::segment::{table_path, write, SegmentInput, SegmentMode};
    let mode = match mode {
        super::level::RenderMode::Full => SegmentMode::Full,
        super::level::RenderMode::Position => SegmentMode::Position,
        super::level::RenderMode::Channel => {
            return Err("segmentation follows full-data or 2D-position mode: pick one".into())
        }
    };
    let tf = TransferFunction::new(widgets);
    let input = SegmentInput {
        volume,
        raw: None,
        maps: &data.maps,
        embedding: &data.embedding,
        tf: &tf,
        mode,
    };
    let stats = write(&input, out).map_err(|e| crate::pipeline::error_chain(&e))?;
    let covered: usize = stats.iter().skip(1).map(|s| s.voxels).sum();
    Ok(format!(
        "wrote {} and {} ({covered} of {} voxels under {} widgets)",
        out.display(),
        table_path(out).display(),
        volume.voxel_count(),
        tf.widgets.len()
    ))
}
