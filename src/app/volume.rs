//! The loaded volume as ECS state.

use crate::volume::Volume;
use bevy::prelude::*;
use std::sync::Arc;

/// The volume being explored (shared, never copied).
#[derive(Resource, Clone)]
pub struct LoadedVolume(pub Arc<Volume>);

impl LoadedVolume {
    /// Size of the volume's box in world units: voxel counts × spacing. The box spans
    /// `0..world_extent()`, the CPU renderer's world ([`crate::render::Camera`]), so that a
    /// camera means the same view in the viewer and in `hsne-volume render`.
    pub fn world_extent(&self) -> Vec3 {
        let dims = self.0.dims();
        let s = self.0.spacing();
        Vec3::new(
            dims[0] as f32 * s[0],
            dims[1] as f32 * s[1],
            dims[2] as f32 * s[2],
        )
    }
}

/// The channel the first-version material shows; `[` and `]` step through channels.
#[derive(Resource, Debug, Clone, Copy, PartialEq, Eq)]
pub struct DisplayedChannel(pub usize);

/// Owns [`LoadedVolume`] and [`DisplayedChannel`].
pub struct VolumePlugin {
    volume: Arc<Volume>,
    channel: usize,
}

impl VolumePlugin {
    /// The plugin for `volume`, starting on `channel`.
    pub fn new(volume: Arc<Volume>, channel: usize) -> Self {
        Self { volume, channel }
    }
}

impl Plugin for VolumePlugin {
    fn build(&self, app: &mut App) {
        let channel = self.channel.min(self.volume.channel_count() - 1);
        app.insert_resource(LoadedVolume(self.volume.clone()))
            .insert_resource(DisplayedChannel(channel))
            .add_systems(
                Update,
                step_channel_with_keys.in_set(super::intent::ViewerSet::Input),
            );
    }
}

/// `]` shows the next channel, `[` the previous one.
fn step_channel_with_keys(
    keys: Res<ButtonInput<KeyCode>>,
    volume: Res<LoadedVolume>,
    mut channel: ResMut<DisplayedChannel>,
) {
    let count = volume.0.channel_count();
    if keys.just_pressed(KeyCode::BracketRight) {
        channel.0 = (channel.0 + 1) % count;
    }
    if keys.just_pressed(KeyCode::BracketLeft) {
        channel.0 = (channel.0 + count - 1) % count;
    }
}
