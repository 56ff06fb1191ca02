//! Screenshot at a given frame, then exit: how tests and scripts see what the viewer draws.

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
        .add_systems(Update, request_screenshot);
    }
}

fn request_screenshot(mut commands: Commands, request: Res<CaptureRequest>, mut frame: Local<u32>) {
    *frame += 1;
    if *frame != request.frame {
        return;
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
