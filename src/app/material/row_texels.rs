//! A table of N rows × D f32 values as one 3D texture of RGBA32F texels, read by the shader
//! with `textureLoad` (exact f32, no filtering).
//!
//! Why a texture: a storage binding holds at most the device's
//! `max_storage_buffer_binding_size`, 128 MiB under wgpu's defaults, and the N × D attribute
//! block of full-data mode outgrows it early (the thesis-size 194×175×175 × 26 volume is
//! 618 MB of f32). A texture has no byte limit per binding, only a limit per dimension
//! (`max_texture_dimension_3d`, 2048 under wgpu's defaults), so the same table fits as
//! 2048 × 2048 × 10 texels.
//!
//! Layout: row r's channels 4g … 4g+3 are texel t = r·G + g, with G = ⌈D / 4⌉ texels per row
//! (the last one zero-padded). Texel t sits at (t mod W, ⌊t / W⌋ mod H, ⌊t / (W·H)⌋), and the
//! shader reads W and H from `textureDimensions`. Texel indices are u32 in the shader, so a
//! table of more than 2³² − 1 texels is refused, as is one whose depth exceeds the limit.

use bevy::asset::RenderAssetUsages;
use bevy::image::Image;
use bevy::render::render_resource::{Extent3d, TextureDimension, TextureFormat};

/// Channels per texel (RGBA).
const LANES: usize = 4;
/// Bytes per texel (four f32).
const TEXEL_BYTES: usize = LANES * 4;
/// The widest row of texels used even where the device allows more: wgpu's default
/// `max_texture_dimension_3d`, so one layout serves every device that meets the defaults.
pub const MAX_SIDE: u32 = 2048;

/// Why a table cannot become a texture.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum RowTexelsError {
    /// More texels than the shader's u32 indices reach, or than a texture of the device's
    /// largest side holds.
    #[error(
        "{rows} rows × {channels} channels need {texels} RGBA32F texels; a 3D texture of side \
         {side} holds {capacity}"
    )]
    TooLarge {
        /// Rows of the table.
        rows: usize,
        /// Values per row.
        channels: usize,
        /// Texels the table needs.
        texels: u64,
        /// The side used (the device's 3D limit, at most [`MAX_SIDE`]).
        side: u32,
        /// Texels such a texture holds, capped at the shader's index range.
        capacity: u64,
    },
    /// A list of ids larger than a texture of the device's largest side holds.
    #[error(
        "{ids} ids need {texels} RGBA32Uint texels; a 3D texture of side {side} holds \
         {capacity}"
    )]
    IdsTooLarge {
        /// Ids in the list.
        ids: usize,
        /// Texels they need (four ids each).
        texels: u64,
        /// The side used (the device's 3D limit, at most [`MAX_SIDE`]).
        side: u32,
        /// Texels such a texture holds, capped at the shader's index range.
        capacity: u64,
    },
    /// The values do not form whole rows of `channels`.
    #[error("{len} values are not whole rows of {channels} channels")]
    NotRows {
        /// Values given.
        len: usize,
        /// Values per row.
        channels: usize,
    },
}

/// Texels per row: ⌈D / 4⌉ (at least 1).
pub fn texels_per_row(channels: usize) -> usize {
    channels.div_ceil(LANES).max(1)
}

/// The texture's (W, H, depth) for `texels` texels with sides at most `max_side`: rows of W
/// texels fill a layer of H rows before the next layer starts.
pub fn extent(texels: u64, max_side: u32) -> Option<[u32; 3]> {
    let side = u64::from(max_side.clamp(1, MAX_SIDE));
    if texels > u64::from(u32::MAX) {
        return None;
    }
    let texels = texels.max(1);
    let w = texels.min(side);
    let h = texels.div_ceil(w).min(side);
    let depth = texels.div_ceil(w * h);
    (depth <= side).then_some([w as u32, h as u32, depth as u32])
}

/// `values` (rows of `channels` f32) as a 3D RGBA32F image laid out as the module says, for
/// a device whose 3D textures have sides up to `max_side`.
pub fn row_texels(values: &[f32], channels: usize, max_side: u32) -> Result<Image, RowTexelsError> {
    if channels == 0 || !values.len().is_multiple_of(channels) {
        return Err(RowTexelsError::NotRows {
            len: values.len(),
            channels,
        });
    }
    let rows = values.len() / channels;
    let per_row = texels_per_row(channels);
    let texels = (rows * per_row) as u64;
    let side = max_side.clamp(1, MAX_SIDE);
    let [w, h, depth] = extent(texels, side).ok_or(RowTexelsError::TooLarge {
        rows,
        channels,
        texels,
        side,
        capacity: (u64::from(side).pow(3)).min(u64::from(u32::MAX)),
    })?;
    let mut data = vec![0u8; w as usize * h as usize * depth as usize * TEXEL_BYTES];
    let row_bytes = per_row * TEXEL_BYTES;
    for (row, dst) in values
        .chunks_exact(channels)
        .zip(data.chunks_exact_mut(row_bytes))
    {
        dst[..channels * 4].copy_from_slice(bytemuck::cast_slice(row));
    }
    Ok(image_3d([w, h, depth], data, TextureFormat::Rgba32Float))
}

/// A 3D image of `size` texels holding `data`, for the render world only.
fn image_3d([width, height, depth]: [u32; 3], data: Vec<u8>, format: TextureFormat) -> Image {
    Image::new(
        Extent3d {
            width,
            height,
            depth_or_array_layers: depth,
        },
        TextureDimension::D3,
        data,
        format,
        RenderAssetUsages::RENDER_WORLD,
    )
}

