//! Scripted sessions (`hsne-volume view --script "…"`): the steps a person takes, for tests
//! and demos. Steps are separated by `;`; each waits until the previous one's level is built
//! and shown and any comparison has finished.
//!
//! - `level L` — show level L;
//! - `mode full|position|channel` — switch the renderer;
//! - `widget rectangle|ellipse|lasso [FX,FY [R,G,B]]` — add a widget on the shown level's
//!   embedding (centred at fractions FX, FY of its bounding box, a tenth of its extent each
//!   way, when given; otherwise on the most common visible colour's landmarks, as large as it
//!   can be without covering a landmark of another colour), magenta (or R,G,B) at opacity 0.8
//!   (`widget KIND R,G,B` colours one placed by the second rule; `widget KIND FX,FY R,G,B S`
//!   makes it S of the box each way instead of a tenth);
//! - `brush rectangle|ellipse|lasso [FX,FY]` — brush that shape on the shown embedding (placed
//!   as `widget` places it): its landmarks' voxels are highlighted in 3D; `brush off`;
//! - `pick PX,PY` — pick what the window shows at physical pixel PX,PY (as a click does);
//! - `camera YAW,PITCH` — turn the orbit camera (degrees);
//! - `save-session FILE.json` — save the session (as the view panel's `save session`);
//! - `drill` — drill down into the landmarks under the top widget; `back` — back up;
//! - `clip X0:X1,Y0:Y1,Z0:Z1` — show only the voxels of this box (as `--clip`); `clip off`;
//! - `segment OUT.nii.gz` — export the shown level's widgets as a segmentation by the shown
//!   mode's rule, with `OUT.csv` beside it (the overlay's `export segmentation`);
//! - `compare LEVELS MODES OUT.png` — record a comparison grid (e.g. `compare 1,2
//!   full,position grid.png`);
//! - `draft on|off` — draw coarse frames all the time (the view panel's `draft`, at
//!   `--coarse-step` times the step), or only while the camera moves;
//! - `screenshot OUT.png` — save the window;
//! - `wait N` — let N frames pass;
//! - `exit` — quit.

use super::compare::ComparisonRequest;
use super::drill::{shown_points, DrillState};
use super::intent::{
    Brush, DrillBack, EditTf, PickAt, RecordComparison, SaveSession, SetLevel, SetMode, StartDrill,
    ViewerSet,
};
use super::level::{Levels, RenderMode, RendererMode};
use super::material::{MarchSettings, ShownRenderer};
use super::tf::{widget_list, TfColours, TfWidget};
use super::volume::LoadedVolume;
use crate::render::cpu::ClipBox;
use crate::tf::{Bounds, Rgba, Shape, Widget};
use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy::render::view::screenshot::{save_to_disk, Screenshot};
use std::path::PathBuf;

/// One scripted step.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Show a level.
    Level(usize),
    /// Switch the renderer.
    Mode(RenderMode),
    /// Add a widget of this kind, optionally centred at these fractions of the embedding's
    /// bounding box (with this half extent, as a fraction of the box; a tenth when not given),
    /// in this colour (magenta when not given).
    Widget(String, Option<[f32; 2]>, Option<[f32; 3]>, Option<f32>),
    /// Brush a shape of this kind (`None`: clear the brush), placed as [`Step::Widget`].
    Brush(Option<(String, Option<[f32; 2]>)>),
    /// Pick at a window pixel.
    Pick([f32; 2]),
    /// Save the session.
    SaveSession(PathBuf),
    /// Turn the orbit camera to yaw, pitch (degrees).
    Camera([f32; 2]),
    /// Drill down into the landmarks under the top widget.
    Drill,
    /// Go back up from a drill-down.
    Back,
    /// Export the segmentation of the shown level's widgets.
    Segment(PathBuf),
    /// Draft frames on or off.
    Draft(bool),
    /// Set the clip box (`None`: the whole volume); open ends are the grid's edges.
    Clip(Option<crate::volume::region::CropSpec>),
    /// Record a comparison grid.
    Compare(Vec<usize>, Vec<RenderMode>, PathBuf),
    /// Save the window.
    Screenshot(PathBuf),
    /// Let frames pass.
    Wait(u32),
    /// Quit.
    Exit,
}

fn parse_mode(s: &str) -> Result<RenderMode, String> {
    match s {
        "full" => Ok(RenderMode::Full),
        "position" => Ok(RenderMode::Position),
        "channel" => Ok(RenderMode::Channel),
        other => Err(format!("unknown mode `{other}` (full, position, channel)")),
    }
}

