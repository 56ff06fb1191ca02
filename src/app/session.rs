//! Sessions in the viewer ([`crate::pipeline::session`]): `save session` in the view panel (and
//! the script step `save-session FILE`) writes everything the person set; `--session FILE`
//! restores it at start. The drill-down stack is restored by replaying its selections, one
//! drill-down at a time, each once its level is built; scripts wait until that is done.

use super::camera::CameraSetup;
use super::drill::DrillState;
use super::intent::{SaveSession, StartDrill, ViewerSet};
use super::level::{Levels, RenderMode, RendererMode};
use super::material::{MarchSettings, NnSettings};
use super::tf::{set_widgets, widget_list, TfBase, TfColours, TfWidget};
use super::volume::{DisplayedChannel, LoadedVolume};
use crate::pipeline::session::{
    CarriedColours, DatasetId, OrbitCamera, Session, SessionDrill, SessionTf, SESSION_VERSION,
};
use bevy::ecs::system::SystemParam;
use bevy::prelude::*;
use bevy_panorbit_camera::PanOrbitCamera;

/// Restores a session at start and saves sessions on request.
pub struct SessionPlugin {
    /// The session to restore (`--session`).
    pub restore: Option<Session>,
}

/// The session being restored and how far it got.
#[derive(Resource, Default)]
pub struct SessionRestore {
    session: Option<Session>,
    /// Drill-downs replayed so far.
    drilled: usize,
    /// The widgets of the next drill-down's view above are in place.
    widgets_ready: bool,
    /// Frames to let pass before the next step (colours are recomputed a frame after widgets
    /// change).
    wait: u32,
    /// The last note for the overlay (a warning about other data, a save).
    pub message: Option<String>,
}

impl SessionRestore {
    /// True until the whole session is restored.
    pub fn busy(&self) -> bool {
        self.session.is_some()
    }
}

impl Plugin for SessionPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(SessionRestore {
            session: self.restore.clone(),
            ..default()
        })
        .add_systems(PostStartup, start_restoring)
        .add_systems(
            Update,
            (replay_drill_downs.in_set(ViewerSet::Input), save_sessions),
        );
    }
}

/// The viewer state a session reads and writes.
#[derive(SystemParam)]
struct ViewerState<'w, 's> {
    renderer: ResMut<'w, RendererMode>,
    levels: ResMut<'w, Levels>,
    march: ResMut<'w, MarchSettings>,
    nn: ResMut<'w, NnSettings>,
    channel: ResMut<'w, DisplayedChannel>,
    base: ResMut<'w, TfBase>,
    volume: Res<'w, LoadedVolume>,
    drill: Res<'w, DrillState>,
    colours: Res<'w, TfColours>,
    widgets: Query<'w, 's, (Entity, &'static TfWidget)>,
    cameras: Query<'w, 's, &'static mut PanOrbitCamera>,
}

fn mode_name(mode: RenderMode) -> &'static str {
    match mode {
        RenderMode::Channel => "channel",
        RenderMode::Full => "full",
        RenderMode::Position => "position",
    }
}

fn mode_of(name: &str) -> RenderMode {
    match name {
        "full" => RenderMode::Full,
        "position" => RenderMode::Position,
        _ => RenderMode::Channel,
    }
}

/// Applies everything but the drill-downs, and starts the first level.
fn start_restoring(
    mut commands: Commands,
    mut restore: ResMut<SessionRestore>,
    mut v: ViewerState,
) {
    let Some(s) = restore.session.clone() else {
        return;
    };
    if let Some(w) = s.dataset_warning(&v.volume.0) {
        warn!("{w}");
        restore.message = Some(w);
    }
    let count = v.levels.count();
    let level = |l: usize| l.clamp(1, count.max(1));
    // Drill-downs open from their levels: the first one's comes first.
    let first = level(s.drill.first().map_or(s.level, |d| d.from));
    *v.renderer = RendererMode {
        mode: mode_of(&s.mode),
        level: first,
    };
    if count > 0 {
        v.levels.request_for(v.renderer.mode, first);
        // Colours are carried from the TF's home level: it must be built too.
        if let Some(home) = s.tf.home.filter(|&h| (1..=count).contains(&h)) {
            v.levels.request(home);
        }
    }
    v.march.step = s.step;
    v.march.early_termination = s.early_termination;
    v.march.clip = s.clip.filter(|c| c.check(v.volume.0.dims()).is_ok());
    v.nn.0 = s.search;
    v.channel.0 = s.channel.min(v.volume.0.channel_count() - 1);
    if let Some(c) = s.camera {
        for mut cam in &mut v.cameras {
            cam.focus = Vec3::from(c.focus);
            cam.target_focus = cam.focus;
            (cam.yaw, cam.target_yaw) = (Some(c.yaw), c.yaw);
            (cam.pitch, cam.target_pitch) = (Some(c.pitch), c.pitch);
            (cam.radius, cam.target_radius) = (Some(c.radius), c.radius);
            cam.force_update = true;
        }
    }
    v.base.home = s.tf.home;
    v.base.carried =
        s.tf.carried
            .iter()
            .map(|c| (c.level, c.colours.clone()))
            .collect();
    let widgets = s.drill.first().map_or(&s.tf.widgets, |d| &d.widgets_above);
    set_widgets(&mut commands, v.widgets.iter().map(|(e, _)| e), widgets);
    restore.widgets_ready = true;
    restore.wait = 3;
    info!("session: restoring {} drill-downs", s.drill.len());
}

