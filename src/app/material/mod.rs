//! The volume ray-marching material (`shaders/volume.wgsl`, compiled into the binary).
//!
//! This first version marches one channel and shows its maximum intensity projection; the
//! full-data and 2D-position renderers will be shader defs of the same material.

use super::volume::{DisplayedChannel, LoadedVolume};
use crate::volume::Volume;
use bevy::asset::{uuid_handle, RenderAssetUsages};
use bevy::image::ImageSampler;
use bevy::mesh::MeshVertexBufferLayoutRef;
use bevy::pbr::{MaterialPipeline, MaterialPipelineKey};
use bevy::prelude::*;
use bevy::render::render_resource::{
    AsBindGroup, Extent3d, Face, RenderPipelineDescriptor, ShaderType,
    SpecializedMeshPipelineError, TextureDimension, TextureFormat,
};
use bevy::shader::ShaderRef;

/// The shader, inserted under a fixed handle so no file is looked up at run time.
const VOLUME_SHADER: Handle<Shader> = uuid_handle!("6f0b9a5e-7a43-4a5e-9b1d-3c1f5e2a9d10");

/// Ray-marching parameters, as the shader sees them.
#[derive(Debug, Clone, Copy, ShaderType)]
pub struct VolumeParams {
    /// World-space corner of the volume box (w unused).
    pub box_min: Vec4,
    /// Opposite corner (w unused).
    pub box_max: Vec4,
    /// x: step in world units, y: maximum steps, z: display gain, w unused.
    pub march: Vec4,
}

/// A box-shaped mesh with this material shows the volume inside it.
#[derive(Asset, TypePath, AsBindGroup, Debug, Clone)]
pub struct VolumeMaterial {
    /// Box and step.
    #[uniform(0)]
    pub params: VolumeParams,
    /// One channel as a 3D texture (x, y, z = width, height, depth), filtered trilinearly.
    #[texture(1, dimension = "3d")]
    #[sampler(2)]
    pub channel: Handle<Image>,
}

impl Material for VolumeMaterial {
    fn fragment_shader() -> ShaderRef {
        VOLUME_SHADER.into()
    }

    fn alpha_mode(&self) -> AlphaMode {
        AlphaMode::Premultiplied
    }

    fn enable_prepass() -> bool {
        false
    }

    fn enable_shadows() -> bool {
        false
    }

    fn specialize(
        _pipeline: &MaterialPipeline,
        descriptor: &mut RenderPipelineDescriptor,
        _layout: &MeshVertexBufferLayoutRef,
        _key: MaterialPipelineKey<Self>,
    ) -> Result<(), SpecializedMeshPipelineError> {
        // Draw the box's back faces: they are visible from outside and from inside the
        // volume, and the shader finds the ray's entry point itself.
        descriptor.primitive.cull_mode = Some(Face::Front);
        Ok(())
    }
}

/// Registers the material and draws the loaded volume with it.
pub struct VolumeMaterialPlugin;

impl Plugin for VolumeMaterialPlugin {
    fn build(&self, app: &mut App) {
        app.world_mut()
            .resource_mut::<Assets<Shader>>()
            .insert(
                VOLUME_SHADER.id(),
                Shader::from_wgsl(
                    include_str!("../../../shaders/volume.wgsl"),
                    "shaders/volume.wgsl",
                ),
            )
            .expect("a fixed UUID handle accepts an asset");
        app.add_plugins(MaterialPlugin::<VolumeMaterial>::default())
            .add_systems(Startup, spawn_volume_box)
            .add_systems(Update, upload_displayed_channel);
    }
}

/// Channel `c` of `volume` as an R8Unorm 3D texture, rescaled to its own min–max.
pub fn channel_texture(volume: &Volume, c: usize) -> Image {
    let [nx, ny, nz] = volume.dims();
    let d = volume.channel_count();
    let values = volume.attributes_slice();
    let (lo, hi) = values
        .iter()
        .skip(c)
        .step_by(d)
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let scale = if hi > lo { 255.0 / (hi - lo) } else { 0.0 };
    let bytes: Vec<u8> = values
        .iter()
        .skip(c)
        .step_by(d)
        .map(|&v| ((v - lo) * scale).round().clamp(0.0, 255.0) as u8)
        .collect();
    let mut image = Image::new(
        Extent3d {
            width: nx as u32,
            height: ny as u32,
            depth_or_array_layers: nz as u32,
        },
        TextureDimension::D3,
        bytes,
        TextureFormat::R8Unorm,
        RenderAssetUsages::RENDER_WORLD,
    );
    image.sampler = ImageSampler::linear();
    image
}

fn spawn_volume_box(
    mut commands: Commands,
    volume: Res<LoadedVolume>,
    channel: Res<DisplayedChannel>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut images: ResMut<Assets<Image>>,
    mut materials: ResMut<Assets<VolumeMaterial>>,
) {
    let extent = volume.world_extent();
    let dims = volume.0.dims();
    let voxel = extent / Vec3::new(dims[0] as f32, dims[1] as f32, dims[2] as f32);
    let step = 0.5 * voxel.min_element();
    let max_steps = (extent.length() / step).ceil() + 2.0;
    let material = VolumeMaterial {
        params: VolumeParams {
            box_min: (-extent / 2.0).extend(0.0),
            box_max: (extent / 2.0).extend(0.0),
            march: Vec4::new(step, max_steps, 1.0, 0.0),
        },
        channel: images.add(channel_texture(&volume.0, channel.0)),
    };
    commands.spawn((
        Mesh3d(meshes.add(Cuboid::from_size(extent))),
        MeshMaterial3d(materials.add(material)),
    ));
}

fn upload_displayed_channel(
    channel: Res<DisplayedChannel>,
    volume: Res<LoadedVolume>,
    boxes: Query<&MeshMaterial3d<VolumeMaterial>>,
    mut images: ResMut<Assets<Image>>,
    mut materials: ResMut<Assets<VolumeMaterial>>,
) {
    if !channel.is_changed() || channel.is_added() {
        return;
    }
    for handle in &boxes {
        if let Some(mut m) = materials.get_mut(&handle.0) {
            m.channel = images.add(channel_texture(&volume.0, channel.0));
        }
    }
}
