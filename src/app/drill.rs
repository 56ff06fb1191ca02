//! Drill-down in the viewer: the landmarks of the shown view under the selected widget open
//! the landmarks of the level below that they influence ([`crate::dr::drill`]) as a new
//! embedding, built on a background task. The renderer then shows that level with only the
//! drilled landmarks coloured: each starts with the colour carried down from the view above
//! (through original voxels) and can be repainted with widgets on the new embedding. A
//! breadcrumb goes back up, restoring the widgets of the view above; what was painted in the
//! drill-down is carried up with it as colours.

use super::intent::{DrillBack, StartDrill, ViewerSet};
use super::level::{Levels, RendererMode};
use super::tf::{raster_of, set_widgets, widget_list, widget_tf, TfBase, TfColours, TfWidget};
use crate::dr::drill::DrillDown;
use crate::pipeline::PipelineError;
use crate::tf::carry::{carry_colours, carry_edits_up, SourceMap};
use crate::tf::{Rgba, Widget};
use bevy::prelude::*;
use bevy::tasks::{block_on, futures_lite::future, Task};

/// One drill-down view.
#[derive(Debug, Clone)]
pub struct DrillView {
    /// The level it was opened from.
    pub from: usize,
    /// The level whose landmarks it shows.
    pub level: usize,
    /// The landmarks of `from` it was opened on.
    pub selected: Vec<u32>,
    /// Those landmarks (indices in `level`).
    pub landmarks: Vec<u32>,
    /// Their own embedding.
    pub embedding: Vec<[f32; 2]>,
    /// Their colours carried down from the view above.
    pub base: Vec<Rgba>,
    /// The colours of `from`'s landmarks when it was opened (edits made here are carried
    /// back up over them).
    pub above: Vec<Rgba>,
    /// The widgets of the view above, restored on the way back.
    pub saved_widgets: Vec<Widget>,
}

/// A drill-down being computed: its task, the level it starts from, the landmarks selected
/// there and that level's colours.
type PendingDrill = (
    Task<Result<DrillDown, PipelineError>>,
    usize,
    Vec<u32>,
    Vec<Rgba>,
);

/// The drill-down stack (empty: the level's own embedding is shown).
#[derive(Resource, Default)]
pub struct DrillState {
    stack: Vec<DrillView>,
    pending: Option<PendingDrill>,
    /// The last error or note, for the overlay.
    pub message: Option<String>,
}

impl DrillState {
    /// The views, outermost first.
    pub fn stack(&self) -> &[DrillView] {
        &self.stack
    }

    /// The view shown, when drilled down.
    pub fn top(&self) -> Option<&DrillView> {
        self.stack.last()
    }

    /// The breadcrumb: (from, level, landmarks) of every view, outermost first.
    pub fn breadcrumb(&self) -> Vec<(usize, usize, usize)> {
        self.stack
            .iter()
            .map(|v| (v.from, v.level, v.landmarks.len()))
            .collect()
    }

    /// True while a drill-down is being computed.
    pub fn busy(&self) -> bool {
        self.pending.is_some()
    }

    /// Starts drilling down from `selected` landmarks of `level`, whose current colours are
    /// `colours` (one per landmark of `level`).
    fn start(&mut self, levels: &Levels, level: usize, selected: Vec<u32>, colours: Vec<Rgba>) {
        if self.pending.is_some() {
            return;
        }
        if selected.is_empty() {
            self.message = Some("the selected widget covers no landmark".into());
            return;
        }
        match levels.spawn_drill_down(level, selected.clone()) {
            Some(task) => {
                self.message = None;
                self.pending = Some((task, level, selected, colours));
            }
            None => self.message = Some("no hierarchy to drill into".into()),
        }
    }
}

/// Drives drill-downs.
pub struct DrillPlugin;

impl Plugin for DrillPlugin {
    fn build(&self, app: &mut App) {
        app.init_resource::<DrillState>()
            .add_systems(
                Update,
                (start_drills, finish_drill, back)
                    .chain()
                    .in_set(ViewerSet::Levels),
            )
            .add_systems(
                Update,
                colour_drill_view
                    .in_set(ViewerSet::Tf)
                    .after(super::tf::recompute_colours),
            );
    }
}

