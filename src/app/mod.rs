//! The Bevy viewer: a thin set of plugins over the core, one per concern.
//!
//! - [`volume::VolumePlugin`] owns the loaded volume and the channel on display;
//! - [`material::VolumeMaterialPlugin`] owns the ray-marching material (`shaders/volume.wgsl`)
//!   and the GPU copy of what it shows;
//! - [`camera::ViewerCameraPlugin`] owns the orbit camera and its saved views;
//! - [`capture::CapturePlugin`] takes a screenshot at a given frame and exits (tests use it).

pub mod camera;
pub mod capture;
pub mod material;
pub mod volume;

use crate::volume::Volume;
use bevy::prelude::*;
use bevy::render::RenderPlugin;
use bevy::window::WindowResolution;
use std::path::PathBuf;

/// How the viewer starts.
#[derive(Debug, Clone)]
pub struct ViewerOptions {
    /// Save a PNG of the window at `screenshot_frame`, then exit.
    pub screenshot: Option<PathBuf>,
    /// Frame number of the screenshot.
    pub screenshot_frame: u32,
    /// Window size in physical pixels.
    pub window_size: (u32, u32),
    /// Channel shown first.
    pub channel: usize,
}

/// Opens the viewer window on `volume` and runs until it is closed (or the screenshot is
/// taken).
pub fn run(volume: Volume, options: ViewerOptions) -> anyhow::Result<()> {
    let mut app = App::new();
    app.add_plugins(
        DefaultPlugins
            .set(WindowPlugin {
                primary_window: Some(Window {
                    title: "hsne-volume".into(),
                    resolution: WindowResolution::new(options.window_size.0, options.window_size.1),
                    ..default()
                }),
                ..default()
            })
            .set(RenderPlugin {
                // Compile pipelines before the first frame so screenshots are deterministic.
                synchronous_pipeline_compilation: true,
                ..default()
            }),
    )
    .insert_resource(ClearColor(Color::srgb(0.06, 0.06, 0.08)))
    .add_plugins((
        volume::VolumePlugin::new(volume, options.channel),
        material::VolumeMaterialPlugin,
        camera::ViewerCameraPlugin,
    ));
    if let Some(path) = options.screenshot {
        app.add_plugins(capture::CapturePlugin {
            path,
            frame: options.screenshot_frame,
        });
    }
    match app.run() {
        AppExit::Success => Ok(()),
        AppExit::Error(code) => anyhow::bail!("the viewer exited with code {code}"),
    }
}