/// A list of u32 ids as a 3D RGBA32Uint image, four ids a texel: id i is lane i mod 4 of
/// texel ⌊i / 4⌋, laid out as the module says (cell-exact full mode's set entries, which
/// outgrow a storage binding first: 306 MiB at level 1 of MNI152 at --downsample 4).
pub fn id_texels(ids: &[u32], max_side: u32) -> Result<Image, RowTexelsError> {
    let texels = ids.len().div_ceil(LANES) as u64;
    let side = max_side.clamp(1, MAX_SIDE);
    let [w, h, depth] = extent(texels, side).ok_or(RowTexelsError::IdsTooLarge {
        ids: ids.len(),
        texels,
        side,
        capacity: (u64::from(side).pow(3)).min(u64::from(u32::MAX)),
    })?;
    let mut data = vec![0u8; w as usize * h as usize * depth as usize * TEXEL_BYTES];
    data[..ids.len() * 4].copy_from_slice(bytemuck::cast_slice(ids));
    Ok(image_3d([w, h, depth], data, TextureFormat::Rgba32Uint))
}

/// One zero RGBA32Uint texel: the id binding of the modes that read no ids.
pub fn id_placeholder() -> Image {
    image_3d([1, 1, 1], vec![0u8; TEXEL_BYTES], TextureFormat::Rgba32Uint)
}

/// One zero texel: the binding of the modes that read no rows.
pub fn placeholder() -> Image {
    image_3d(
        [1, 1, 1],
        vec![0u8; TEXEL_BYTES],
        TextureFormat::Rgba32Float,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Channel `c` of row `r` read back the way the shader reads it.
    fn read(image: &Image, channels: usize, r: usize, c: usize) -> f32 {
        let size = image.texture_descriptor.size;
        let (w, h) = (size.width as usize, size.height as usize);
        let t = r * texels_per_row(channels) + c / LANES;
        let (x, y, z) = (t % w, (t / w) % h, t / (w * h));
        let at = ((z * h + y) * w + x) * TEXEL_BYTES + (c % LANES) * 4;
        let bytes = image.data.as_ref().expect("the image keeps its data");
        f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap())
    }

    #[test]
    fn every_value_is_where_the_shader_reads_it() {
        // D = 1, 4, 5 and 26 (the last texel padded), a table wider than one texel row,
        // sides as small as 3 and 4 to force several layers.
        for (rows, channels, side) in [(7, 1, 2048), (50, 4, 4), (13, 5, 3), (300, 26, 16)] {
            let values: Vec<f32> = (0..rows * channels)
                .map(|i| (i as f32) * 0.37 - 11.0)
                .collect();
            let image = row_texels(&values, channels, side).unwrap();
            let size = image.texture_descriptor.size;
            assert!(
                size.width <= side && size.height <= side && size.depth_or_array_layers <= side
            );
            for r in 0..rows {
                for c in 0..channels {
                    assert_eq!(read(&image, channels, r, c), values[r * channels + c]);
                }
            }
        }
    }

    #[test]
    fn every_id_is_where_the_shader_reads_it() {
        for (len, side) in [(0, 2048), (1, 2048), (7, 2), (61, 3)] {
            let ids: Vec<u32> = (0..len as u32).map(|i| i * 2_654_435_761).collect();
            let image = id_texels(&ids, side).unwrap();
            assert_eq!(image.texture_descriptor.format, TextureFormat::Rgba32Uint);
            let size = image.texture_descriptor.size;
            let (w, h) = (size.width as usize, size.height as usize);
            let bytes = image.data.as_ref().unwrap();
            for (i, &id) in ids.iter().enumerate() {
                let t = i / LANES;
                let (x, y, z) = (t % w, (t / w) % h, t / (w * h));
                let at = ((z * h + y) * w + x) * TEXEL_BYTES + (i % LANES) * 4;
                assert_eq!(
                    u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()),
                    id
                );
            }
        }
        let e = id_texels(&[0; 33], 2).unwrap_err();
        assert!(
            e.to_string().contains("33 ids need 9 RGBA32Uint texels"),
            "{e}"
        );
        assert_eq!(
            id_placeholder().texture_descriptor.format,
            TextureFormat::Rgba32Uint
        );
    }

    #[test]
    fn the_thesis_size_attributes_fit_wgpus_default_limits() {
        // 194 × 175 × 175 voxels × 26 channels: 618 MB of f32, above wgpu's default storage
        // binding (128 MiB), is 7 texels a voxel in a 2048 × 2048 × 10 texture.
        let defaults = bevy::render::settings::WgpuLimits::default();
        let voxels: u64 = 194 * 175 * 175;
        assert!(voxels * 26 * 4 > defaults.max_storage_buffer_binding_size);
        let texels = voxels * texels_per_row(26) as u64;
        assert_eq!(
            extent(texels, defaults.max_texture_dimension_3d),
            Some([2048, 2048, 10])
        );
    }

    #[test]
    fn tables_beyond_the_limits_are_refused() {
        assert_eq!(extent(9, 2), None);
        assert_eq!(extent(8, 2), Some([2, 2, 2]));
        assert_eq!(extent(u64::from(u32::MAX) + 1, MAX_SIDE), None);
        assert_eq!(extent(0, MAX_SIDE), Some([1, 1, 1]));
        let e = row_texels(&[0.0; 36], 4, 2).unwrap_err();
        assert!(
            matches!(e, RowTexelsError::TooLarge { texels: 9, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("9 RGBA32F texels"), "{e}");
        assert_eq!(
            row_texels(&[0.0; 7], 2, MAX_SIDE).unwrap_err(),
            RowTexelsError::NotRows {
                len: 7,
                channels: 2
            }
        );
        assert!(row_texels(&[], 0, MAX_SIDE).is_err());
    }
}
