//! The volume ray-marching material (`shaders/volume.wgsl`, compiled into the binary): the
//! GPU twin of the CPU reference renderer, in full-data or 2D-position mode (or a one-channel
//! preview), switched by shader defs.
//!
//! The shader interpolates by hand, because hardware texture filtering is not exact enough to
//! reproduce the CPU's samples (see the shader's header). The N × D attribute block of full
//! mode is a 3D RGBA32F texture read texel by texel ([`row_texels`]): as a storage buffer it
//! would outgrow a binding (wgpu's default `max_storage_buffer_binding_size` is 128 MiB; the
//! thesis-size volume's block is 618 MB), while a texture is limited only per side. Everything
//! else sits in storage buffers of f32/u32; the largest of them is full mode's L × D landmark
//! rows (93 MB at the thesis size's level 1), and a level whose buffers do not fit the device
//! is refused with a message instead of failing on the GPU.
//!
//! [`rebuild_volume_material`] uploads only what the active [`RendererMode`] reads: the
//! attributes, per-voxel landmark ids, landmark rows, search graph and landmark colours in full
//! mode; the per-voxel positions and the TF raster in position mode; one channel in the
//! preview. The bindings a mode does not read get a 16-byte placeholder. A masked volume's
//! buffers hold its foreground rows only, plus its row table (4 bytes per grid voxel) and,
//! in full mode, the per-grid-voxel landmark ids.

mod exact_sets;
mod row_texels;

pub use exact_sets::{ExactSets, FullSearch, SetsState};

use super::intent::ViewerSet;
use super::level::{LevelState, Levels, RenderMode, RendererMode};
use super::selection::state::{Brushed, Selection};
use super::tf::TfColours;
use super::volume::{DisplayedChannel, LoadedVolume};
use crate::mapping::{CellParams, FlatCellSets};
use crate::pipeline::PreparedLevel;
use crate::render::cpu::{corrected, ClipBox};
use crate::tf::{Rgba, TfRaster};
use crate::volume::Volume;
use bevy::asset::{uuid_handle, RenderAssetUsages};
use bevy::image::Image;
use bevy::mesh::MeshVertexBufferLayoutRef;
use bevy::pbr::{MaterialPipeline, MaterialPipelineKey};
use bevy::prelude::*;
use bevy::render::render_resource::{
    AsBindGroup, Face, RenderPipelineDescriptor, ShaderType, SpecializedMeshPipelineError,
};
use bevy::render::renderer::RenderDevice;
use bevy::render::storage::ShaderBuffer;
use bevy::shader::{ShaderDefVal, ShaderRef};

/// The shader, inserted under a fixed handle so no file is looked up at run time.
const VOLUME_SHADER: Handle<Shader> = uuid_handle!("6f0b9a5e-7a43-4a5e-9b1d-3c1f5e2a9d10");

/// Most list expansions of one cell search on the GPU. The CPU search has no cap; a search
/// expands each of its `beam` entries once per improvement, far below this in practice.
pub const MAX_EXPANSIONS: u32 = 256;

/// Ray-marching parameters, as the shader sees them (field comments in `volume.wgsl`).
#[derive(Debug, Clone, Copy, ShaderType)]
pub struct VolumeParams {
    /// Voxels per axis; w: channels D.
    pub dims: UVec4,
    /// Voxel size in world units; w: step in voxels.
    pub spacing: Vec4,
    /// x: early termination, y: display gain of the preview, z: step factor of coarse frames
    /// (`app::refine`), w: 1 when `occupancy` holds the cells to skip (position mode).
    pub march: Vec4,
    /// Background RGB (display values).
    pub background: Vec4,
    /// x: landmarks, y: graph neighbours, z: search flags, w: most expansions.
    pub search: UVec4,
    /// TF raster bounds (min x, min y, max x, max y).
    pub raster_bounds: Vec4,
    /// TF raster width and height.
    pub raster_size: UVec4,
    /// Lowest corner of the foreground's box in voxel coordinates (masked volumes).
    pub foreground_lo: Vec4,
    /// Highest corner of it.
    pub foreground_hi: Vec4,
    /// Lowest corner of the clip box in voxel coordinates; w: 1 when a box is set.
    pub clip_lo: Vec4,
    /// Highest corner of it.
    pub clip_hi: Vec4,
}