/// Replays the drill-down stack, then shows the session's own widgets.
fn replay_drill_downs(
    mut commands: Commands,
    mut restore: ResMut<SessionRestore>,
    v: ViewerState,
    mut drills: MessageWriter<StartDrill>,
) {
    let Some(s) = restore.session.clone() else {
        return;
    };
    let level = v.renderer.level;
    let settled = !v.levels.busy() && !v.drill.busy() && v.levels.get(level).is_some();
    if restore.wait > 0 || !settled {
        restore.wait = restore.wait.saturating_sub(u32::from(settled));
        return;
    }
    let done = restore.drilled;
    if v.drill.stack().len() < done {
        // A drill-down failed (its message is in the overlay): stop replaying.
        warn!("session: drill-down {done} could not be restored");
        restore.session = None;
        return;
    }
    match s.drill.get(done) {
        Some(d) if !restore.widgets_ready => {
            // The view above as it was when this drill-down was opened: its colours are what
            // the drill-down carries.
            set_widgets(
                &mut commands,
                v.widgets.iter().map(|(e, _)| e),
                &d.widgets_above,
            );
            restore.widgets_ready = true;
            restore.wait = 2;
        }
        Some(d) if d.from != level => {
            warn!(
                "session: drill-down {} opens from level {}, but level {level} is shown",
                done + 1,
                d.from
            );
            restore.session = None;
        }
        Some(d) if v.colours.level == level => {
            drills.write(StartDrill {
                level,
                selected: d.selected.clone(),
                colours: v.colours.landmark_colours.clone(),
            });
            restore.drilled += 1;
            restore.widgets_ready = false;
            restore.wait = 2;
        }
        Some(_) => {}
        None => {
            if done > 0 {
                set_widgets(
                    &mut commands,
                    v.widgets.iter().map(|(e, _)| e),
                    &s.tf.widgets,
                );
            }
            info!("session: restored");
            restore.session = None;
        }
    }
}

/// What a saved session holds of the viewer now.
fn current_session(v: &ViewerState, setup: &CameraSetup) -> Session {
    let camera = setup.orbit.is_none().then(|| {
        v.cameras.iter().next().map(|c| OrbitCamera {
            focus: c.target_focus.into(),
            yaw: c.target_yaw,
            pitch: c.target_pitch,
            radius: c.target_radius,
        })
    });
    let stack = v.drill.stack();
    let drill = stack
        .iter()
        .map(|d| SessionDrill {
            from: d.from,
            selected: d.selected.clone(),
            widgets_above: d.saved_widgets.clone(),
        })
        .collect();
    Session {
        version: SESSION_VERSION,
        dataset: DatasetId::of(&v.volume.0),
        mode: mode_name(v.renderer.mode).into(),
        level: stack.first().map_or(v.renderer.level, |d| d.from),
        channel: v.channel.0,
        camera: camera.flatten(),
        tf: SessionTf {
            home: v.base.home,
            widgets: widget_list(&v.widgets)
                .into_iter()
                .map(|(_, w)| w.widget)
                .collect(),
            carried: {
                let mut c: Vec<CarriedColours> = v
                    .base
                    .carried
                    .iter()
                    .map(|(&level, colours)| CarriedColours {
                        level,
                        colours: colours.clone(),
                    })
                    .collect();
                c.sort_by_key(|c| c.level);
                c
            },
        },
        drill,
        clip: v.march.clip,
        step: v.march.step,
        early_termination: v.march.early_termination,
        search: v.nn.0,
    }
}

/// Follows [`SaveSession`].
fn save_sessions(
    mut requests: MessageReader<SaveSession>,
    mut restore: ResMut<SessionRestore>,
    setup: Res<CameraSetup>,
    v: ViewerState,
) {
    for SaveSession(path) in requests.read() {
        let note = match current_session(&v, &setup).save(path) {
            Ok(()) => {
                info!("session saved to {}", path.display());
                format!("saved {}", path.display())
            }
            Err(e) => {
                error!("cannot save the session: {e}");
                format!("cannot save the session: {e}")
            }
        };
        restore.message = Some(note);
    }
}
