//! The GPU renderer without a window (`hsne-volume gpu-bench`): the viewer's own plugins
//! (volume, levels, TF, material) in an app with no window, no winit and no display server,
//! drawing into offscreen images and driven frame by frame from here, so that each frame's
//! time is measured from the update's start to the GPU's last finished submission.
//!
//! Frames are drawn by the same material, shader and uploads as the viewer's, at the CPU
//! renderer's orbit cameras, so the caller can put each frame beside the CPU renderer's
//! (`cli::gpu_bench`). Pipelined rendering is off: with it an update returns before its frame
//! is drawn, and frame times would measure the main world only.

use super::camera::{orbit_transform, plain_camera};
use super::intent::IntentPlugin;
use super::level::{LevelState, Levels, RenderMode, RendererMode, RendererPlugin};
use super::material::{ExactSets, FullSearch, MarchSettings, ShownRenderer, VolumeMaterialPlugin};
use super::selection::Selection;
use super::tf::{TfColours, TfPlugin};
use super::volume::{LoadedVolume, VolumePlugin};
use crate::pipeline::{LevelSource, PreparedLevel};
use crate::volume::Volume;
use anyhow::{bail, Context, Result};
use bevy::app::PluginsState;
use bevy::asset::RenderAssetUsages;
use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy::render::pipelined_rendering::PipelinedRenderingPlugin;
use bevy::render::render_resource::{
    Extent3d, PollType, TextureDimension, TextureFormat, TextureUsages,
};
use bevy::render::renderer::{RenderAdapterInfo, RenderDevice};
use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
use bevy::render::RenderPlugin;
use bevy::window::ExitCondition;
use bevy::winit::WinitPlugin;
use image::RgbImage;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The adapter the frames were drawn on, as wgpu names it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AdapterSummary {
    /// The device's name (`llvmpipe (LLVM …)` for lavapipe, the GPU's model otherwise).
    pub name: String,
    /// The graphics API (Vulkan, Metal, Dx12, Gl).
    pub backend: String,
    /// Integrated, discrete, virtual or CPU.
    pub device_type: String,
    /// The driver's name.
    pub driver: String,
    /// The driver's version text.
    pub driver_info: String,
}

/// What to draw: every level × mode, and for each every image size × camera.
#[derive(Debug, Clone)]
pub struct GpuBenchPlan {
    /// Landmark levels (1 = finest).
    pub levels: Vec<usize>,
    /// Full-data and/or 2D-position mode.
    pub modes: Vec<RenderMode>,
    /// Image sizes, width × height.
    pub sizes: Vec<(u32, u32)>,
    /// The CPU renderer's orbit cameras (azimuth, elevation in degrees).
    pub orbits: Vec<(f32, f32)>,
    /// Vertical field of view in degrees.
    pub fov_degrees: f32,
    /// Step, early termination, background (no clip box).
    pub march: MarchSettings,
    /// Full-data mode's search: the cell search or the cell-exact sets.
    pub search: FullSearch,
    /// Frames drawn and not timed before each timed run (pipelines, uploads).
    pub warm_up: u32,
    /// Frames timed per view.
    pub frames: u32,
    /// Longest wait for one level's maps and upload.
    pub level_timeout: Duration,
}

/// One view drawn by the GPU.
pub struct GpuFrame {
    /// Its level.
    pub level: usize,
    /// Its mode.
    pub mode: RenderMode,
    /// Its image size.
    pub size: (u32, u32),
    /// Its camera.
    pub orbit: (f32, f32),
    /// Wall-clock milliseconds of each timed frame (update and GPU work to its end).
    pub frame_ms: Vec<f64>,
    /// The last frame, as drawn.
    pub image: RgbImage,
    /// The level the frame shows, as the material uploaded it.
    pub prepared: Arc<PreparedLevel>,
}

/// Everything one bench run drew.
pub struct GpuBenchRun {
    /// The adapter.
    pub adapter: AdapterSummary,
    /// The device's largest storage binding, in bytes.
    pub max_storage_binding: u64,
    /// Every view, in plan order.
    pub frames: Vec<GpuFrame>,
}

