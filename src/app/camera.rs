//! The camera around the volume's box: an orbit camera for exploring, or a fixed camera that
//! reproduces `hsne-volume render --orbit AZ,EL --fov F` pixel for pixel.
//!
//! The world is the CPU renderer's: the box spans `0..dims·spacing`, z is up.

use super::volume::LoadedVolume;
use crate::render::Camera as CpuCamera;
use bevy::camera::{PerspectiveProjection, Projection};
use bevy::core_pipeline::tonemapping::{DebandDither, Tonemapping};
use bevy::prelude::*;
use bevy::render::view::Msaa;
use bevy_panorbit_camera::{PanOrbitCamera, PanOrbitCameraPlugin};

/// Saved views (yaw, pitch in radians): `R` resets to the first; `1`–`3` pick a view along an
/// axis.
const VIEWS: [(f32, f32); 4] = [
    (0.6, 0.45),
    (0.0, 0.0),
    (std::f32::consts::FRAC_PI_2, 0.0),
    (0.0, 1.5),
];

/// Where the camera comes from.
#[derive(Resource, Debug, Clone, Copy, PartialEq)]
pub struct CameraSetup {
    /// Fixed camera on the CPU renderer's orbit (azimuth, elevation in degrees); `None` opens
    /// the interactive orbit camera.
    pub orbit: Option<(f32, f32)>,
    /// Vertical field of view in degrees.
    pub fov_degrees: f32,
}

/// Spawns the camera (interactive: left drag orbits, right drag pans, wheel zooms).
pub struct ViewerCameraPlugin {
    /// The camera to spawn.
    pub setup: CameraSetup,
}

impl Plugin for ViewerCameraPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(self.setup);
        if self.setup.orbit.is_none() {
            app.add_plugins(PanOrbitCameraPlugin)
                .add_systems(Update, pick_saved_view);
        }
        app.add_systems(Startup, spawn_camera);
    }
}

/// The CPU renderer's orbit camera for this volume (`hsne-volume render` frames the box's
/// bounding sphere to 0.9 of the image height).
pub fn cpu_orbit_camera(volume: &LoadedVolume, orbit: (f32, f32), fov_degrees: f32) -> CpuCamera {
    CpuCamera::orbit(
        volume.world_extent().into(),
        orbit.0,
        orbit.1,
        fov_degrees,
        0.9,
    )
}

/// The CPU renderer's camera for the viewer's camera at `transform` with `projection`, so
/// that a CPU frame shows what the window shows.
pub fn cpu_camera_of(transform: &GlobalTransform, projection: &Projection) -> CpuCamera {
    let fov = match projection {
        Projection::Perspective(p) => p.fov.to_degrees(),
        _ => 35.0,
    };
    let eye = transform.translation();
    CpuCamera::perspective(
        eye.into(),
        (eye + transform.forward().as_vec3()).into(),
        transform.up().as_vec3().into(),
        fov,
    )
}

fn orbit_for(view: (f32, f32), focus: Vec3, radius: f32) -> PanOrbitCamera {
    PanOrbitCamera {
        focus,
        yaw: Some(view.0),
        pitch: Some(view.1),
        radius: Some(radius),
        // z up, as in the CPU renderer's world.
        axis: [Vec3::X, Vec3::Z, Vec3::Y],
        ..default()
    }
}

fn view_radius(volume: &LoadedVolume) -> f32 {
    // Far enough that the whole box fits a 45° field of view.
    volume.world_extent().length() * 1.3
}

/// A camera that draws the shader's output as it is, as the CPU renderer does: the
/// perspective of `fov_degrees` (near and far planes scaled to the volume), no tonemapping,
/// dithering or MSAA.
pub fn plain_camera(
    volume: &LoadedVolume,
    fov_degrees: f32,
) -> (Camera3d, Projection, Tonemapping, DebandDither, Msaa) {
    let size = volume.world_extent().length();
    let projection = Projection::Perspective(PerspectiveProjection {
        fov: fov_degrees.to_radians(),
        near: (size * 1e-3).max(1e-4),
        // Only culling uses the far plane (the projection is infinite reverse-z).
        far: size * 20.0,
        ..default()
    });
    (
        Camera3d::default(),
        projection,
        Tonemapping::None,
        DebandDither::Disabled,
        Msaa::Off,
    )
}

/// The placement of the CPU renderer's orbit camera (azimuth, elevation in degrees) for this
/// volume.
pub fn orbit_transform(volume: &LoadedVolume, orbit: (f32, f32), fov_degrees: f32) -> Transform {
    let cam = cpu_orbit_camera(volume, orbit, fov_degrees);
    Transform::from_translation(Vec3::from(cam.eye))
        .looking_at(Vec3::from(cam.target), Vec3::from(cam.up))
}

fn spawn_camera(mut commands: Commands, volume: Res<LoadedVolume>, setup: Res<CameraSetup>) {
    let plain = plain_camera(&volume, setup.fov_degrees);
    match setup.orbit {
        Some(orbit) => {
            commands.spawn((plain, orbit_transform(&volume, orbit, setup.fov_degrees)));
        }
        None => {
            let size = volume.world_extent().length();
            let focus = volume.world_extent() / 2.0;
            commands.spawn((
                plain,
                orbit_for(VIEWS[0], focus, view_radius(&volume)),
                Transform::from_translation(focus + Vec3::new(1.0, 0.8, 1.5) * size)
                    .looking_at(focus, Vec3::Z),
            ));
        }
    }
}

fn pick_saved_view(
    keys: Res<ButtonInput<KeyCode>>,
    volume: Res<LoadedVolume>,
    mut cameras: Query<&mut PanOrbitCamera>,
) {
    let picked = [
        KeyCode::KeyR,
        KeyCode::Digit1,
        KeyCode::Digit2,
        KeyCode::Digit3,
    ]
    .iter()
    .position(|k| keys.just_pressed(*k));
    let Some(i) = picked else { return };
    for mut cam in &mut cameras {
        cam.target_focus = volume.world_extent() / 2.0;
        cam.target_yaw = VIEWS[i].0;
        cam.target_pitch = VIEWS[i].1;
        cam.target_radius = view_radius(&volume);
    }
}
