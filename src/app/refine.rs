//! Progressive refinement: while the camera moves, and while a level builds behind the channel
//! preview, the GPU marches at a coarser step, so that frames stay quick (on a software
//! renderer such as lavapipe a full 600×700 frame costs ~0.3 s of both cores, which a
//! hierarchy build needs); the full-step frame follows once the camera has been still for
//! [`STILL_AFTER`]. Screenshots (capture, script, comparisons) wait for that frame, so no
//! comparison ever sees a transient coarse one. A person may also ask for coarse frames all
//! the time (draft, for slow machines), which screenshots then show.
//!
//! The factor multiplies the step in the shader (`params.march.z`), which also corrects each
//! colour's opacity for the longer step, `α' = 1 − (1 − α)^factor`, the same rule as the
//! colour tables' own correction; at factor 1 the shader takes the exact full-step path.

use super::intent::ViewerSet;
use super::level::{Levels, RenderMode, RendererMode};
use super::material::VolumeMaterial;
use bevy::prelude::*;
use std::time::{Duration, Instant};

/// How long the camera must be still before the full-step frame is drawn.
pub const STILL_AFTER: Duration = Duration::from_millis(250);

/// Frames drawn at the full step before a screenshot may be taken: the frame whose update
/// restored the factor may already be in flight with the old one.
const FULL_FRAMES_BEFORE_SHOTS: u32 = 2;

/// The state of progressive refinement.
#[derive(Resource, Debug, Clone)]
pub struct Refinement {
    /// Step factor of coarse frames; 1 turns refinement off.
    pub coarse_factor: f32,
    /// Coarse frames all the time, by the person's choice.
    pub draft: bool,
    /// When the camera last moved.
    last_motion: Option<Instant>,
    /// The camera's last seen placement.
    last_camera: Option<GlobalTransform>,
    /// Why frames are coarse for a while now (`None`: they are drawn as asked).
    coarse: Option<Coarse>,
    /// Frames drawn since the step factor last changed.
    steady_frames: u32,
}

/// Why a frame is drawn at the coarse step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Coarse {
    /// The camera moved within [`STILL_AFTER`].
    Moving,
    /// A level builds behind the channel preview: the build needs the cores.
    Building,
}

impl Refinement {
    /// Refinement with coarse frames at `coarse_factor` times the step (1: never coarse).
    pub fn new(coarse_factor: f32) -> Self {
        Self {
            coarse_factor,
            draft: false,
            last_motion: None,
            last_camera: None,
            coarse: None,
            steady_frames: FULL_FRAMES_BEFORE_SHOTS,
        }
    }

    /// Whether the frames drawn now are the ones asked for (full step, or coarse in draft),
    /// steady long enough to be recorded.
    pub fn settled(&self) -> bool {
        self.coarse.is_none() && self.steady_frames >= FULL_FRAMES_BEFORE_SHOTS
    }

    /// The step factor the shader uses now.
    pub fn factor(&self) -> f32 {
        if self.coarse.is_some() || self.draft {
            self.coarse_factor.max(1.0)
        } else {
            1.0
        }
    }

    /// Why frames are coarse now, given the camera's latest motion, whether a level builds
    /// behind the preview, and the time.
    fn decide(&self, building_behind_preview: bool, now: Instant) -> Option<Coarse> {
        if self.coarse_factor <= 1.0 {
            return None;
        }
        let moving = self
            .last_motion
            .is_some_and(|t| now.saturating_duration_since(t) < STILL_AFTER);
        if moving {
            Some(Coarse::Moving)
        } else if building_behind_preview {
            Some(Coarse::Building)
        } else {
            None
        }
    }
}

/// Marches coarsely while the camera moves or a level builds behind the preview.
pub struct RefinePlugin {
    /// Step factor of coarse frames (1: off).
    pub coarse_factor: f32,
}

impl Plugin for RefinePlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(Refinement::new(self.coarse_factor))
            .add_systems(Update, refine_step.in_set(ViewerSet::Upload));
    }
}

fn refine_step(
    mut refinement: ResMut<Refinement>,
    cameras: Query<&GlobalTransform, With<Camera3d>>,
    levels: Res<Levels>,
    renderer: Res<RendererMode>,
    mut materials: ResMut<Assets<VolumeMaterial>>,
) {
    let now = Instant::now();
    // Compared by value: the orbit controller may write the transform every frame.
    if let Some(&camera) = cameras.iter().next() {
        if refinement.last_camera.is_some_and(|c| c != camera) {
            refinement.last_motion = Some(now);
        }
        refinement.last_camera = Some(camera);
    }
    let building = levels.busy() && renderer.mode == RenderMode::Channel;
    let coarse = refinement.decide(building, now);
    let before = refinement.factor();
    if coarse != refinement.coarse {
        match coarse {
            Some(Coarse::Moving) => debug!(
                "camera moving: marching at {}× the step until it stops",
                refinement.coarse_factor
            ),
            Some(Coarse::Building) if refinement.coarse.is_none() => info!(
                "a level builds: the preview marches at {}× the step meanwhile",
                refinement.coarse_factor
            ),
            _ => debug!("refinement: {coarse:?}"),
        }
        refinement.coarse = coarse;
    }
    let factor = refinement.factor();
    refinement.steady_frames = if factor == before {
        refinement.steady_frames.saturating_add(1)
    } else {
        0
    };
    // Read first: a mutable access marks the material changed and re-uploads its uniform.
    let stale: Vec<AssetId<VolumeMaterial>> = materials
        .iter()
        .filter(|(_, m)| m.params.march.z.max(1.0) != factor)
        .map(|(id, _)| id)
        .collect();
    for id in stale {
        if let Some(mut m) = materials.get_mut(id) {
            m.params.march.z = factor;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_coarse_while_moving_or_building_and_full_once_still() {
        let t0 = Instant::now();
        let mut r = Refinement::new(4.0);
        assert!(r.settled());
        assert_eq!(r.decide(false, t0), None);
        assert_eq!(r.decide(true, t0), Some(Coarse::Building));
        r.last_motion = Some(t0);
        assert_eq!(r.decide(false, t0), Some(Coarse::Moving));
        assert_eq!(r.decide(true, t0 + STILL_AFTER / 2), Some(Coarse::Moving));
        assert_eq!(r.decide(false, t0 + STILL_AFTER), None);
        assert_eq!(r.decide(true, t0 + STILL_AFTER), Some(Coarse::Building));
        r.coarse = Some(Coarse::Moving);
        assert_eq!(r.factor(), 4.0);
        assert!(!r.settled());
        r.coarse = None;
        assert_eq!(r.factor(), 1.0);
        r.draft = true;
        assert_eq!(r.factor(), 4.0);
        assert!(r.settled(), "a draft is what was asked for");
    }

    #[test]
    fn a_factor_of_one_never_coarsens() {
        let t0 = Instant::now();
        let mut r = Refinement::new(1.0);
        r.last_motion = Some(t0);
        assert_eq!(r.decide(true, t0), None);
        assert_eq!(r.factor(), 1.0);
        r.draft = true;
        assert_eq!(r.factor(), 1.0);
    }
}
