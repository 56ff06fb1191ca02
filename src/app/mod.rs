//! The Bevy viewer: a thin set of plugins over the core, one per concern.
//!
//! - [`volume::VolumePlugin`] owns the loaded volume and the channel of the preview;
//! - [`level::RendererPlugin`] owns the renderer mode, the level and the levels built so far;
//! - [`material::VolumeMaterialPlugin`] owns the ray-marching material (`shaders/volume.wgsl`)
//!   and the GPU copy of what the active mode shows;
//! - [`camera::ViewerCameraPlugin`] owns the camera: interactive orbit, or the CPU renderer's
//!   fixed orbit camera;
//! - [`tf::TfPlugin`] owns the TF widgets (entities) and the colours computed from them;
//! - [`intent::IntentPlugin`] registers the messages a person's actions become (set level, edit
//!   the TF, drill down, record a comparison) and orders the frame: input → levels → TF →
//!   upload;
//! - [`overlay::OverlayPlugin`] draws the egui overlay, one system per panel (view, TF,
//!   comparison), each sending intents;
//! - [`compare::ComparePlugin`] records comparison grids;
//! - [`drill::DrillPlugin`] opens drill-down views of the level below a selection;
//! - [`selection::SelectionPlugin`] links the views: a pick in 3D rings its landmark in the
//!   embedding, a brush in the embedding highlights its voxels in 3D;
//! - [`refine::RefinePlugin`] marches at a coarser step while the camera moves or a level
//!   builds behind the preview, and at the full step once it is still;
//! - [`session::SessionPlugin`] saves sessions and restores one at start (`--session`);
//! - [`script::ScriptPlugin`] runs `--script` steps by sending the same intents (tests use it);
//! - [`gpu_bench`] draws the same material without a window, for `hsne-volume gpu-bench`;
//! - [`capture::CapturePlugin`] takes a screenshot at a given frame, logs the frame time and
//!   exits (tests use it).

pub mod agreement;
pub mod camera;
pub mod capture;
pub mod compare;
pub mod drill;
pub mod gpu_bench;
pub mod intent;
pub mod level;
pub mod material;
pub mod overlay;
pub mod refine;
pub mod script;
pub mod selection;
pub mod session;
pub mod tf;
pub mod volume;

use crate::volume::Volume;
use bevy::prelude::*;
use bevy::render::RenderPlugin;
use bevy::window::WindowResolution;
use std::path::PathBuf;
use std::sync::Arc;

/// How the viewer starts.
#[derive(Clone)]
pub struct ViewerOptions {
    /// Save a PNG of the window at `screenshot_frame`, then exit.
    pub screenshot: Option<PathBuf>,
    /// Frame number of the screenshot.
    pub screenshot_frame: u32,
    /// Window size in physical pixels.
    pub window_size: (u32, u32),
    /// Channel of the preview.
    pub channel: usize,
    /// Renderer and level shown first.
    pub renderer: level::RendererMode,
    /// Where levels come from (`None`: only the channel preview).
    pub levels: Option<Arc<dyn crate::pipeline::LevelSource>>,
    /// Step, early termination and background.
    pub march: material::MarchSettings,
    /// Fixed or interactive camera.
    pub camera: camera::CameraSetup,
    /// Scripted steps to run (`--script`).
    pub script: Vec<script::Step>,
    /// Draw the egui overlay.
    pub overlay: bool,
    /// Start building the hierarchy at once and show its coarsest level in 2D-position mode
    /// when it is ready (unless the person chose another view first).
    pub auto_start: bool,
    /// A saved session to restore (`--session`).
    pub session: Option<crate::pipeline::session::Session>,
    /// Step factor of the coarse frames drawn while the camera moves or a level builds behind
    /// the preview (1: always the full step).
    pub coarse_factor: f32,
}

/// Opens the viewer window on `volume` and runs until it is closed (or the screenshot is
/// taken).
pub fn run(volume: Arc<Volume>, options: ViewerOptions) -> anyhow::Result<()> {
    let mut app = App::new();
    let bg = options.march.background;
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
    // Outside the box the clear colour shows; inside, the shader composites over the same
    // background.
    .insert_resource(ClearColor(Color::srgb(bg[0], bg[1], bg[2])))
    .insert_resource(options.march)
    .add_plugins((
        intent::IntentPlugin,
        volume::VolumePlugin::new(volume, options.channel),
        level::RendererPlugin {
            start: options.renderer,
            source: options.levels,
            auto_start: options.auto_start,
        },
        material::VolumeMaterialPlugin,
        tf::TfPlugin,
        camera::ViewerCameraPlugin {
            setup: options.camera,
        },
        bevy_egui::EguiPlugin::default(),
        overlay::OverlayPlugin,
        compare::ComparePlugin,
        drill::DrillPlugin,
        agreement::AgreementPlugin,
        selection::SelectionPlugin,
        session::SessionPlugin {
            restore: options.session,
        },
        refine::RefinePlugin {
            coarse_factor: options.coarse_factor,
        },
    ));
    app.insert_resource(intent::OverlayVisible(options.overlay));
    if !options.script.is_empty() {
        app.add_plugins(script::ScriptPlugin {
            steps: options.script,
        });
    }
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
