//! Screenshot at a given frame, then exit: how tests and scripts see what the viewer draws.
//!
//! It also logs the mean frame time from frame 4 to the screenshot frame (the first frames
//! compile pipelines and upload data), which is how the GPU renderer is timed on lavapipe.

use super::level::{Levels, RenderMode, RendererMode};
use super::material::ShownRenderer;
use bevy::prelude::*;
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use std::path::PathBuf;

/// Saves the primary window to `path` at frame `frame` and then exits the app.
pub struct CapturePlugin {
    /// PNG to write.
    pub path: PathBuf,
    /// Frame to capture (the first frames show nothing while pipelines come up).
    pub frame: u32,
}

#[derive(Resource, Clone)]
struct CaptureRequest {
    path: PathBuf,
    frame: u32,
}

impl Plugin for CapturePlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(CaptureRequest {
            path: self.path.clone(),
            frame: self.frame,
        })
        .add_systems(
            Update,
            request_screenshot.in_set(super::intent::ViewerSet::Upload),
        );
    }
}

/// Frames skipped before frame times count.
const WARM_UP_FRAMES: u32 = 3;

#[allow(clippy::too_many_arguments)]
fn request_screenshot(
    mut commands: Commands,
    request: Res<CaptureRequest>,
    time: Res<Time<Real>>,
    renderer: Res<RendererMode>,
    levels: Res<Levels>,
    shown: Res<ShownRenderer>,
    refinement: Res<super::refine::Refinement>,
    mut frame: Local<u32>,
    mut timed: Local<(u32, f64)>,
) {
    // Frames count from when the requested renderer and level are shown (levels are built in
    // the background) at the full step.
    let ready = refinement.settled()
        && !levels.busy()
        && (renderer.mode == RenderMode::Channel || shown.0 == Some(*renderer));
    if !ready {
        return;
    }
    *frame += 1;
    if *frame > WARM_UP_FRAMES + 1 {
        // The delta of this frame's start from the previous one's: one whole frame.
        timed.0 += 1;
        timed.1 += time.delta_secs_f64();
    }
    if *frame != request.frame {
        return;
    }
    if timed.0 > 0 {
        // On stderr, not the log, so that scripts can grep it whatever the log filter.
        eprintln!(
            "frame time: {:.2} ms mean over {} frames",
            1e3 * timed.1 / timed.0 as f64,
            timed.0
        );
    }
    let path = request.path.clone();
    commands.spawn(Screenshot::primary_window()).observe(
        move |captured: On<ScreenshotCaptured>, mut exit: MessageWriter<AppExit>| {
            let saved = captured
                .image
                .clone()
                .try_into_dynamic()
                .map_err(|e| e.to_string())
                .and_then(|img| img.to_rgb8().save(&path).map_err(|e| e.to_string()));
            match saved {
                Ok(()) => {
                    info!("screenshot saved to {}", path.display());
                    exit.write(AppExit::Success);
                }
                Err(e) => {
                    error!("cannot save screenshot to {}: {e}", path.display());
                    exit.write(AppExit::error());
                }
            }
        },
    );
}