/// Draws `plan` on whatever adapter wgpu finds, with no window; fails with a message (not a
/// panic) when there is no adapter or a level cannot be shown.
pub fn run(
    volume: Arc<Volume>,
    source: Arc<dyn LevelSource>,
    plan: &GpuBenchPlan,
) -> Result<GpuBenchRun> {
    let first = RendererMode {
        mode: *plan.modes.first().context("no mode to draw")?,
        level: *plan.levels.first().context("no level to draw")?,
    };
    let mut app = headless_app(volume, source, plan, first)?;
    let adapter = adapter_summary(app.world().resource::<RenderAdapterInfo>());
    let max_storage_binding = app
        .world()
        .resource::<RenderDevice>()
        .limits()
        .max_storage_buffer_binding_size;
    let targets: Vec<Handle<Image>> = plan
        .sizes
        .iter()
        .map(|&(w, h)| offscreen_target(app.world_mut(), w, h))
        .collect();
    let volume_state = app.world().resource::<LoadedVolume>().clone();
    let camera = app
        .world_mut()
        .spawn((
            plain_camera(&volume_state, plan.fov_degrees),
            RenderTarget::from(targets[0].clone()),
            orbit_transform(&volume_state, plan.orbits[0], plan.fov_degrees),
        ))
        .id();
    let mut frames = Vec::new();
    for &level in &plan.levels {
        for &mode in &plan.modes {
            let prepared = show(&mut app, RendererMode { mode, level }, plan.level_timeout)?;
            for (&size, target) in plan.sizes.iter().zip(&targets) {
                for &orbit in &plan.orbits {
                    let mut entity = app.world_mut().entity_mut(camera);
                    entity.insert((
                        RenderTarget::from(target.clone()),
                        orbit_transform(&volume_state, orbit, plan.fov_degrees),
                    ));
                    for _ in 0..plan.warm_up {
                        frame(&mut app)?;
                    }
                    let mut frame_ms = Vec::with_capacity(plan.frames as usize);
                    let mut shot = None;
                    for i in 0..plan.frames {
                        // The last timed frame is also the one read back: a copy of one image
                        // adds little to it, and a slow adapter draws one frame less.
                        if i + 1 == plan.frames {
                            shot = Some(request_capture(&mut app, target));
                        }
                        frame_ms.push(frame(&mut app)?.as_secs_f64() * 1e3);
                    }
                    let image = finish_capture(&mut app, shot.expect("at least one frame"))?;
                    frames.push(GpuFrame {
                        level,
                        mode,
                        size,
                        orbit,
                        frame_ms,
                        image,
                        prepared: prepared.clone(),
                    });
                }
            }
        }
    }
    Ok(GpuBenchRun {
        adapter,
        max_storage_binding,
        frames,
    })
}

/// The viewer's data plugins in an app without window or winit; `Err` when no adapter can be
/// had (Bevy panics then; the panic is caught here and its message returned).
fn headless_app(
    volume: Arc<Volume>,
    source: Arc<dyn LevelSource>,
    plan: &GpuBenchPlan,
    first: RendererMode,
) -> Result<App> {
    let (march, search) = (plan.march, plan.search);
    // Bevy panics where no adapter is found; its message becomes this function's error, so
    // the default hook's report (and backtrace) is held back meanwhile.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let built = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
        let mut app = App::new();
        app.add_plugins(
            DefaultPlugins
                .set(WindowPlugin {
                    primary_window: None,
                    exit_condition: ExitCondition::DontExit,
                    ..default()
                })
                .set(RenderPlugin {
                    synchronous_pipeline_compilation: true,
                    ..default()
                })
                .disable::<WinitPlugin>()
                .disable::<PipelinedRenderingPlugin>(),
        )
        .insert_resource(ClearColor(Color::srgb(
            march.background[0],
            march.background[1],
            march.background[2],
        )))
        .insert_resource(march)
        .init_resource::<Selection>()
        .add_plugins((
            IntentPlugin,
            VolumePlugin::new(volume, 0),
            RendererPlugin {
                start: first,
                source: Some(source),
                auto_start: false,
            },
            VolumeMaterialPlugin,
            TfPlugin,
        ))
        .insert_resource(search);
        while app.plugins_state() == PluginsState::Adding {
            bevy::tasks::tick_global_task_pools_on_main_thread();
        }
        app.finish();
        app.cleanup();
        app
    }));
    std::panic::set_hook(hook);
    built.map_err(|panic| {
        let text = panic
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| panic.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown error".into());
        anyhow::anyhow!(
            "the GPU renderer could not start: {text} (a GPU with a Vulkan, Metal, DX12 or GL \
             driver is needed; on Linux without one, mesa-vulkan-drivers gives the software \
             adapter lavapipe)"
        )
    })
}