impl VolumeParams {
    /// The clip box as the shader's `clip_lo`/`hi` (w = 0: none).
    fn clip_box(clip: Option<ClipBox>) -> (Vec4, Vec4) {
        match clip {
            None => (Vec4::ZERO, Vec4::ZERO),
            Some(b) => {
                let (lo, hi) = b.voxel_bounds();
                (Vec3::from(lo).extend(1.0), Vec3::from(hi).extend(1.0))
            }
        }
    }

    /// The foreground box of `volume` as the shader's `foreground_lo`/`hi` (the whole box when
    /// unmasked), as the CPU renderer's ray skipping takes it.
    fn foreground_box(volume: &Volume) -> (Vec4, Vec4) {
        let dims = volume.dims();
        let bb = volume.foreground().map_or_else(
            || dims.map(|n| [0, n.saturating_sub(1)]),
            |f| f.bounding_box(dims),
        );
        (
            Vec4::new(bb[0][0] as f32, bb[1][0] as f32, bb[2][0] as f32, 0.0) - Vec4::splat(0.5),
            Vec4::new(bb[0][1] as f32, bb[1][1] as f32, bb[2][1] as f32, 0.0) + Vec4::splat(0.5),
        )
    }
}

/// The pipeline variant of a material: which renderer, D, the search list length and the
/// search graph's neighbours per landmark (all shader defs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct VolumeMaterialKey {
    mode: RenderMode,
    masked: bool,
    channels: u32,
    beam: u32,
    graph_k: u32,
    cell_exact: bool,
}

/// A box-shaped mesh with this material shows the volume inside it.
#[derive(Asset, TypePath, AsBindGroup, Debug, Clone)]
#[bind_group_data(VolumeMaterialKey)]
pub struct VolumeMaterial {
    /// Geometry, step, compositing and search settings.
    #[uniform(0)]
    pub params: VolumeParams,
    /// Position: N 2D positions; preview: one channel; full: a placeholder (its attributes
    /// are `attribute_texels`).
    #[storage(1, read_only, visibility(fragment))]
    pub voxel_data: Handle<ShaderBuffer>,
    /// Full: per voxel (nearest landmark, cell-centre landmark).
    #[storage(2, read_only, visibility(fragment))]
    pub voxel_ids: Handle<ShaderBuffer>,
    /// Full: landmark RGBA; position: TF raster texels (both corrected, premultiplied).
    #[storage(3, read_only, visibility(fragment))]
    pub colour_table: Handle<ShaderBuffer>,
    /// Full: L × D landmark rows.
    #[storage(4, read_only, visibility(fragment))]
    pub landmark_rows: Handle<ShaderBuffer>,
    /// Full: L × k search-graph lists.
    #[storage(5, read_only, visibility(fragment))]
    pub landmark_graph: Handle<ShaderBuffer>,
    /// Masked volumes: per grid voxel its attribute row (the volume's row table), in every
    /// mode; a placeholder otherwise.
    #[storage(6, read_only, visibility(fragment))]
    pub voxel_rows: Handle<ShaderBuffer>,
    /// One bit per grid cell, set where a sample can be coloured under the uploaded colours
    /// (empty-space skipping): in position mode under the raster (`render::skip`), in
    /// cell-exact full mode by the cell's set; a placeholder otherwise.
    #[storage(7, read_only, visibility(fragment))]
    pub occupancy: Handle<ShaderBuffer>,
    /// Full: the N × D attribute rows as RGBA32F texels ([`row_texels`]); one zero texel in
    /// the other modes.
    #[texture(
        8,
        dimension = "3d",
        sample_type = "float",
        filterable = false,
        visibility(fragment)
    )]
    pub attribute_texels: Handle<Image>,
    /// Cell-exact full mode: per grid cell its set's first entry in `set_ids`, then the
    /// end ([`FlatCellSets::offsets`]); a placeholder otherwise.
    #[storage(9, read_only, visibility(fragment))]
    pub set_offsets: Handle<ShaderBuffer>,
    /// Cell-exact full mode: the sets' landmarks ([`FlatCellSets::ids`]), four a texel
    /// ([`row_texels::id_texels`]: as a storage buffer they outgrow a binding first); one
    /// zero texel otherwise.
    #[texture(10, dimension = "3d", sample_type = "u_int", visibility(fragment))]
    pub set_ids: Handle<Image>,
    /// Whether full mode scans cell-exact sets instead of the cell search (a shader def).
    pub cell_exact: bool,
    /// Whether the volume is masked (a shader def).
    pub masked: bool,
    /// The renderer (a shader def, hence part of the pipeline key).
    pub mode: RenderMode,
    /// Candidate-list length of the cell search (sizes a shader array).
    pub beam: u32,
}