/// Follows [`StartDrill`]: one drill-down at a time.
fn start_drills(
    mut requests: MessageReader<StartDrill>,
    mut drill: ResMut<DrillState>,
    levels: Res<Levels>,
) {
    for r in requests.read() {
        drill.start(&levels, r.level, r.selected.clone(), r.colours.clone());
    }
}

fn finish_drill(
    mut commands: Commands,
    mut drill: ResMut<DrillState>,
    mut base: ResMut<TfBase>,
    mut renderer: ResMut<RendererMode>,
    mut levels: ResMut<Levels>,
    widgets: Query<(Entity, &TfWidget)>,
) {
    let finished = drill
        .pending
        .as_ref()
        .is_some_and(|(task, ..)| task.is_finished());
    if !finished {
        return;
    }
    let (task, from, selected, colours) = drill.pending.take().expect("checked above");
    let result = block_on(future::poll_once(task)).expect("finished");
    let Some(parent) = levels.get(from) else {
        drill.message = Some(format!("level {from} is not built"));
        return;
    };
    let d = match result {
        Ok(d) => d,
        Err(e) => {
            drill.message = Some(format!(
                "cannot drill down: {}",
                crate::pipeline::error_chain(&e)
            ));
            return;
        }
    };
    let base_colours = match carry_colours(
        &colours,
        SourceMap::Landmarks(&parent.maps.max_influence),
        &d.original_voxel,
    ) {
        Ok(b) => b,
        Err(e) => {
            drill.message = Some(format!("cannot carry the TF down: {e}"));
            return;
        }
    };
    eprintln!(
        "drill-down: {} landmarks of level {} under the selection of level {from}",
        d.landmarks.len(),
        d.level
    );
    let saved_widgets = widget_list(&widgets)
        .into_iter()
        .map(|(_, w)| w.widget)
        .collect();
    set_widgets(&mut commands, widgets.iter().map(|(e, _)| e), &[]);
    drill.stack.push(DrillView {
        from,
        level: d.level,
        selected,
        landmarks: d.landmarks,
        embedding: d.embedding.positions,
        base: base_colours,
        above: colours,
        saved_widgets,
    });
    base.drilled = Some(d.level);
    renderer.level = d.level;
    levels.request_for(renderer.mode, d.level);
}

/// Follows [`DrillBack`]: the view above comes back with its widgets; edits made in the
/// drill-down come with it, as colours of the landmarks above whose voxels they recoloured
/// (the view above's widgets are then part of those colours).
fn back(
    mut commands: Commands,
    mut requests: MessageReader<DrillBack>,
    mut drill: ResMut<DrillState>,
    mut base: ResMut<TfBase>,
    mut renderer: ResMut<RendererMode>,
    levels: Res<Levels>,
    widgets: Query<(Entity, &TfWidget)>,
) {
    if requests.read().count() == 0 {
        return;
    }
    let Some(view) = drill.stack.pop() else {
        return;
    };
    base.drilled = drill.top().map(|v| v.level);
    renderer.level = view.from;
    let entities = widgets.iter().map(|(e, _)| e);
    let edits = widget_tf(&widgets);
    if edits.widgets.is_empty() {
        set_widgets(&mut commands, entities, &view.saved_widgets);
        return;
    }
    match carried_up(&view, &edits, &levels) {
        Ok((colours, changed)) => {
            eprintln!(
                "back up: {changed} landmarks of level {} take the colours painted in the \
                 drill-down",
                view.from
            );
            match drill.stack.last_mut().filter(|v| v.level == view.from) {
                // Back into another drill-down: its carried-down colours take the edits.
                Some(parent) => {
                    for (b, &l) in parent.base.iter_mut().zip(&parent.landmarks) {
                        *b = colours[l as usize];
                    }
                }
                None => {
                    base.carried.insert(view.from, colours);
                    base.home = Some(view.from);
                }
            }
            set_widgets(&mut commands, entities, &[]);
        }
        Err(e) => {
            drill.message = Some(format!("cannot carry the drill-down's edits up: {e}"));
            set_widgets(&mut commands, entities, &view.saved_widgets);
        }
    }
}