/// Parses a script (see the module documentation).
pub fn parse(script: &str) -> Result<Vec<Step>, String> {
    script
        .split(';')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            let words: Vec<&str> = s.split_whitespace().collect();
            let arg = |i: usize| {
                words
                    .get(i)
                    .copied()
                    .ok_or_else(|| format!("`{s}`: missing argument {i}"))
            };
            Ok(match words[0] {
                "level" => Step::Level(arg(1)?.parse().map_err(|e| format!("`{s}`: {e}"))?),
                "mode" => Step::Mode(parse_mode(arg(1)?)?),
                "widget" => {
                    // `widget KIND R,G,B` colours a widget placed by the rule of no FX,FY.
                    let rgb_only = words.get(2).is_some_and(|w| w.matches(',').count() == 2);
                    let mut words = words.clone();
                    if rgb_only {
                        words.insert(2, "");
                    }
                    let (k, at) = scripted_kind(s, &words)?;
                    let colour = match words.get(3) {
                        Some(c) => Some(
                            crate::pipeline::options::parse_floats::<3>(c)
                                .map_err(|e| format!("`{s}`: {e}"))?,
                        ),
                        None => None,
                    };
                    let half = match words.get(4) {
                        Some(h) => Some(
                            h.parse::<f32>()
                                .ok()
                                .filter(|h| h.is_finite() && *h > 0.0)
                                .ok_or_else(|| format!("`{s}`: `{h}` is not a positive size"))?,
                        ),
                        None => None,
                    };
                    Step::Widget(k, at, colour, half)
                }
                "brush" if words.get(1) == Some(&"off") => Step::Brush(None),
                "brush" => Step::Brush(Some(scripted_kind(s, &words)?)),
                "save-session" => Step::SaveSession(PathBuf::from(arg(1)?)),
                "camera" => Step::Camera(
                    crate::pipeline::options::parse_floats::<2>(arg(1)?)
                        .map_err(|e| format!("`{s}`: {e}"))?,
                ),
                "pick" => Step::Pick(
                    crate::pipeline::options::parse_floats::<2>(arg(1)?)
                        .map_err(|e| format!("`{s}`: {e}"))?,
                ),
                "compare" => Step::Compare(
                    arg(1)?
                        .split(',')
                        .map(|l| l.parse().map_err(|e| format!("`{s}`: {e}")))
                        .collect::<Result<_, _>>()?,
                    arg(2)?
                        .split(',')
                        .map(parse_mode)
                        .collect::<Result<_, _>>()?,
                    PathBuf::from(arg(3)?),
                ),
                "screenshot" => Step::Screenshot(PathBuf::from(arg(1)?)),
                "segment" => Step::Segment(PathBuf::from(arg(1)?)),
                "wait" => Step::Wait(arg(1)?.parse().map_err(|e| format!("`{s}`: {e}"))?),
                "exit" => Step::Exit,
                "drill" => Step::Drill,
                "clip" => Step::Clip(match arg(1)? {
                    "off" => None,
                    spec => Some(
                        crate::volume::region::parse_crop(spec)
                            .map_err(|e| format!("`{s}`: {e}"))?,
                    ),
                }),
                "back" => Step::Back,
                "draft" => Step::Draft(match arg(1)? {
                    "on" => true,
                    "off" => false,
                    w => return Err(format!("`{s}`: `{w}` is not on or off")),
                }),
                other => return Err(format!("unknown script step `{other}`")),
            })
        })
        .collect()
}

/// The shape kind and optional placement of a `widget` or `brush` step.
fn scripted_kind(step: &str, words: &[&str]) -> Result<(String, Option<[f32; 2]>), String> {
    let kind = match words.get(1).copied() {
        Some(k @ ("rectangle" | "ellipse" | "lasso")) => k.to_string(),
        Some(k) => {
            return Err(format!(
                "`{step}`: unknown shape `{k}` (rectangle, ellipse, lasso)"
            ))
        }
        None => return Err(format!("`{step}`: missing argument 1")),
    };
    let at = match words.get(2).filter(|w| !w.is_empty()) {
        Some(at) => Some(
            crate::pipeline::options::parse_floats::<2>(at)
                .map_err(|e| format!("`{step}`: {e}"))?,
        ),
        None => None,
    };
    Ok((kind, at))
}

/// Runs a parsed script.
pub struct ScriptPlugin {
    /// The steps.
    pub steps: Vec<Step>,
}

#[derive(Resource)]
struct Script {
    steps: Vec<Step>,
    next: usize,
    frames: u32,
    wait: u32,
}