impl From<&VolumeMaterial> for VolumeMaterialKey {
    fn from(m: &VolumeMaterial) -> Self {
        Self {
            mode: m.mode,
            masked: m.masked,
            channels: m.params.dims.w.max(1),
            beam: m.beam.max(1),
            graph_k: m.params.search.y.max(1),
            cell_exact: m.cell_exact && m.mode == RenderMode::Full,
        }
    }
}

impl Material for VolumeMaterial {
    fn fragment_shader() -> ShaderRef {
        VOLUME_SHADER.into()
    }

    fn alpha_mode(&self) -> AlphaMode {
        // The shader composites over the background itself and writes opaque pixels.
        AlphaMode::Opaque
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
        key: MaterialPipelineKey<Self>,
    ) -> Result<(), SpecializedMeshPipelineError> {
        // Draw the box's back faces: they are visible from outside and from inside the
        // volume, and the shader finds the ray's entry point itself.
        descriptor.primitive.cull_mode = Some(Face::Front);
        let k = key.bind_group_data;
        if let Some(fragment) = descriptor.fragment.as_mut() {
            let defs = &mut fragment.shader_defs;
            match k.mode {
                RenderMode::Full => defs.push("MODE_FULL".into()),
                RenderMode::Position => defs.push("MODE_POSITION".into()),
                RenderMode::Channel => {}
            }
            if k.masked {
                defs.push("MASKED".into());
            }
            if k.cell_exact {
                defs.push("CELL_EXACT".into());
            }
            defs.push(ShaderDefVal::UInt("CHANNELS".into(), k.channels));
            defs.push(ShaderDefVal::UInt("BEAM".into(), k.beam));
            defs.push(ShaderDefVal::UInt("GRAPH_K".into(), k.graph_k));
        }
        Ok(())
    }
}

/// How the frame is marched and composited (the CPU renderer's [`crate::render::RenderSettings`]
/// besides the image size).
#[derive(Resource, Debug, Clone, Copy, PartialEq)]
pub struct MarchSettings {
    /// Step between samples, in voxels.
    pub step: f32,
    /// Accumulated opacity at which a ray stops; 1 never stops a ray early.
    pub early_termination: f32,
    /// Background RGB in 0..1 (display values).
    pub background: [f32; 3],
    /// The box of voxels the rays see (`None`: the whole volume).
    pub clip: Option<ClipBox>,
}

/// Settings of the GPU's nearest-landmark search in full-data mode (the cell backend, see
/// [`CellParams`]): candidate list length, uniform-cell shortcut, previous sample's landmark.
#[derive(Resource, Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NnSettings(pub CellParams);

/// What the material shows now (`None` until the first upload): a renderer change takes effect
/// only once its level is built.
#[derive(Resource, Debug, Clone, Copy, Default, PartialEq)]
pub struct ShownRenderer(pub Option<RendererMode>);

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
            .init_resource::<ShownRenderer>()
            .init_resource::<NnSettings>()
            .init_resource::<FullSearch>()
            .init_resource::<ExactSets>()
            .add_systems(Update, rebuild_volume_material.in_set(ViewerSet::Upload));
    }
}

/// Channel `c` of `volume` rescaled to its own min–max, one f32 per voxel.
pub fn channel_values(volume: &Volume, c: usize) -> Vec<f32> {
    let d = volume.channel_count();
    let values = volume.attributes_slice();
    let (lo, hi) = values
        .iter()
        .skip(c)
        .step_by(d)
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let scale = if hi > lo { 1.0 / (hi - lo) } else { 0.0 };
    values
        .iter()
        .skip(c)
        .step_by(d)
        .map(|&v| (v - lo) * scale)
        .collect()
}

fn buffer<T: bytemuck::Pod>(data: &[T]) -> ShaderBuffer {
    // A zero-sized binding is invalid: an empty slice still gets one 16-byte word.
    let bytes: &[u8] = bytemuck::cast_slice(data);
    if bytes.is_empty() {
        return placeholder();
    }
    ShaderBuffer::new(bytes, RenderAssetUsages::RENDER_WORLD)
}

fn placeholder() -> ShaderBuffer {
    ShaderBuffer::new(&[0u8; 16], RenderAssetUsages::RENDER_WORLD)
}

