//! The orbit camera around the volume's box.

use super::volume::LoadedVolume;
use bevy::prelude::*;
use bevy_panorbit_camera::{PanOrbitCamera, PanOrbitCameraPlugin};

/// Saved views: `R` resets to the first; `1`–`3` pick a view along an axis.
const VIEWS: [(f32, f32); 4] = [
    (0.6, 0.45),
    (0.0, 0.0),
    (std::f32::consts::FRAC_PI_2, 0.0),
    (0.0, 1.5),
];

/// Spawns the orbit camera (left drag orbits, right drag pans, wheel zooms).
pub struct ViewerCameraPlugin;

impl Plugin for ViewerCameraPlugin {
    fn build(&self, app: &mut App) {
        app.add_plugins(PanOrbitCameraPlugin)
            .add_systems(Startup, spawn_camera)
            .add_systems(Update, pick_saved_view);
    }
}

fn orbit_for(view: (f32, f32), radius: f32) -> PanOrbitCamera {
    PanOrbitCamera {
        focus: Vec3::ZERO,
        yaw: Some(view.0),
        pitch: Some(view.1),
        radius: Some(radius),
        ..default()
    }
}

fn view_radius(volume: &LoadedVolume) -> f32 {
    // Far enough that the whole box fits a 45° field of view.
    volume.world_extent().length() * 1.3
}

fn spawn_camera(mut commands: Commands, volume: Res<LoadedVolume>) {
    commands.spawn((
        orbit_for(VIEWS[0], view_radius(&volume)),
        Transform::from_translation(Vec3::new(1.0, 0.8, 1.5)).looking_at(Vec3::ZERO, Vec3::Y),
    ));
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
        cam.target_focus = Vec3::ZERO;
        cam.target_yaw = VIEWS[i].0;
        cam.target_pitch = VIEWS[i].1;
        cam.target_radius = view_radius(&volume);
    }
}