impl Plugin for ScriptPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(Script {
            steps: self.steps.clone(),
            next: 0,
            frames: 0,
            wait: FRAMES_BETWEEN_STEPS,
        })
        .add_systems(Update, run_script.in_set(ViewerSet::Input));
    }
}

/// Frames between steps (the first frames compile pipelines).
const FRAMES_BETWEEN_STEPS: u32 = 3;

/// What a script step reads and sends: the same messages the overlay sends.
#[derive(SystemParam)]
struct Intents<'w> {
    levels: MessageWriter<'w, SetLevel>,
    modes: MessageWriter<'w, SetMode>,
    edits: MessageWriter<'w, EditTf>,
    drills: MessageWriter<'w, StartDrill>,
    backs: MessageWriter<'w, DrillBack>,
    comparisons: MessageWriter<'w, RecordComparison>,
    picks: MessageWriter<'w, PickAt>,
    brushes: MessageWriter<'w, Brush>,
    sessions: MessageWriter<'w, SaveSession>,
    exit: MessageWriter<'w, AppExit>,
}

/// The state a script waits on and reads.
#[derive(SystemParam)]
struct Session<'w, 's> {
    renderer: Res<'w, RendererMode>,
    levels: Res<'w, Levels>,
    shown: Res<'w, ShownRenderer>,
    compare: Res<'w, ComparisonRequest>,
    colours: Res<'w, TfColours>,
    drill: Res<'w, DrillState>,
    restore: Res<'w, super::session::SessionRestore>,
    refinement: ResMut<'w, super::refine::Refinement>,
    widgets: Query<'w, 's, (Entity, &'static TfWidget)>,
}

impl Session<'_, '_> {
    /// Nothing is being built, drilled or recorded, and the asked-for picture is shown at the
    /// full step.
    fn settled(&self) -> bool {
        self.refinement.settled()
            && !self.levels.busy()
            && !self.drill.busy()
            && !self.restore.busy()
            && !self.compare.running()
            && (self.renderer.mode == RenderMode::Channel || self.shown.0 == Some(*self.renderer))
    }