/// The GPU data of one mode, before it becomes assets.
struct Upload {
    voxel_data: ShaderBuffer,
    attribute_texels: Image,
    voxel_ids: ShaderBuffer,
    colour_table: ShaderBuffer,
    landmark_rows: ShaderBuffer,
    landmark_graph: ShaderBuffer,
    occupancy: ShaderBuffer,
    set_offsets: ShaderBuffer,
    set_ids: Image,
    /// The share of cells `occupancy` leaves to sample (`None`: it holds nothing to skip by).
    skip: Option<f64>,
    search: UVec4,
    raster_bounds: Vec4,
    raster_size: UVec4,
}

impl Upload {
    fn empty() -> Self {
        Self {
            voxel_data: placeholder(),
            attribute_texels: row_texels::placeholder(),
            voxel_ids: placeholder(),
            colour_table: placeholder(),
            landmark_rows: placeholder(),
            landmark_graph: placeholder(),
            occupancy: placeholder(),
            set_offsets: placeholder(),
            set_ids: row_texels::id_placeholder(),
            skip: None,
            search: UVec4::ZERO,
            raster_bounds: Vec4::ZERO,
            raster_size: UVec4::ONE,
        }
    }

    fn channel(volume: &Volume, c: usize) -> Self {
        Self {
            voxel_data: buffer(&channel_values(volume, c)),
            ..Self::empty()
        }
    }

    /// Full mode's data; `max_side` is the device's largest 3D texture side. With `sets` the
    /// shader scans them (cell-exact) instead of the cell search and, when their flag is set,
    /// skips the cells whose sets show nothing (off: the same pixels, only slower).
    fn full(
        (volume, level): (&Volume, &PreparedLevel),
        tf: Option<&TfColours>,
        (step, cell, sets): (f32, CellParams, Option<(&FlatCellSets, bool)>),
        brush: Option<&Brushed>,
        max_side: u32,
    ) -> Result<Self, row_texels::RowTexelsError> {
        let maps = &level.maps;
        let set = &maps.landmarks;
        // Landmark rows without the CPU's padding: zero padding adds nothing to a distance.
        let rows: Vec<f32> = (0..set.len())
            .flat_map(|l| set.row(l)[..set.channels()].iter().copied())
            .collect();
        // Per grid voxel: its row's nearest landmark (0 outside a mask, never read there) and
        // its cell's (0 and unread where the maps have no cell centres).
        let centres = maps.has_cell_centres();
        let ids: Vec<[u32; 2]> = volume
            .scatter(&maps.nearest, 0)
            .iter()
            .enumerate()
            .map(|(v, &n)| [n, if centres { maps.cell_nearest[v] } else { 0 }])
            .collect();
        let flags = u32::from(cell.uniform_shortcut)
            | (u32::from(cell.ray_candidate) << 1)
            | (u32::from(centres) << 2);
        let attribute_texels =
            row_texels::row_texels(volume.attributes_slice(), volume.channel_count(), max_side)?;
        let texels = Self::colour_texels(RenderMode::Full, level, tf, step, brush);
        let (occupancy, skip) = match sets {
            Some((s, true)) => {
                let (bits, share) = Self::set_occupancy(s, &texels);
                (bits, Some(share))
            }
            _ => (placeholder(), None),
        };
        let sets = sets.map(|(s, _)| s);
        Ok(Self {
            attribute_texels,
            voxel_ids: buffer(&ids),
            colour_table: buffer(&texels),
            occupancy,
            skip,
            set_offsets: sets.map_or_else(placeholder, |s| buffer(&s.offsets)),
            set_ids: match sets {
                Some(s) => row_texels::id_texels(&s.ids, max_side)?,
                None => row_texels::id_placeholder(),
            },
            landmark_rows: buffer(&rows),
            landmark_graph: buffer(maps.search_graph.as_slice()),
            search: UVec4::new(
                set.len() as u32,
                maps.search_graph.k() as u32,
                flags,
                MAX_EXPANSIONS,
            ),
            ..Self::empty()
        })
    }