fn adapter_summary(info: &RenderAdapterInfo) -> AdapterSummary {
    AdapterSummary {
        name: info.name.clone(),
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: info.driver.clone(),
        driver_info: info.driver_info.clone(),
    }
}

/// An sRGB image the camera can draw into and a screenshot can read.
fn offscreen_target(world: &mut World, width: u32, height: u32) -> Handle<Image> {
    let mut image = Image::new_uninit(
        Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        TextureDimension::D2,
        TextureFormat::Rgba8UnormSrgb,
        RenderAssetUsages::RENDER_WORLD,
    );
    image.texture_descriptor.usage |= TextureUsages::RENDER_ATTACHMENT | TextureUsages::COPY_SRC;
    world.resource_mut::<Assets<Image>>().add(image)
}

/// One update, then a wait for the GPU to finish everything submitted; its wall time.
fn frame(app: &mut App) -> Result<Duration> {
    let clock = Instant::now();
    app.update();
    app.world()
        .resource::<RenderDevice>()
        .wgpu_device()
        .poll(PollType::Wait {
            submission_index: None,
            timeout: None,
        })
        .map_err(|e| anyhow::anyhow!("the GPU did not finish a frame: {e}"))?;
    Ok(clock.elapsed())
}

/// Switches to `renderer` and draws until the material shows it with its level's TF colours;
/// the level as uploaded.
fn show(app: &mut App, renderer: RendererMode, timeout: Duration) -> Result<Arc<PreparedLevel>> {
    *app.world_mut().resource_mut::<RendererMode>() = renderer;
    app.world_mut()
        .resource_mut::<Levels>()
        .request_for(renderer.mode, renderer.level);
    let clock = Instant::now();
    loop {
        frame(app)?;
        let world = app.world();
        let levels = world.resource::<Levels>();
        let (state, busy) = (
            levels.state_for(renderer.mode, renderer.level),
            levels.busy() || world.resource::<ExactSets>().busy(),
        );
        let switched_away = *world.resource::<RendererMode>() != renderer;
        let shown = world.resource::<ShownRenderer>().0 == Some(renderer)
            && world.resource::<TfColours>().level == renderer.level;
        if let LevelState::Failed(e) = state {
            bail!("level {} cannot be shown: {e}", renderer.level);
        }
        if switched_away {
            bail!(
                "level {} in {:?} mode cannot be shown on this device (see the log above)",
                renderer.level,
                renderer.mode
            );
        }
        if shown {
            // One more frame uploads the TF colours computed for the level.
            frame(app)?;
            return app
                .world()
                .resource::<Levels>()
                .get(renderer.level)
                .context("a shown level is built");
        }
        if clock.elapsed() > timeout {
            bail!(
                "level {} was not ready after {:.0} s",
                renderer.level,
                timeout.as_secs_f64()
            );
        }
        // Builds run on the task pools; do not spin the cores they need.
        if busy {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Where a requested frame's pixels arrive.
type CaptureSlot = Arc<Mutex<Option<Result<RgbImage, String>>>>;

/// Asks for the image in `target` as the next frame draws it.
fn request_capture(app: &mut App, target: &Handle<Image>) -> CaptureSlot {
    let slot: CaptureSlot = Arc::default();
    let into = slot.clone();
    app.world_mut()
        .spawn(Screenshot::image(target.clone()))
        .observe(move |captured: On<ScreenshotCaptured>| {
            let image = captured
                .image
                .clone()
                .try_into_dynamic()
                .map(|i| i.to_rgb8())
                .map_err(|e| e.to_string());
            *into.lock().unwrap_or_else(|e| e.into_inner()) = Some(image);
        });
    slot
}

/// The requested image, drawing (untimed) frames until it has been read back.
fn finish_capture(app: &mut App, slot: CaptureSlot) -> Result<RgbImage> {
    for _ in 0..16 {
        if let Some(image) = slot.lock().unwrap_or_else(|e| e.into_inner()).take() {
            return image.map_err(|e| anyhow::anyhow!("cannot read the frame back: {e}"));
        }
        frame(app)?;
    }
    bail!("the frame was not read back within 16 frames")
}