    /// The failure that ends a scripted session, if one happened.
    fn failure(&self) -> Option<String> {
        if let Some(m) = self.compare.last_message() {
            if m.starts_with("comparison failed") {
                return Some(m);
            }
        }
        self.drill.message.as_ref().map(|m| format!("script: {m}"))
    }
}

fn run_script(
    mut commands: Commands,
    mut script: ResMut<Script>,
    mut session: Session,
    mut send: Intents,
    (mut march, volume): (ResMut<MarchSettings>, Res<LoadedVolume>),
    mut cameras: Query<&mut bevy_panorbit_camera::PanOrbitCamera>,
) {
    script.frames += 1;
    if !session.settled() || script.frames < script.wait {
        return;
    }
    let Some(step) = script.steps.get(script.next).cloned() else {
        return;
    };
    if let Some(m) = session.failure() {
        error!("{m}");
        send.exit.write(AppExit::error());
        return;
    }
    info!("script step: {step:?}");
    let wait = match step {
        Step::Wait(n) => n,
        _ => FRAMES_BETWEEN_STEPS,
    };
    let level = session.renderer.level;
    match step {
        Step::Level(l) => {
            send.levels.write(SetLevel(l));
        }
        Step::Mode(m) => {
            send.modes.write(SetMode(m));
        }
        Step::Widget(kind, at, colour, half) => {
            let Some(data) = session.levels.get(level) else {
                error!("script: no level shown to paint a widget on");
                send.exit.write(AppExit::error());
                return;
            };
            let Some(shape) = shown_shape(&session, &data, &kind, at, half) else {
                return;
            };
            // As the overlay does: painting in a drill-down never moves the TF's home.
            let drilled = session.drill.top().is_some_and(|v| v.level == level);
            send.edits.write(EditTf::Add {
                widget: Widget::new(shape, colour.unwrap_or([1.0, 0.0, 1.0]), 0.8),
                rehome: !drilled,
            });
        }
        Step::Brush(None) => {
            send.brushes.write(Brush(None));
        }
        Step::Brush(Some((kind, at))) => {
            let Some(data) = session.levels.get(level) else {
                error!("script: no level shown to brush on");
                send.exit.write(AppExit::error());
                return;
            };
            send.brushes
                .write(Brush(shown_shape(&session, &data, &kind, at, None)));
        }
        Step::Pick([x, y]) => {
            send.picks.write(PickAt(Vec2::new(x, y)));
        }
        Step::SaveSession(path) => {
            send.sessions.write(SaveSession(path));
        }
        Step::Camera([yaw, pitch]) => {
            for mut c in &mut cameras {
                (c.yaw, c.target_yaw) = (Some(yaw.to_radians()), yaw.to_radians());
                (c.pitch, c.target_pitch) = (Some(pitch.to_radians()), pitch.to_radians());
                c.force_update = true;
            }
        }
        Step::Drill => {
            let Some(data) = session.levels.get(level) else {
                return;
            };
            let Some((_, top)) = widget_list(&session.widgets).pop() else {
                error!("script: `drill` needs a widget");
                send.exit.write(AppExit::error());
                return;
            };
            let selected =
                shown_points(&session.drill, level, &data.embedding).inside(&top.widget.shape);
            let colours = if session.colours.level == level {
                session.colours.landmark_colours.clone()
            } else {
                data.landmark_colours.clone()
            };
            send.drills.write(StartDrill {
                level,
                selected,
                colours,
            });
        }
        Step::Back => {
            send.backs.write(DrillBack);
        }
        Step::Segment(out) => match segment_step(&session, &volume, &out) {
            Ok(m) => info!("script: {m}"),
            Err(e) => {
                error!("script: {e}");
                send.exit.write(AppExit::error());
                return;
            }
        },
        Step::Clip(spec) => {
            match spec
                .map(|spec| ClipBox::resolve(&spec, volume.0.dims()))
                .transpose()
            {
                Ok(clip) => march.clip = clip,
                Err(e) => {
                    error!("script: {e}");
                    send.exit.write(AppExit::error());
                    return;
                }
            }
        }
        Step::Compare(levels, modes, out) => {
            send.comparisons
                .write(RecordComparison { levels, modes, out });
        }
        Step::Screenshot(path) => {
            commands
                .spawn(Screenshot::primary_window())
                .observe(save_to_disk(path));
        }
        Step::Draft(on) => session.refinement.draft = on,
        Step::Wait(_) => {}
        Step::Exit => {
            send.exit.write(AppExit::Success);
        }
    }
    script.next += 1;
    script.frames = 0;
    script.wait = wait;
}

/// `segment OUT`: the shown level's widgets as a segmentation by the shown mode's rule.
fn segment_step(
    session: &Session,
    volume: &LoadedVolume,
    out: &std::path::Path,
) -> Result<String, String> {
    let level = session.renderer.level;
    let drilled = session.drill.top().is_some_and(|v| v.level == level);
    match session.levels.get(level) {
        _ if drilled => Err("`segment` works on a level, not inside a drill-down".into()),
        None => Err("no level shown".into()),
        Some(data) => super::tf::export_segmentation(
            &volume.0,
            &data,
            widget_list(&session.widgets)
                .into_iter()
                .map(|(_, w)| w.widget)
                .collect(),
            session.renderer.mode,
            out,
        ),
    }
}

/// The shape of a scripted `widget` or `brush` step on the points the TF panel shows (the
/// level's embedding, or the drill-down's).
fn shown_shape(
    session: &Session,
    data: &crate::pipeline::PreparedLevel,
    kind: &str,
    at: Option<[f32; 2]>,
    half: Option<f32>,
) -> Option<Shape> {
    let level = session.renderer.level;
    let shown = shown_points(&session.drill, level, &data.embedding);
    let here = session.colours.level == level;
    let (points, colours): (Vec<[f32; 2]>, Vec<Rgba>) = shown
        .iter()
        .map(|(l, p)| {
            let c = session.colours.landmark_colours.get(l as usize);
            (p, c.copied().filter(|_| here).unwrap_or([0.0; 4]))
        })
        .unzip();
    scripted_shape(kind, at, half, &points, here.then_some(colours.as_slice()))
}

/// The shape of a scripted `widget KIND [FX,FY]` step on `embedding` (see the module
/// documentation); `colours` are the landmarks' shown colours, when known.
fn scripted_shape(
    kind: &str,
    at: Option<[f32; 2]>,
    half: Option<f32>,
    embedding: &[[f32; 2]],
    colours: Option<&[Rgba]>,
) -> Option<Shape> {
    let b = Bounds::of_points(embedding).ok()?;
    // Centred on the most common visible colour's landmarks (the member nearest their
    // coordinate-wise median), so that the widget recolours something visible: the middle of
    // an embedding's box is often empty, and the largest class is often the transparent
    // background.
    let key = |l: usize| {
        colours
            .and_then(|c| c.get(l))
            .filter(|c| c[3] > 0.0)
            .map(|c| c.map(f32::to_bits))
    };
    let mut counts: std::collections::BTreeMap<[u32; 4], usize> = Default::default();
    for l in 0..embedding.len() {
        if let Some(k) = key(l) {
            *counts.entry(k).or_default() += 1;
        }
    }
    let common = counts
        .iter()
        .max_by_key(|(k, n)| (**n, **k))
        .map(|(k, _)| *k);
    let mut pts: Vec<[f32; 2]> = (0..embedding.len())
        .filter(|&l| common.is_some() && key(l) == common)
        .map(|l| embedding[l])
        .collect();
    if pts.is_empty() {
        pts = embedding.to_vec();
    }
    let [w, h] = b.size();
    let (c, rx, ry) = match at {
        Some(f) => (
            [b.min[0] + f[0] * w, b.min[1] + f[1] * h],
            w * half.unwrap_or(0.1),
            h * half.unwrap_or(0.1),
        ),
        None => {
            // The member farthest from every landmark of another colour, and a circle that
            // reaches no such landmark: the widget recolours that class only.
            let others: Vec<[f32; 2]> = (0..embedding.len())
                .filter(|&l| common.is_none() || key(l) != common)
                .map(|l| embedding[l])
                .collect();
            let clearance = |p: &[f32; 2]| {
                others
                    .iter()
                    .map(|q| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
                    .fold(f32::INFINITY, f32::min)
                    .sqrt()
            };
            let (c, r) = pts
                .iter()
                .map(|p| (*p, clearance(p)))
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap_or(([0.0; 2], 0.0));
            let r = if r > 0.0 && r.is_finite() {
                (0.9 * r).min(w.max(h) / 10.0)
            } else {
                w.max(h) / 10.0
            };
            // A rectangle inscribed in the circle.
            let r = if kind == "ellipse" {
                r
            } else {
                r / std::f32::consts::SQRT_2
            };
            (c, r, r)
        }
    };
    Some(match kind {
        "rectangle" => Shape::Rectangle {
            min: [c[0] - rx, c[1] - ry],
            max: [c[0] + rx, c[1] + ry],
        },
        "ellipse" => Shape::Ellipse {
            centre: c,
            radii: [rx, ry],
            rotation_degrees: 0.0,
        },
        _ => Shape::Lasso {
            points: vec![
                [c[0] - rx, c[1] - ry],
                [c[0] + rx, c[1] - ry],
                [c[0], c[1] + ry],
            ],
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripts_parse_and_bad_steps_are_named() {
        let s = parse(
            "level 2; widget rectangle; mode position; compare 1,2 full,position g.png; exit",
        )
        .unwrap();
        assert_eq!(s.len(), 5);
        assert_eq!(s[0], Step::Level(2));
        assert_eq!(
            s[3],
            Step::Compare(
                vec![1, 2],
                vec![RenderMode::Full, RenderMode::Position],
                "g.png".into()
            )
        );
        assert!(parse("fly away").unwrap_err().contains("fly"));
        assert!(parse("mode sideways").is_err());
        assert!(parse("level").is_err());
        assert_eq!(
            parse("clip 2:10,,5:; clip off").unwrap(),
            vec![
                Step::Clip(Some([(Some(2), Some(10)), (None, None), (Some(5), None)])),
                Step::Clip(None)
            ]
        );
        assert!(parse("clip").is_err());
        assert_eq!(
            parse("brush ellipse 0.2,0.8; brush off; pick 10,20").unwrap(),
            vec![
                Step::Brush(Some(("ellipse".into(), Some([0.2, 0.8])))),
                Step::Brush(None),
                Step::Pick([10.0, 20.0])
            ]
        );
        assert!(parse("brush star").unwrap_err().contains("star"));
        assert_eq!(
            parse("draft on; draft off").unwrap(),
            vec![Step::Draft(true), Step::Draft(false)]
        );
        assert!(parse("draft maybe").unwrap_err().contains("maybe"));
        assert_eq!(
            parse("widget rectangle 0.5,0.5 0,1,0 0.6").unwrap(),
            vec![Step::Widget(
                "rectangle".into(),
                Some([0.5, 0.5]),
                Some([0.0, 1.0, 0.0]),
                Some(0.6)
            )]
        );
        assert!(parse("widget rectangle 0.5,0.5 0,1,0 -1").is_err());
        assert_eq!(
            parse("widget ellipse 0,1,0; widget lasso 0.5,0.5 1,1,0").unwrap(),
            vec![
                Step::Widget("ellipse".into(), None, Some([0.0, 1.0, 0.0]), None),
                Step::Widget(
                    "lasso".into(),
                    Some([0.5, 0.5]),
                    Some([1.0, 1.0, 0.0]),
                    None
                )
            ]
        );
        assert!(parse("pick 3").is_err());
        assert!(parse("clip sideways")
            .unwrap_err()
            .contains("clip sideways"));
    }
}