    /// What colours `level`: the TF's per-landmark RGBA and raster when `tf` (computed for
    /// this level) is given, the level's own colours until then.
    fn colours<'a>(
        level: &'a PreparedLevel,
        tf: Option<&'a TfColours>,
    ) -> (&'a [Rgba], &'a TfRaster) {
        match tf {
            Some(TfColours {
                landmark_colours,
                raster: Some(r),
                ..
            }) => (landmark_colours, r),
            _ => (&level.landmark_colours, &level.raster),
        }
    }

    /// Position mode's cells to skip under `texels` (what the colour table uploads, on the
    /// geometry of `raster`), as one bit per grid cell, and the share of cells occupied
    /// (`None`: no skipping, the shader samples every cell).
    fn occupancy(
        volume: &Volume,
        level: &PreparedLevel,
        raster: &TfRaster,
        texels: Vec<[f32; 4]>,
    ) -> (ShaderBuffer, Option<f64>) {
        use crate::render::skip::Occupancy;
        let uploaded = TfRaster {
            width: raster.width,
            height: raster.height,
            bounds: raster.bounds,
            texels,
        };
        let occupancy = level
            .footprints(volume)
            .and_then(|f| Occupancy::new(f, &uploaded, crate::tf::RasterFilter::Nearest).ok());
        match occupancy {
            Some(o) => (buffer(&o.cell_words()), Some(o.occupied_share())),
            None => (placeholder(), None),
        }
    }

    /// Cell-exact full mode's cells to skip under the landmark colours `texels` (as
    /// uploaded: corrected, premultiplied), one bit per grid cell, and the share of cells
    /// showing. A landmark shows where its colour is not all zero, the CPU renderer's rule.
    fn set_occupancy(sets: &FlatCellSets, texels: &[[f32; 4]]) -> (ShaderBuffer, f64) {
        let visible: Vec<bool> = texels.iter().map(|&c| c != [0.0; 4]).collect();
        let words = sets.showing_words(&visible);
        let showing: u64 = words.iter().map(|w| u64::from(w.count_ones())).sum();
        (buffer(&words), showing as f64 / sets.cells().max(1) as f64)
    }

    /// The colour table of `mode` and the cells to skip under it: in position mode by the
    /// raster ([`Self::occupancy`]), in full mode by cell-exact `sets` when given
    /// ([`Self::set_occupancy`]).
    fn colours_and_occupancy(
        mode: RenderMode,
        (volume, level): (&Volume, &PreparedLevel),
        (tf, sets): (Option<&TfColours>, Option<&FlatCellSets>),
        step: f32,
        brush: Option<&Brushed>,
    ) -> (ShaderBuffer, Option<(ShaderBuffer, Option<f64>)>) {
        let texels = Self::colour_texels(mode, level, tf, step, brush);
        let table = buffer(&texels);
        let skip = match (mode, sets) {
            (RenderMode::Position, _) => Some(Self::occupancy(
                volume,
                level,
                Self::colours(level, tf).1,
                texels,
            )),
            (RenderMode::Full, Some(s)) => {
                let (bits, share) = Self::set_occupancy(s, &texels);
                Some((bits, Some(share)))
            }
            _ => None,
        };
        (table, skip)
    }

    /// The colour table of `mode`: per-landmark RGBA (full) or the raster's texels
    /// (position), opacity corrected for the step.
    fn colour_texels(
        mode: RenderMode,
        level: &PreparedLevel,
        tf: Option<&TfColours>,
        step: f32,
        brush: Option<&Brushed>,
    ) -> Vec<[f32; 4]> {
        use crate::tf::highlight::{highlight_landmarks, highlight_raster};
        let (landmarks, raster) = Self::colours(level, tf);
        let lit;
        let source = match (mode, brush) {
            (RenderMode::Full, None) => landmarks,
            (RenderMode::Full, Some(b)) => {
                lit = highlight_landmarks(landmarks, &b.landmarks);
                &lit
            }
            (_, None) => &raster.texels,
            // A drill-down's points are not where the level's raster is: its brushed
            // landmarks are highlighted and the raster redrawn from the landmarks.
            (_, Some(b)) if b.drilled => {
                lit = super::tf::raster_of(level, &highlight_landmarks(landmarks, &b.landmarks))
                    .texels;
                &lit
            }
            (_, Some(b)) => {
                lit = highlight_raster(raster, &b.shape).texels;
                &lit
            }
        };
        source.iter().map(|&c| corrected(c, step)).collect()
    }

    fn position(
        volume: &Volume,
        level: &PreparedLevel,
        tf: Option<&TfColours>,
        step: f32,
        brush: Option<&Brushed>,
    ) -> Self {
        let (_, r) = Self::colours(level, tf);
        let (colour_table, skip) = Self::colours_and_occupancy(
            RenderMode::Position,
            (volume, level),
            (tf, None),
            step,
            brush,
        );
        let (occupancy, skip) = skip.expect("position mode has an occupancy");
        Self {
            occupancy,
            skip,
            voxel_data: buffer(&level.voxel_positions),
            colour_table,
            raster_bounds: Vec4::new(
                r.bounds.min[0],
                r.bounds.min[1],
                r.bounds.max[0],
                r.bounds.max[1],
            ),
            raster_size: UVec4::new(r.width as u32, r.height as u32, 1, 1),
            ..Self::empty()
        }
    }

    /// The shader's parameters for this upload of `volume` under `march`, keeping what
    /// `previous` holds that no upload changes (the coarse step, the foreground box).
    fn params(
        &self,
        volume: &Volume,
        march: &MarchSettings,
        previous: &VolumeParams,
        (clip_lo, clip_hi): (Vec4, Vec4),
    ) -> VolumeParams {
        let dims = volume.dims().map(|n| n as u32);
        let s = volume.spacing();
        VolumeParams {
            dims: UVec4::new(dims[0], dims[1], dims[2], volume.channel_count() as u32),
            spacing: Vec4::new(s[0], s[1], s[2], march.step),
            march: Vec4::new(
                march.early_termination,
                1.0,
                previous.march.z,
                f32::from(u8::from(self.skip.is_some())),
            ),
            background: Vec3::from(march.background).extend(1.0),
            search: self.search,
            raster_bounds: self.raster_bounds,
            raster_size: self.raster_size,
            foreground_lo: previous.foreground_lo,
            foreground_hi: previous.foreground_hi,
            clip_lo,
            clip_hi,
        }
    }

    /// Points `m`'s storage buffers at new assets of this upload's (the old buffers are freed
    /// once nothing refers to them).
    fn assign(&self, m: &mut VolumeMaterial, buffers: &mut Assets<ShaderBuffer>) {
        m.voxel_data = buffers.add(self.voxel_data.clone());
        m.voxel_ids = buffers.add(self.voxel_ids.clone());
        m.colour_table = buffers.add(self.colour_table.clone());
        m.landmark_rows = buffers.add(self.landmark_rows.clone());
        m.landmark_graph = buffers.add(self.landmark_graph.clone());
        m.occupancy = buffers.add(self.occupancy.clone());
        m.set_offsets = buffers.add(self.set_offsets.clone());
    }

    /// `self`, or why its largest storage buffer does not fit a binding of `max_binding` bytes.
    fn fitting(self, max_binding: Option<u64>) -> anyhow::Result<Self> {
        match max_binding {
            Some(max) if self.largest_binding() > max => Err(anyhow::anyhow!(
                "the data needs a {} MiB storage binding; this device allows {} MiB",
                self.largest_binding() >> 20,
                max >> 20
            )),
            _ => Ok(self),
        }
    }

    fn largest_binding(&self) -> u64 {
        [
            &self.voxel_data,
            &self.voxel_ids,
            &self.colour_table,
            &self.landmark_rows,
            &self.landmark_graph,
            &self.occupancy,
            &self.set_offsets,
        ]
        .iter()
        .map(|b| b.data.as_ref().map_or(0, |d| d.len() as u64))
        .max()
        .unwrap_or(0)
    }
}