/// The colours of `view.from`'s landmarks with `edits` (painted on the drill-down `view`)
/// carried up, and how many changed.
fn carried_up(
    view: &DrillView,
    edits: &crate::tf::TransferFunction,
    levels: &Levels,
) -> Result<(Vec<Rgba>, usize), String> {
    let (Some(finer), Some(above)) = (levels.get(view.level), levels.get(view.from)) else {
        return Err("a level of the drill-down is not built".into());
    };
    let n = finer.embedding.len();
    let (mut colours, mut edited) = (vec![[0.0; 4]; n], vec![false; n]);
    for (&l, &p) in view.landmarks.iter().zip(&view.embedding) {
        if let Some(w) = edits.top_widget(p) {
            colours[l as usize] = w.rgba();
            edited[l as usize] = true;
        }
    }
    carry_edits_up(
        &view.above,
        &colours,
        &edited,
        &finer.maps.max_influence,
        above.maps.landmarks.original_voxel(),
    )
    .map_err(|e| e.to_string())
}

/// Colours the shown drill-down view after the TF plugin's colours (which know nothing of
/// drill-downs): whenever those, the stack or the widgets change.
fn colour_drill_view(
    renderer: Res<RendererMode>,
    levels: Res<Levels>,
    drill: Res<DrillState>,
    widgets: Query<(Entity, &TfWidget)>,
    mut colours: ResMut<TfColours>,
) {
    let level = renderer.level;
    let Some(view) = drill.top().filter(|v| v.level == level) else {
        return;
    };
    if !colours.is_changed() && !drill.is_changed() {
        return;
    }
    let Some(data) = levels.get(level) else {
        return;
    };
    let tf = widget_tf(&widgets);
    let c = drill_colours(view, data.embedding.len(), &tf);
    colours.raster = Some(raster_of(&data, &c));
    colours.landmark_colours = c;
    colours.level = level;
}

/// The colours of `level`'s landmarks in drill-down `view`: the drilled landmarks take the
/// top widget's colour at their drill position, or their carried-down colour; the others are
/// transparent.
pub fn drill_colours(
    view: &DrillView,
    landmarks: usize,
    tf: &crate::tf::TransferFunction,
) -> Vec<Rgba> {
    let mut out = vec![[0.0; 4]; landmarks];
    for ((&l, &p), &b) in view.landmarks.iter().zip(&view.embedding).zip(&view.base) {
        if let Some(o) = out.get_mut(l as usize) {
            *o = tf.top_widget(p).map_or(b, Widget::rgba);
        }
    }
    out
}

/// The points the overlay's scatter plot shows: the level's landmarks at their embedding
/// positions, or a drill-down's landmarks at theirs.
pub struct ShownPoints<'a> {
    /// Landmark ids of the level (`None`: point i is landmark i).
    ids: Option<&'a [u32]>,
    /// Their positions.
    pub points: &'a [[f32; 2]],
}

impl ShownPoints<'_> {
    /// (landmark id, position) of every point.
    pub fn iter(&self) -> impl Iterator<Item = (u32, [f32; 2])> + '_ {
        self.points
            .iter()
            .enumerate()
            .map(|(i, &p)| (self.ids.map_or(i as u32, |ids| ids[i]), p))
    }

    /// The landmarks whose point lies in `shape`.
    pub fn inside(&self, shape: &crate::tf::Shape) -> Vec<u32> {
        self.iter()
            .filter(|(_, p)| shape.contains(*p))
            .map(|(l, _)| l)
            .collect()
    }
}

/// The points shown for `level`: the top drill-down's when it is of this level, else the
/// level's own embedding.
pub fn shown_points<'a>(
    drill: &'a DrillState,
    level: usize,
    level_embedding: &'a [[f32; 2]],
) -> ShownPoints<'a> {
    match drill.top() {
        Some(v) if v.level == level => ShownPoints {
            ids: Some(&v.landmarks),
            points: &v.embedding,
        },
        _ => ShownPoints {
            ids: None,
            points: level_embedding,
        },
    }
}