fn spawn_volume_box(
    mut commands: Commands,
    volume: Res<LoadedVolume>,
    mut meshes: ResMut<Assets<Mesh>>,
    mut buffers: ResMut<Assets<ShaderBuffer>>,
    mut images: ResMut<Assets<Image>>,
    mut materials: ResMut<Assets<VolumeMaterial>>,
) {
    // The box spans world 0..dims·spacing, the CPU renderer's world, so that one camera
    // means the same view in both.
    let extent = volume.world_extent();
    let empty = Upload::empty();
    let (foreground_lo, foreground_hi) = VolumeParams::foreground_box(&volume.0);
    let material = VolumeMaterial {
        params: VolumeParams {
            dims: UVec4::ZERO,
            spacing: Vec4::ONE,
            march: Vec4::new(1.0, 1.0, 0.0, 0.0),
            background: Vec4::ZERO,
            search: empty.search,
            raster_bounds: empty.raster_bounds,
            raster_size: empty.raster_size,
            foreground_lo,
            foreground_hi,
            clip_lo: Vec4::ZERO,
            clip_hi: Vec4::ZERO,
        },
        voxel_data: buffers.add(empty.voxel_data),
        voxel_ids: buffers.add(empty.voxel_ids),
        colour_table: buffers.add(empty.colour_table),
        landmark_rows: buffers.add(empty.landmark_rows),
        landmark_graph: buffers.add(empty.landmark_graph),
        occupancy: buffers.add(empty.occupancy),
        attribute_texels: images.add(empty.attribute_texels),
        set_offsets: buffers.add(empty.set_offsets),
        set_ids: images.add(empty.set_ids),
        cell_exact: false,
        // The row table is the volume's: uploaded once, read by every mode.
        voxel_rows: buffers.add(match volume.0.row_table() {
            Some(rows) => buffer(rows),
            None => placeholder(),
        }),
        masked: volume.0.foreground().is_some(),
        mode: RenderMode::Channel,
        beam: 1,
    };
    commands.spawn((
        Mesh3d(meshes.add(Cuboid::from_size(extent))),
        MeshMaterial3d(materials.add(material)),
        Transform::from_translation(extent / 2.0),
    ));
}

/// Sets the clip box uniform where it changed (touching a material re-uploads its bindings).
fn set_clip_box(
    boxes: &Query<&MeshMaterial3d<VolumeMaterial>>,
    materials: &mut Assets<VolumeMaterial>,
    (clip_lo, clip_hi): (Vec4, Vec4),
) {
    for handle in boxes {
        let stale = materials
            .get(&handle.0)
            .is_some_and(|m| m.params.clip_lo != clip_lo || m.params.clip_hi != clip_hi);
        if let Some(mut m) = materials.get_mut(&handle.0).filter(|_| stale) {
            (m.params.clip_lo, m.params.clip_hi) = (clip_lo, clip_hi);
        }
    }
}

/// Uploads a new colour table (and the cells to skip under it).
fn set_colours(
    (table, occupancy): (ShaderBuffer, Option<(ShaderBuffer, Option<f64>)>),
    boxes: &Query<&MeshMaterial3d<VolumeMaterial>>,
    buffers: &mut Assets<ShaderBuffer>,
    materials: &mut Assets<VolumeMaterial>,
) {
    for handle in boxes {
        if let Some(mut m) = materials.get_mut(&handle.0) {
            m.colour_table = buffers.add(table.clone());
            if let Some((bits, share)) = &occupancy {
                m.occupancy = buffers.add(bits.clone());
                m.params.march.w = f32::from(u8::from(share.is_some()));
            }
        }
    }
}

/// What the material's data was last uploaded for: renderer, channel, march settings (less
/// the clip box, a uniform) and full mode's search.
type ShownSettings = (RendererMode, usize, MarchSettings, NnSettings, FullSearch);

/// Rebuilds the material's GPU data when the renderer, level, channel or march settings
/// change, uploading only what the new mode reads, and only the colour table when just the TF
/// changed. A level still being built leaves the old picture in place; a level that cannot be
/// built (or does not fit a binding) is reported and the renderer falls back to the channel
/// preview.
#[allow(clippy::too_many_arguments)]
pub fn rebuild_volume_material(
    mut renderer: ResMut<RendererMode>,
    mut levels: ResMut<Levels>,
    channel: Res<DisplayedChannel>,
    march: Res<MarchSettings>,
    tf: Res<TfColours>,
    volume: Res<LoadedVolume>,
    device: Option<Res<RenderDevice>>,
    boxes: Query<&MeshMaterial3d<VolumeMaterial>>,
    (mut buffers, mut images): (ResMut<Assets<ShaderBuffer>>, ResMut<Assets<Image>>),
    mut materials: ResMut<Assets<VolumeMaterial>>,
    mut shown: Local<Option<ShownSettings>>,
    mut tf_pending: Local<bool>,
    (mut shown_state, nn, selection): (ResMut<ShownRenderer>, Res<NnSettings>, Res<Selection>),
    (search, mut exact_sets): (Res<FullSearch>, ResMut<ExactSets>),
) {
    let brush = selection.brush_on(renderer.level);
    // The clip box is a uniform: changing it uploads no data.
    let now = (
        *renderer,
        channel.0,
        MarchSettings {
            clip: None,
            ..*march
        },
        *nn,
        *search,
    );
    let (cell_exact, skip_empty) = search.cell_exact();
    let (clip_lo, clip_hi) = VolumeParams::clip_box(march.clip);
    // A TF change waits here until it can be uploaded.
    *tf_pending |= tf.is_changed() || selection.is_changed();
    if shown.is_some_and(|s| s == now) {
        set_clip_box(&boxes, &mut materials, (clip_lo, clip_hi));
        // Same data: at most the TF changed.
        if renderer.mode != RenderMode::Channel && *tf_pending && tf.level == renderer.level {
            if let Some(level) = levels.get(renderer.level) {
                let skipping = skip_empty && renderer.mode == RenderMode::Full;
                let sets = exact_sets.get(renderer.level, &level).filter(|_| skipping);
                if skipping && sets.is_none() {
                    // The skipping bits shown came from sets no longer held: upload anew.
                    *shown = None;
                    return;
                }
                let upload = Upload::colours_and_occupancy(
                    renderer.mode,
                    (&volume.0, &level),
                    (Some(&tf), sets.as_deref()),
                    march.step,
                    brush,
                );
                set_colours(upload, &boxes, &mut buffers, &mut materials);
                *tf_pending = false;
            }
        }
        return;
    }
    let vol = &volume.0;
    // The TF's colours, when they were computed for the level shown.
    let tf_here = (tf.level == renderer.level).then_some(&*tf);
    // The GPU's cell search takes the same validated parameters as the CPU's.
    let cell = nn.0;
    if let Err(e) = crate::pipeline::Backend::Cell(cell).validate() {
        error!("cannot use the NN search settings: {e}");
        return;
    }
    let limits = device.map(|d| d.limits());
    let max_side = limits
        .as_ref()
        .map_or(row_texels::MAX_SIDE, |l| l.max_texture_dimension_3d);
    let built = match renderer.mode {
        RenderMode::Channel => Ok(Upload::channel(vol, channel.0)),
        // The GPU's search needs the full maps; 2D-position mode only the chain.
        mode => match levels.request_for(mode, renderer.level) {
            Some(level) => match mode {
                RenderMode::Full => {
                    let store = levels.sets_store();
                    let Some(sets) = cell_exact
                        .then(|| exact_sets.request(renderer.level, (&volume.0, &level), store))
                        .map_or(Some(Ok(None)), SetsState::into_upload)
                    else {
                        // Still building: keep showing what is shown.
                        return;
                    };
                    sets.and_then(|sets| {
                        Upload::full(
                            (vol, &level),
                            tf_here,
                            (march.step, cell, sets.as_deref().map(|s| (s, skip_empty))),
                            brush,
                            max_side,
                        )
                        .map_err(anyhow::Error::from)
                    })
                }
                _ => Ok(Upload::position(vol, &level, tf_here, march.step, brush)),
            },
            None => match levels.state_for(mode, renderer.level) {
                LevelState::Failed(e) => Err(anyhow::anyhow!(e)),
                // Still building: keep showing what is shown.
                _ => return,
            },
        },
    };
    let built = built.and_then(|u| u.fitting(limits.map(|l| l.max_storage_buffer_binding_size)));
    let mut upload = match built {
        Ok(u) => u,
        Err(e) => {
            error!(
                "cannot show level {} in {:?} mode: {e:#}",
                renderer.level, renderer.mode
            );
            renderer.mode = RenderMode::Channel;
            // The fallback is rebuilt on the next frame.
            return;
        }
    };
    // Colours of another level are uploaded once they are recomputed for this one.
    *tf_pending = tf.level != renderer.level;
    shown_state.0 = Some(*renderer);
    *shown = Some(now);
    // Added once, not cloned per box: full mode's texels are the largest upload.
    let attribute_texels = images.add(std::mem::replace(
        &mut upload.attribute_texels,
        row_texels::placeholder(),
    ));
    let set_ids = images.add(std::mem::replace(
        &mut upload.set_ids,
        row_texels::id_placeholder(),
    ));
    for handle in &boxes {
        let Some(mut m) = materials.get_mut(&handle.0) else {
            continue;
        };
        m.params = upload.params(vol, &march, &m.params, (clip_lo, clip_hi));
        m.mode = renderer.mode;
        m.beam = cell.beam as u32;
        m.cell_exact = cell_exact;
        upload.assign(&mut m, &mut buffers);
        m.attribute_texels = attribute_texels.clone();
        m.set_ids = set_ids.clone();
    }
    log_upload(&renderer, channel.0, upload.skip);
}

/// Says what the material shows now.
fn log_upload(renderer: &RendererMode, channel: usize, skip: Option<f64>) {
    info!(
        "volume material: {:?} mode{}{}",
        renderer.mode,
        if renderer.mode == RenderMode::Channel {
            format!(", channel {channel}")
        } else {
            format!(", level {}", renderer.level)
        },
        match skip {
            Some(share) => format!(
                "; empty-space skipping: {:.1} % of cells sampled",
                100.0 * share
            ),
            None => String::new(),
        }
    );
}
