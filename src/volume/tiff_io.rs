//! TIFF reading: multi-page TIFF z-stacks, BigTIFF, OME-TIFF and ImageJ hyperstacks (`.tif`,
//! `.tiff`, `.btf`, `.tf8`, `.ome.tif`, `.ome.tiff`). The pages are decoded by the `tiff`
//! crate (uncompressed, LZW, deflate or PackBits, strips or tiles, either byte order); which
//! page holds which z-slice and channel is decided here, from the first page's
//! ImageDescription:
//!
//! - **OME-TIFF** (OME-XML, parsed with `roxmltree`): the first `<Image>`'s `<Pixels>` gives
//!   SizeX/Y/Z/C/T, the sample Type, DimensionOrder and the physical sizes (with their units,
//!   µm by default); its `<TiffData>` elements map planes to pages (without any, plane `i` is
//!   page `i`), planes numbered by DimensionOrder. `<Channel Name=…>` names the channels. Only
//!   one time point is read: SizeT > 1 is refused, as is a multi-file OME-TIFF.
//! - **ImageJ hyperstack** (`ImageJ=…` with `channels=C slices=Z frames=T spacing=S unit=U`):
//!   pages in ImageJ's order (channel fastest, then slice); x/y spacing from XResolution and
//!   YResolution (pixels per unit), z spacing from `spacing=`. frames > 1 is refused.
//! - **plain TIFF**: every page is one z-slice. A page with several samples per pixel
//!   (interleaved, or planar with PlanarConfiguration = 2) holds that many channels. Spacing is
//!   1, unitless (a plain TIFF's resolution is a print density, not a voxel size).
//!
//! Orientation, in every layout: x is a page's column, y its row (row 0 is the first row
//! stored; the Orientation tag is not applied, as tifffile does not), z the page order given
//! by the layout, so voxel `x + X·(y + Y·z)` is sample (row y, column x) of slice z. Samples of
//! every type (8-, 16-, 32- and 64-bit integers, 16-, 32- and 64-bit floats) become f32.
//!
//! Nothing a file claims is believed before it is checked against the file: every directory
//! and every tag value the reader reads must lie inside the file, every page's strips or tiles
//! too, and a page may not claim more samples than its compressed bytes can hold; the voxel
//! block is checked against the available memory before it is allocated.

use super::{check_allocation, SpacingUnit, Volume, VolumeError};
use ndarray::Array2;
use std::collections::HashSet;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;
use tiff::decoder::{ChunkType, Decoder, DecodingSampleType, Limits};
use tiff::tags::Tag;
use tiff::{ColorType, TiffError};

/// Which convention decided the page layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TiffLayout {
    /// One page per z-slice, samples per pixel as channels.
    Plain,
    /// OME-XML metadata; the DimensionOrder it gives (e.g. `XYCZT`).
    Ome {
        /// The Pixels' DimensionOrder.
        dimension_order: String,
    },
    /// An ImageJ hyperstack description.
    ImageJ,
}

/// What a TIFF file holds, read from its directories and metadata without decoding a pixel.
#[derive(Debug, Clone)]
pub struct TiffInfo {
    /// Grid (X, Y, Z): columns, rows, slices.
    pub dims: [usize; 3],
    /// Channels per voxel.
    pub channels: usize,
    /// Voxel spacing along x, y, z.
    pub spacing: [f32; 3],
    /// Unit of the spacing.
    pub spacing_unit: SpacingUnit,
    /// One name per channel.
    pub channel_names: Vec<String>,
    /// The stored sample type, as numpy names it (`uint16`, `float32`, …).
    pub sample_type: &'static str,
    /// Pages (image directories) in the file, used or not.
    pub pages: usize,
    /// How the pages were mapped to slices and channels.
    pub layout: TiffLayout,
}

/// Most bytes one compressed byte can expand to: deflate's format caps it near 1032:1, TIFF
/// LZW's 12-bit codes near 1365:1 (a code stands for at most one byte more than the code
/// before it), PackBits at 64:1.
const DEFLATE_RATIO: u128 = 1032;
const LZW_RATIO: u128 = 1400;
const PACKBITS_RATIO: u128 = 64;

/// The tags the reader (ours and the crate's) reads values of: each must lie in the file.
/// NewSubfileType, ImageWidth, ImageLength, BitsPerSample, Compression, Photometric,
/// ImageDescription, StripOffsets, SamplesPerPixel, RowsPerStrip, StripByteCounts,
/// X/YResolution, PlanarConfiguration, ResolutionUnit, Predictor, TileWidth, TileLength,
/// TileOffsets, TileByteCounts, ExtraSamples, SampleFormat, JPEGTables, YCbCrSubSampling.
const CHECKED_TAGS: [u16; 24] = [
    254, 256, 257, 258, 259, 262, 270, 273, 277, 278, 279, 282, 283, 284, 296, 317, 322, 323, 324,
    325, 338, 339, 347, 530,
];

fn format_error(path: &Path, message: impl Into<String>) -> VolumeError {
    VolumeError::Format {
        path: path.to_path_buf(),
        format: "TIFF",
        message: message.into(),
    }
}

fn truncated(path: &Path, message: impl std::fmt::Display) -> VolumeError {
    VolumeError::Read {
        path: path.to_path_buf(),
        message: format!("file is truncated: {message}"),
    }
}

/// A decoder error, with the page it happened on.
fn tiff_error(path: &Path, page: usize, e: TiffError) -> VolumeError {
    match e {
        TiffError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
            truncated(path, format!("page {page} ends early ({io})"))
        }
        TiffError::IoError(io) => VolumeError::Read {
            path: path.to_path_buf(),
            message: format!("page {page}: {io}"),
        },
        TiffError::UnsupportedError(u) => {
            format_error(path, format!("page {page} is not supported: {u}"))
        }
        other => format_error(path, format!("page {page}: {other}")),
    }
}

// ---------------------------------------------------------------------------------------
// The file's structure, checked before the crate reads it.

fn read_at(file: &mut File, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
    file.seek(SeekFrom::Start(offset))?;
    file.read_exact(buf)
}

/// Bytes of one value of TIFF field type `t`.
fn type_len(t: u16) -> Option<u128> {
    Some(match t {
        1 | 2 | 6 | 7 => 1,
        3 | 8 => 2,
        4 | 9 | 11 | 13 => 4,
        5 | 10 | 12 | 16..=18 => 8,
        _ => return None,
    })
}

/// Walks the chain of image directories: the header, every directory and the value of every
/// tag in [`CHECKED_TAGS`] must lie inside the file, and the chain must not loop. Returns the
/// number of pages.
fn scan_directories(path: &Path, file: &mut File, len: u64) -> Result<usize, VolumeError> {
    let io = |e: std::io::Error| VolumeError::Read {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    if len == 0 {
        return Err(truncated(path, "the file is empty"));
    }
    let mut head = [0u8; 16];
    let got = len.min(16) as usize;
    read_at(file, 0, &mut head[..got]).map_err(io)?;
    let little = match &head[..2.min(got)] {
        b"II" => true,
        b"MM" => false,
        _ => return Err(format_error(path, "it does not start with II or MM")),
    };
    let uint = |b: &[u8]| -> u64 {
        let mut a = [0u8; 8];
        if little {
            a[..b.len()].copy_from_slice(b);
            u64::from_le_bytes(a)
        } else {
            a[8 - b.len()..].copy_from_slice(b);
            u64::from_be_bytes(a)
        }
    };
    if got < 8 {
        return Err(truncated(
            path,
            format!("{len} bytes, too few for a TIFF header"),
        ));
    }
    let big = match uint(&head[2..4]) {
        42 => false,
        43 if got == 16 && uint(&head[4..6]) == 8 && uint(&head[6..8]) == 0 => true,
        43 => return Err(format_error(path, "its BigTIFF header is damaged")),
        v => {
            return Err(format_error(
                path,
                format!("version {v} (TIFF is 42, BigTIFF 43)"),
            ))
        }
    };
    let (count_len, entry_len, word) = if big { (8, 20, 8) } else { (2, 12, 4) };
    let mut offset = if big {
        uint(&head[8..16])
    } else {
        uint(&head[4..8])
    };
    let mut seen = HashSet::new();
    let mut pages = 0usize;
    while offset != 0 {
        if !seen.insert(offset) {
            return Err(format_error(
                path,
                format!("the directory of page {pages} is one already read (the chain loops)"),
            ));
        }
        let past = |what: &str, end: u128| {
            truncated(
                path,
                format!("{what} of page {pages} ends at byte {end}, past the end ({len} bytes)"),
            )
        };
        let start = offset as u128 + count_len as u128;
        if start > len as u128 {
            return Err(past("the directory", start));
        }
        let mut count = [0u8; 8];
        read_at(file, offset, &mut count[..count_len]).map_err(io)?;
        let n = uint(&count[..count_len]) as u128;
        let end = start + n * entry_len as u128 + word as u128;
        if end > len as u128 {
            return Err(past("the directory", end));
        }
        let mut entries = vec![0u8; (end - start) as usize];
        read_at(file, start as u64, &mut entries).map_err(io)?;
        let (list, next) = entries.split_at(entries.len() - word);
        for e in list.chunks_exact(entry_len) {
            let tag = uint(&e[..2]) as u16;
            if !CHECKED_TAGS.contains(&tag) {
                continue;
            }
            let kind = uint(&e[2..4]) as u16;
            let width = type_len(kind).ok_or_else(|| {
                format_error(
                    path,
                    format!("page {pages}: tag {tag} has unknown type {kind}"),
                )
            })?;
            let bytes = uint(&e[4..4 + word]) as u128 * width;
            if bytes > word as u128 {
                let at = uint(&e[4 + word..4 + 2 * word]) as u128;
                if at + bytes > len as u128 {
                    return Err(past(&format!("the value of tag {tag}"), at + bytes));
                }
            }
        }
        offset = uint(next);
        pages += 1;
    }
    if pages == 0 {
        return Err(format_error(path, "it holds no image"));
    }
    Ok(pages)
}

// ---------------------------------------------------------------------------------------
// Pages.

/// What one page holds.
#[derive(Debug, Clone, PartialEq)]
struct Page {
    width: usize,
    height: usize,
    samples: usize,
    planar: bool,
    sample: DecodingSampleType,
    /// Bytes of all its samples, decoded.
    bytes: usize,
}

impl Page {
    fn describe(&self) -> String {
        format!(
            "{}×{} with {} sample(s) of {}{}",
            self.width,
            self.height,
            self.samples,
            sample_name(self.sample),
            if self.planar { ", planar" } else { "" }
        )
    }
}

fn sample_name(t: DecodingSampleType) -> &'static str {
    use DecodingSampleType::*;
    match t {
        U8 => "uint8",
        U16 => "uint16",
        U32 => "uint32",
        U64 => "uint64",
        I8 => "int8",
        I16 => "int16",
        I32 => "int32",
        I64 => "int64",
        F16 => "float16",
        F32 => "float32",
        F64 => "float64",
    }
}

type TiffDecoder = Decoder<BufReader<File>>;

/// Reads the current page's facts, refusing what cannot be decoded faithfully and checking
/// that its strips or tiles lie in the file (`len` bytes) and can hold what it claims.
fn page_info(
    path: &Path,
    dec: &mut TiffDecoder,
    index: usize,
    len: u64,
) -> Result<Page, VolumeError> {
    let e = |err| tiff_error(path, index, err);
    let refuse = |what: String| format_error(path, format!("page {index}: {what}"));
    let (width, height) = dec.dimensions().map_err(e)?;
    let color = dec.colortype().map_err(e)?;
    let bits = color.bit_depth();
    if !matches!(bits, 8 | 16 | 32 | 64) {
        return Err(refuse(format!(
            "{bits}-bit samples are not supported (8, 16, 32 or 64 bits are)"
        )));
    }
    if matches!(
        color,
        ColorType::Palette(_) | ColorType::YCbCr(_) | ColorType::Lab(_)
    ) {
        return Err(refuse(format!("colour type {color:?} is not supported")));
    }
    let tag = |dec: &mut TiffDecoder, t: Tag| dec.find_tag_unsigned::<u16>(t).map_err(e);
    if tag(dec, Tag::PhotometricInterpretation)? == Some(0) {
        return Err(refuse(
            "photometric interpretation WhiteIsZero is not supported (the decoder would \
             invert the values)"
                .into(),
        ));
    }
    let ratio = match tag(dec, Tag::Compression)?.unwrap_or(1) {
        1 => 1,
        5 => LZW_RATIO,
        8 | 32946 => DEFLATE_RATIO,
        32773 => PACKBITS_RATIO,
        c => {
            return Err(refuse(format!(
                "compression {c} is not supported (none, LZW, deflate and PackBits are)"
            )))
        }
    };
    let planar = tag(dec, Tag::PlanarConfiguration)? == Some(2);
    let layout = dec.image_buffer_layout().map_err(e)?;
    let sample = layout
        .sample_type
        .ok_or_else(|| refuse(format!("sample format {:?}", layout.sample_format)))?;
    let (offsets, counts) = match dec.get_chunk_type() {
        ChunkType::Strip => (Tag::StripOffsets, Tag::StripByteCounts),
        ChunkType::Tile => (Tag::TileOffsets, Tag::TileByteCounts),
    };
    let offsets = dec.find_tag_unsigned_vec::<u64>(offsets).map_err(e)?;
    let counts = dec.find_tag_unsigned_vec::<u64>(counts).map_err(e)?;
    let (offsets, counts) = offsets.zip(counts).unwrap_or_default();
    let mut stored = 0u128;
    for (&at, &n) in offsets.iter().zip(&counts) {
        let end = at as u128 + n as u128;
        if end > len as u128 {
            return Err(truncated(
                path,
                format!("the data of page {index} runs to byte {end}, past the end ({len} bytes)"),
            ));
        }
        stored += n as u128;
    }
    let bytes = layout.complete_len;
    if bytes as u128 > stored * ratio {
        return Err(if ratio == 1 {
            truncated(
                path,
                format!("page {index} needs {bytes} bytes but its strips or tiles hold {stored}"),
            )
        } else {
            refuse(format!(
                "{width}×{height} samples need {bytes} bytes, more than its {stored} compressed \
                 bytes can hold"
            ))
        });
    }
    Ok(Page {
        width: width as usize,
        height: height as usize,
        samples: color.num_samples() as usize,
        planar: planar && color.num_samples() > 1,
        sample,
        bytes,
    })
}

/// The file's first-page metadata.
#[derive(Debug, Default)]
struct Metadata {
    description: Option<String>,
    /// Pixels per unit along x and y (XResolution, YResolution).
    resolution: [Option<f64>; 2],
}

fn metadata(path: &Path, dec: &mut TiffDecoder) -> Result<Metadata, VolumeError> {
    let e = |err| tiff_error(path, 0, err);
    let description = match dec.find_tag(Tag::ImageDescription).map_err(e)? {
        Some(tiff::decoder::ifd::Value::Ascii(s)) => Some(s),
        _ => None,
    };
    let mut resolution = [None; 2];
    for (r, t) in resolution
        .iter_mut()
        .zip([Tag::XResolution, Tag::YResolution])
    {
        if let Some(tiff::decoder::ifd::Value::Rational(n, d)) = dec.find_tag(t).map_err(e)? {
            *r = (n > 0 && d > 0).then(|| n as f64 / d as f64);
        }
    }
    Ok(Metadata {
        description,
        resolution,
    })
}

/// An opened file: its decoder, every page's facts and the first page's metadata.
struct Opened {
    dec: TiffDecoder,
    pages: Vec<Page>,
    metadata: Metadata,
}

fn open(path: &Path) -> Result<Opened, VolumeError> {
    let mut file = super::open_regular(path)?;
    let len = file
        .metadata()
        .map_err(|e| VolumeError::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?
        .len();
    let count = scan_directories(path, &mut file, len)?;
    file.seek(SeekFrom::Start(0))
        .map_err(|e| tiff_error(path, 0, e.into()))?;
    // Every size the crate would allocate by has been checked against the file above (tag
    // values) or is checked below (pages), so its own caps are lifted: they would refuse
    // large, valid pages.
    let mut dec = Decoder::new(BufReader::new(file))
        .map_err(|e| tiff_error(path, 0, e))?
        .with_limits(Limits::unlimited());
    let metadata = metadata(path, &mut dec)?;
    let mut pages = Vec::with_capacity(count);
    for index in 0..count {
        if index > 0 {
            dec.next_image().map_err(|e| tiff_error(path, index, e))?;
        }
        pages.push(page_info(path, &mut dec, index, len)?);
    }
    Ok(Opened {
        dec,
        pages,
        metadata,
    })
}

// ---------------------------------------------------------------------------------------
// Layouts: which page holds which slice and channels.

/// Page `page` holds slice `z`, its samples channels `channel..channel + samples`.
#[derive(Debug, Clone, Copy)]
struct Placement {
    page: usize,
    z: usize,
    channel: usize,
}

/// A layout's answer: the grid, its metadata and where every slice's channels come from.
struct Plan {
    info: TiffInfo,
    placements: Vec<Placement>,
}

fn stem_of(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let lower = name.to_ascii_lowercase();
    for ext in [".tiff", ".tif", ".btf", ".tf8"] {
        if let Some(s) = lower.strip_suffix(ext) {
            let s = s.strip_suffix(".ome").unwrap_or(s);
            return name[..s.len()].to_string();
        }
    }
    name
}

/// The NIfTI reader's default names: the file's stem, indexed when there are several.
fn default_names(path: &Path, channels: usize) -> Vec<String> {
    let stem = stem_of(path);
    if channels == 1 {
        vec![stem]
    } else {
        (0..channels).map(|c| format!("{stem}[{c}]")).collect()
    }
}

/// The first used page, after checking that every used page has its size, samples, sample
/// type and planar configuration.
fn common_page<'a>(
    path: &Path,
    pages: &'a [Page],
    used: &[Placement],
) -> Result<&'a Page, VolumeError> {
    let first = &pages[used[0].page];
    for p in used {
        let page = &pages[p.page];
        if page != first {
            return Err(VolumeError::ShapeMismatch(format!(
                "{}: page {} is {} but page {} is {}; the pages of a volume must match",
                path.display(),
                p.page,
                page.describe(),
                used[0].page,
                first.describe()
            )));
        }
    }
    Ok(first)
}

fn plain_plan(path: &Path, pages: &[Page]) -> Result<Plan, VolumeError> {
    let placements: Vec<Placement> = (0..pages.len())
        .map(|k| Placement {
            page: k,
            z: k,
            channel: 0,
        })
        .collect();
    let page = common_page(path, pages, &placements)?;
    Ok(Plan {
        info: TiffInfo {
            dims: [page.width, page.height, pages.len()],
            channels: page.samples,
            spacing: [1.0; 3],
            spacing_unit: SpacingUnit::Unitless,
            channel_names: default_names(path, page.samples),
            sample_type: sample_name(page.sample),
            pages: pages.len(),
            layout: TiffLayout::Plain,
        },
        placements,
    })
}

/// Metres per one of `unit`; `Ok(None)` for "no unit" (pixel).
fn metres_per(unit: &str) -> Result<Option<f64>, String> {
    Ok(Some(match unit.trim() {
        "m" | "meter" | "metre" => 1.0,
        "dm" => 0.1,
        "cm" => 1e-2,
        "mm" => 1e-3,
        "µm" | "μm" | "um" | "micron" | "microns" | "micrometer" | "micrometre" | "\\u00B5m" => {
            1e-6
        }
        "nm" => 1e-9,
        "Å" | "angstrom" => 1e-10,
        "pm" => 1e-12,
        "in" | "inch" => 0.0254,
        "" | "pixel" | "pixels" => return Ok(None),
        other => return Err(format!("unknown length unit {other:?}")),
    }))
}

/// Spacing in one of our units from per-axis (value, unit) pairs. An axis without a value
/// takes the first one given (x, then y, then z); with none at all the spacing is 1, unitless.
/// The unit is that of the first axis given (m and dm as m, cm, mm and inch as mm, smaller
/// units as µm); every axis is converted to it.
fn physical_spacing(axes: [Option<(f64, &str)>; 3]) -> Result<([f32; 3], SpacingUnit), String> {
    let Some(&(_, first_unit)) = axes.iter().flatten().next() else {
        return Ok(([1.0; 3], SpacingUnit::Unitless));
    };
    let (target, target_metres) = match metres_per(first_unit)? {
        None => (SpacingUnit::Unitless, None),
        Some(m) if m >= 0.1 => (SpacingUnit::M, Some(1.0)),
        Some(m) if m >= 1e-3 => (SpacingUnit::Mm, Some(1e-3)),
        Some(_) => (SpacingUnit::Um, Some(1e-6)),
    };
    let mut spacing = [0f32; 3];
    for (axis, s) in spacing.iter_mut().enumerate() {
        let (value, unit) = axes[axis]
            .or(axes.iter().flatten().next().copied())
            .expect("one");
        let value = match (metres_per(unit)?, target_metres) {
            (None, None) => value,
            (Some(m), Some(t)) if m == t => value,
            (Some(m), Some(t)) => value * m / t,
            _ => return Err("some axes have a length unit and some have none".into()),
        };
        *s = value as f32;
    }
    if let Some((_, problem)) = super::spacing_problem(spacing) {
        return Err(problem);
    }
    Ok((spacing, target))
}

/// `key=value` lines of an ImageJ description.
fn imagej_value<'a>(description: &'a str, key: &str) -> Option<&'a str> {
    description
        .lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
        .map(str::trim)
}

fn imagej_plan(path: &Path, pages: &[Page], metadata: &Metadata) -> Result<Plan, VolumeError> {
    let description = metadata.description.as_deref().unwrap_or_default();
    let bad = |message: String| format_error(path, format!("ImageJ description: {message}"));
    let count = |key: &str| -> Result<Option<usize>, VolumeError> {
        imagej_value(description, key)
            .map(|v| match v.parse::<usize>() {
                Ok(n) if n > 0 => Ok(n),
                _ => Err(bad(format!("{key}={v} is not a positive whole number"))),
            })
            .transpose()
    };
    let (channels, frames) = (
        count("channels")?.unwrap_or(1),
        count("frames")?.unwrap_or(1),
    );
    if frames > 1 {
        return Err(bad(format!(
            "frames={frames}: a time series is not supported (one time point is)"
        )));
    }
    let images = count("images")?;
    let slices = match count("slices")? {
        Some(s) => s,
        None => images.unwrap_or(pages.len()) / channels,
    };
    let planes = channels.checked_mul(slices).filter(|&p| p > 0);
    let planes = planes.ok_or_else(|| {
        bad(format!(
            "{channels} channel(s) × {slices} slice(s) make no image"
        ))
    })?;
    if images.is_some_and(|i| i != planes) || planes > pages.len() {
        return Err(bad(format!(
            "{channels} channel(s) × {slices} slice(s) = {planes} images, but the description \
             says images={} and the file has {} pages",
            images.map_or("(none)".into(), |i| i.to_string()),
            pages.len()
        )));
    }
    let samples = pages[0].samples;
    let placements: Vec<Placement> = (0..planes)
        .map(|k| Placement {
            page: k,
            z: k / channels,
            channel: k % channels * samples,
        })
        .collect();
    let page = common_page(path, pages, &placements)?;
    let unit = imagej_value(description, "unit").unwrap_or_default();
    let z = match imagej_value(description, "spacing") {
        Some(v) => Some(v.parse::<f64>().map_err(|_| bad(format!("spacing={v}")))?),
        None => None,
    };
    let [rx, ry] = metadata.resolution;
    let axes = [rx.map(|r| 1.0 / r), ry.map(|r| 1.0 / r), z].map(|v| v.map(|v| (v, unit)));
    let (spacing, spacing_unit) = physical_spacing(axes).map_err(bad)?;
    let total = channels * samples;
    Ok(Plan {
        info: TiffInfo {
            dims: [page.width, page.height, slices],
            channels: total,
            spacing,
            spacing_unit,
            channel_names: default_names(path, total),
            sample_type: sample_name(page.sample),
            pages: pages.len(),
            layout: TiffLayout::ImageJ,
        },
        placements,
    })
}

/// An element's attribute as a whole number, `None` when absent.
fn attr_count(node: roxmltree::Node, name: &str) -> Result<Option<usize>, String> {
    node.attribute(name)
        .map(|v| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| format!("{}={v:?} is not a whole number", name))
        })
        .transpose()
}

fn child<'a, 'i>(node: roxmltree::Node<'a, 'i>, name: &str) -> Option<roxmltree::Node<'a, 'i>> {
    node.children().find(|c| c.tag_name().name() == name)
}

fn children<'a, 'i>(
    node: roxmltree::Node<'a, 'i>,
    name: &'static str,
) -> impl Iterator<Item = roxmltree::Node<'a, 'i>> {
    node.children().filter(move |c| c.tag_name().name() == name)
}

/// OME's Pixels Type as the decoder's sample type.
fn ome_sample(t: &str) -> Option<DecodingSampleType> {
    use DecodingSampleType::*;
    Some(match t {
        "uint8" => U8,
        "uint16" => U16,
        "uint32" => U32,
        "int8" => I8,
        "int16" => I16,
        "int32" => I32,
        "float" => F32,
        "double" => F64,
        _ => return None,
    })
}

/// The OME sizes of the first Image, checked.
struct OmePixels<'a, 'i> {
    node: roxmltree::Node<'a, 'i>,
    /// SizeX, SizeY, SizeZ, SizeC, SizeT.
    size: [usize; 5],
    /// The three letters after XY in DimensionOrder (fastest first).
    order: [u8; 3],
    dimension_order: String,
}

fn ome_pixels<'a, 'i>(doc: &'a roxmltree::Document<'i>) -> Result<OmePixels<'a, 'i>, String> {
    let root = doc.root_element();
    if let Some(b) = child(root, "BinaryOnly") {
        return Err(format!(
            "it is a companion stub whose metadata is in {:?}; open the file with the pixels",
            b.attribute("MetadataFile").unwrap_or("another file")
        ));
    }
    let image = child(root, "Image").ok_or("no <Image> element")?;
    let node = child(image, "Pixels").ok_or("no <Pixels> element")?;
    let mut size = [0usize; 5];
    for (s, name) in size
        .iter_mut()
        .zip(["SizeX", "SizeY", "SizeZ", "SizeC", "SizeT"])
    {
        *s = attr_count(node, name)?.ok_or(format!("<Pixels> has no {name}"))?;
        if *s == 0 {
            return Err(format!("{name} is 0"));
        }
    }
    let dimension_order = node
        .attribute("DimensionOrder")
        .unwrap_or_default()
        .to_string();
    let order: [u8; 3] = match dimension_order.as_bytes() {
        [b'X', b'Y', a, b, c]
            if [a, b, c].iter().all(|l| b"ZCT".contains(l)) && a != b && b != c && a != c =>
        {
            [*a, *b, *c]
        }
        _ => {
            return Err(format!(
                "DimensionOrder {dimension_order:?} is not XY followed by Z, C and T"
            ))
        }
    };
    Ok(OmePixels {
        node,
        size,
        order,
        dimension_order,
    })
}

/// Plane number of (z, c, t) by DimensionOrder, and back.
struct PlaneOrder {
    /// Sizes of the three letters, fastest first, and which of z/c/t (0/1/2) each is.
    sizes: [usize; 3],
    which: [usize; 3],
    /// Sizes of z, c (planes per time point and slice) and t.
    zct_sizes: [usize; 3],
}

impl PlaneOrder {
    fn new(order: [u8; 3], zct: [usize; 3]) -> Self {
        let which = order.map(|l| match l {
            b'Z' => 0,
            b'C' => 1,
            _ => 2,
        });
        Self {
            sizes: which.map(|w| zct[w]),
            which,
            zct_sizes: zct,
        }
    }

    fn index(&self, zct: [usize; 3]) -> usize {
        let [a, b, c] = self.which.map(|w| zct[w]);
        a + self.sizes[0] * (b + self.sizes[1] * c)
    }

    fn zct(&self, plane: usize) -> [usize; 3] {
        let digits = [
            plane % self.sizes[0],
            plane / self.sizes[0] % self.sizes[1],
            plane / (self.sizes[0] * self.sizes[1]),
        ];
        let mut zct = [0; 3];
        for (d, w) in digits.iter().zip(self.which) {
            zct[w] = *d;
        }
        zct
    }
}

/// The page of every plane, from the `<TiffData>` elements (without any, plane `i` is page
/// `i`). `planes` is at most the page count, checked by the caller.
fn ome_plane_pages(
    path: &Path,
    pixels: &OmePixels,
    order: &PlaneOrder,
    planes: usize,
    pages: usize,
) -> Result<Vec<usize>, String> {
    let own_name = path.file_name().map(|n| n.to_string_lossy().into_owned());
    let mut plane_page: Vec<Option<usize>> = vec![None; planes];
    let tiffdata: Vec<_> = children(pixels.node, "TiffData").collect();
    if tiffdata.is_empty() {
        plane_page
            .iter_mut()
            .enumerate()
            .for_each(|(i, p)| *p = Some(i));
    }
    for td in tiffdata {
        if let Some(file) = child(td, "UUID").and_then(|u| u.attribute("FileName")) {
            if own_name.as_deref() != Some(file) {
                return Err(format!(
                    "its planes are in several files ({file:?}); only a single-file OME-TIFF \
                     is supported"
                ));
            }
        }
        let ifd = attr_count(td, "IFD")?;
        let mut first = [0usize; 3];
        for ((f, name), size) in first
            .iter_mut()
            .zip(["FirstZ", "FirstC", "FirstT"])
            .zip(order.zct_sizes)
        {
            *f = attr_count(td, name)?.unwrap_or(0);
            if *f >= size {
                return Err(format!("TiffData {name}={f} is outside 0..{size}"));
            }
        }
        let start = order.index(first);
        let count = match attr_count(td, "PlaneCount")? {
            Some(n) => n,
            None if ifd.is_some() => 1,
            None => planes - start,
        };
        if count > planes - start {
            return Err(format!(
                "a TiffData of {count} planes from plane {start} runs past the {planes} planes"
            ));
        }
        let ifd = ifd.unwrap_or(0);
        for (k, p) in plane_page[start..start + count].iter_mut().enumerate() {
            if p.is_some() {
                return Err(format!("plane {} is given two pages", start + k));
            }
            *p = Some(ifd.saturating_add(k));
        }
    }
    plane_page
        .iter()
        .enumerate()
        .map(|(i, p)| match p {
            Some(page) if *page < pages => Ok(*page),
            Some(page) => Err(format!(
                "plane {i} is page {page} but the file has {pages} pages"
            )),
            None => Err(format!("no TiffData gives plane {i} a page")),
        })
        .collect()
}

/// Channel names from the `<Channel Name=…>` elements: one per channel, or one per page's
/// samples (then indexed by sample); a missing or empty name, or a count that fits neither,
/// gives the default names.
fn ome_names(path: &Path, pixels: roxmltree::Node, channels: usize, samples: usize) -> Vec<String> {
    let given: Vec<Option<&str>> = children(pixels, "Channel")
        .map(|c| c.attribute("Name").filter(|n| !n.trim().is_empty()))
        .collect();
    let names: Vec<Option<String>> = if given.len() == channels {
        given.iter().map(|n| n.map(str::to_string)).collect()
    } else if given.len() * samples == channels {
        given
            .iter()
            .flat_map(|n| (0..samples).map(move |s| n.map(|n| format!("{n}[{s}]"))))
            .collect()
    } else {
        vec![None; channels]
    };
    names
        .into_iter()
        .zip(default_names(path, channels))
        .map(|(n, default)| n.unwrap_or(default))
        .collect()
}

/// The physical sizes of Pixels: `PhysicalSize{X,Y,Z}` with `PhysicalSize{X,Y,Z}Unit` (µm by
/// default, as the OME schema says).
fn ome_spacing(pixels: roxmltree::Node) -> Result<([f32; 3], SpacingUnit), String> {
    let mut axes = [None; 3];
    for (a, axis) in axes.iter_mut().zip(["X", "Y", "Z"]) {
        let name = format!("PhysicalSize{axis}");
        if let Some(v) = pixels.attribute(name.as_str()) {
            let value = v
                .trim()
                .parse::<f64>()
                .map_err(|_| format!("{name}={v:?} is not a number"))?;
            let unit = pixels
                .attribute(format!("{name}Unit").as_str())
                .unwrap_or("µm");
            *a = Some((value, unit));
        }
    }
    physical_spacing(axes)
}

fn ome_plan(path: &Path, pages: &[Page], xml: &str) -> Result<Plan, VolumeError> {
    let bad = |m: String| format_error(path, format!("OME-XML: {m}"));
    let doc = roxmltree::Document::parse(xml).map_err(|e| bad(format!("does not parse: {e}")))?;
    let pixels = ome_pixels(&doc).map_err(bad)?;
    let [sx, sy, sz, sc, st] = pixels.size;
    if st > 1 {
        return Err(bad(format!(
            "SizeT = {st}: a time series is not supported (one time point is)"
        )));
    }
    // The samples per page, from the page of the first TiffData (the image's first page).
    let first_page = match child(pixels.node, "TiffData") {
        Some(td) => attr_count(td, "IFD").map_err(bad)?.unwrap_or(0),
        None => 0,
    };
    let samples = pages.get(first_page).map_or(1, |p| p.samples);
    if sc % samples != 0 {
        return Err(bad(format!(
            "SizeC = {sc} is not a whole number of pages of {samples} samples"
        )));
    }
    let per_plane = sc / samples;
    let planes = match sz.checked_mul(per_plane).and_then(|p| p.checked_mul(st)) {
        Some(p) if p <= pages.len() => p,
        _ => {
            return Err(bad(format!(
                "SizeZ × SizeC × SizeT = {sz} × {sc} × {st} needs {} pages of {samples} \
                 sample(s), but the file has {}",
                sz as u128 * per_plane as u128 * st as u128,
                pages.len()
            )))
        }
    };
    let order = PlaneOrder::new(pixels.order, [sz, per_plane, st]);
    let plane_pages = ome_plane_pages(path, &pixels, &order, planes, pages.len()).map_err(bad)?;
    let placements: Vec<Placement> = plane_pages
        .iter()
        .enumerate()
        .map(|(plane, &page)| {
            let [z, c, _] = order.zct(plane);
            Placement {
                page,
                z,
                channel: c * samples,
            }
        })
        .collect();
    let page = common_page(path, pages, &placements)?;
    if (page.width, page.height, page.samples) != (sx, sy, samples) {
        return Err(bad(format!(
            "SizeX × SizeY = {sx} × {sy} with {samples} sample(s), but its pages are {}",
            page.describe()
        )));
    }
    if let Some(t) = pixels.node.attribute("Type") {
        match ome_sample(t) {
            Some(s) if s == page.sample => {}
            Some(_) => {
                return Err(bad(format!(
                    "Type {t:?}, but its pages hold {}",
                    sample_name(page.sample)
                )))
            }
            None => return Err(bad(format!("Type {t:?} is not supported"))),
        }
    }
    let (spacing, spacing_unit) = ome_spacing(pixels.node).map_err(bad)?;
    Ok(Plan {
        info: TiffInfo {
            dims: [sx, sy, sz],
            channels: sc,
            spacing,
            spacing_unit,
            channel_names: ome_names(path, pixels.node, sc, samples),
            sample_type: sample_name(page.sample),
            pages: pages.len(),
            layout: TiffLayout::Ome {
                dimension_order: pixels.dimension_order.clone(),
            },
        },
        placements,
    })
}

/// OME-XML carries the OME schema's namespace.
fn is_ome(description: &str) -> bool {
    description.trim_start().starts_with('<')
        && description.contains("openmicroscopy.org/Schemas/OME/")
}

fn plan(path: &Path, opened: &Opened) -> Result<Plan, VolumeError> {
    match opened.metadata.description.as_deref() {
        Some(d) if is_ome(d) => ome_plan(path, &opened.pages, d),
        Some(d) if d.starts_with("ImageJ=") => imagej_plan(path, &opened.pages, &opened.metadata),
        _ => plain_plan(path, &opened.pages),
    }
}

// ---------------------------------------------------------------------------------------
// Decoding.

/// Writes one decoded page (native-endian samples of `W` bytes, converted by `convert`) into
/// the voxel-major block `out` at its slice and channels.
fn place<const W: usize>(
    bytes: &[u8],
    page: &Page,
    at: Placement,
    channels: usize,
    out: &mut [f32],
    convert: impl Fn([u8; W]) -> f32,
) {
    let plane = page.width * page.height;
    let s = page.samples;
    let slice = &mut out[at.z * plane * channels..(at.z + 1) * plane * channels];
    for (i, voxel) in slice.chunks_exact_mut(channels).enumerate() {
        for (k, v) in voxel[at.channel..at.channel + s].iter_mut().enumerate() {
            let e = if page.planar {
                k * plane + i
            } else {
                i * s + k
            };
            let b: [u8; W] = bytes[e * W..e * W + W].try_into().expect("W bytes");
            *v = convert(b);
        }
    }
}

fn place_page(bytes: &[u8], page: &Page, at: Placement, channels: usize, out: &mut [f32]) {
    use DecodingSampleType::*;
    match page.sample {
        U8 => place::<1>(bytes, page, at, channels, out, |b| b[0] as f32),
        I8 => place::<1>(bytes, page, at, channels, out, |b| b[0] as i8 as f32),
        U16 => place::<2>(bytes, page, at, channels, out, |b| {
            u16::from_ne_bytes(b) as f32
        }),
        I16 => place::<2>(bytes, page, at, channels, out, |b| {
            i16::from_ne_bytes(b) as f32
        }),
        F16 => place::<2>(bytes, page, at, channels, out, |b| {
            half::f16::from_ne_bytes(b).to_f32()
        }),
        U32 => place::<4>(bytes, page, at, channels, out, |b| {
            u32::from_ne_bytes(b) as f32
        }),
        I32 => place::<4>(bytes, page, at, channels, out, |b| {
            i32::from_ne_bytes(b) as f32
        }),
        F32 => place::<4>(bytes, page, at, channels, out, f32::from_ne_bytes),
        U64 => place::<8>(bytes, page, at, channels, out, |b| {
            u64::from_ne_bytes(b) as f32
        }),
        I64 => place::<8>(bytes, page, at, channels, out, |b| {
            i64::from_ne_bytes(b) as f32
        }),
        F64 => place::<8>(bytes, page, at, channels, out, |b| {
            f64::from_ne_bytes(b) as f32
        }),
    }
}

fn sample_bytes(t: DecodingSampleType) -> usize {
    use DecodingSampleType::*;
    match t {
        U8 | I8 => 1,
        U16 | I16 | F16 => 2,
        U32 | I32 | F32 => 4,
        U64 | I64 | F64 => 8,
    }
}

/// Decodes every placed page into an N × D voxel-major block.
fn decode(path: &Path, opened: &mut Opened, plan: &Plan) -> Result<Vec<f32>, VolumeError> {
    let [x, y, z] = plan.info.dims;
    let channels = plan.info.channels;
    let page = opened.pages[plan.placements[0].page].clone();
    let values = [x, y, z, channels]
        .iter()
        .try_fold(1u128, |n, &d| n.checked_mul(d as u128));
    // The f32 block and one decoded page coexist.
    check_allocation(
        &format!(
            "{} ({x}×{y}×{z} voxels × {channels} channels of {})",
            path.display(),
            plan.info.sample_type
        ),
        values.and_then(|v| v.checked_mul(4)?.checked_add(page.bytes as u128)),
    )?;
    let values = values.expect("checked by check_allocation") as usize;
    if page.bytes != page.width * page.height * page.samples * sample_bytes(page.sample) {
        return Err(format_error(
            path,
            format!(
                "page {}: {} bytes for {}",
                plan.placements[0].page,
                page.bytes,
                page.describe()
            ),
        ));
    }
    let mut out = Vec::new();
    out.try_reserve_exact(values)
        .map_err(|e| VolumeError::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    out.resize(values, 0f32);
    let mut bytes = vec![0u8; page.bytes];
    let mut order = plan.placements.clone();
    order.sort_by_key(|p| p.page);
    for at in order {
        let e = |err| tiff_error(path, at.page, err);
        opened.dec.seek_to_image(at.page).map_err(e)?;
        opened.dec.read_image_bytes(&mut bytes).map_err(e)?;
        place_page(&bytes, &page, at, channels, &mut out);
    }
    Ok(out)
}

/// Reads a TIFF file's layout and metadata without decoding its pixels.
pub fn read_info(path: &Path) -> Result<TiffInfo, VolumeError> {
    let opened = open(path)?;
    Ok(plan(path, &opened)?.info)
}

/// Reads a TIFF, BigTIFF, OME-TIFF or ImageJ file as a volume. NaN/Inf values are an error
/// unless `replace_non_finite`, which sets them to 0.
pub fn read_volume(path: &Path, replace_non_finite: bool) -> Result<Volume, VolumeError> {
    let mut opened = open(path)?;
    let plan = plan(path, &opened)?;
    let mut values = decode(path, &mut opened, &plan)?;
    super::handle_non_finite(&mut values, replace_non_finite, path)?;
    let TiffInfo {
        dims,
        channels,
        spacing,
        spacing_unit,
        channel_names,
        ..
    } = plan.info;
    let n = values.len() / channels;
    let attributes =
        Array2::from_shape_vec((n, channels), values).expect("N×D values by construction");
    Volume::new(dims, spacing, spacing_unit, channel_names, attributes, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_numbers_follow_the_dimension_order() {
        // XYCZT: c fastest, then z.
        let o = PlaneOrder::new(*b"CZT", [4, 3, 1]);
        assert_eq!(o.index([0, 1, 0]), 1);
        assert_eq!(o.index([1, 0, 0]), 3);
        // XYZCT: z fastest, then c.
        let o = PlaneOrder::new(*b"ZCT", [4, 3, 2]);
        assert_eq!(o.index([1, 0, 0]), 1);
        assert_eq!(o.index([0, 1, 0]), 4);
        assert_eq!(o.index([0, 0, 1]), 12);
        for order in [*b"ZCT", *b"ZTC", *b"CZT", *b"CTZ", *b"TZC", *b"TCZ"] {
            let o = PlaneOrder::new(order, [4, 3, 2]);
            for p in 0..24 {
                assert_eq!(o.index(o.zct(p)), p);
            }
        }
    }

    #[test]
    fn physical_sizes_convert_to_one_unit() {
        let um = |v| Some((v, "µm"));
        assert_eq!(
            physical_spacing([um(0.5), um(0.5), um(2.0)]),
            Ok(([0.5, 0.5, 2.0], SpacingUnit::Um))
        );
        assert_eq!(
            physical_spacing([Some((250.0, "nm")), Some((0.25, "um")), Some((1.0, "µm"))]),
            Ok(([0.25, 0.25, 1.0], SpacingUnit::Um))
        );
        assert_eq!(
            physical_spacing([Some((0.1, "cm")), Some((1.0, "mm")), Some((2000.0, "µm"))]),
            Ok(([1.0, 1.0, 2.0], SpacingUnit::Mm))
        );
        // A missing axis takes the first one given; none at all is 1, unitless.
        assert_eq!(
            physical_spacing([um(0.3), None, None]),
            Ok(([0.3, 0.3, 0.3], SpacingUnit::Um))
        );
        assert_eq!(
            physical_spacing([None; 3]),
            Ok(([1.0; 3], SpacingUnit::Unitless))
        );
        assert!(physical_spacing([um(0.0), um(1.0), um(1.0)]).is_err());
        assert!(physical_spacing([um(f64::NAN), um(1.0), um(1.0)]).is_err());
        assert!(physical_spacing([Some((1.0, "furlong")), None, None]).is_err());
        assert!(physical_spacing([Some((1.0, "pixel")), um(1.0), None]).is_err());
    }

    #[test]
    fn stems_drop_the_ome_and_tiff_extensions() {
        assert_eq!(stem_of(Path::new("/a/b/scan.OME.TIFF")), "scan");
        assert_eq!(stem_of(Path::new("scan.ome.tif")), "scan");
        assert_eq!(stem_of(Path::new("stack.btf")), "stack");
        assert_eq!(stem_of(Path::new("x.tf8")), "x");
    }

    #[test]
    fn imagej_descriptions_are_key_value_lines() {
        let d = "ImageJ=1.11a\nimages=6\nchannels=2\nslices=3\nspacing=3.0\nunit=micron";
        assert_eq!(imagej_value(d, "channels"), Some("2"));
        assert_eq!(imagej_value(d, "slices"), Some("3"));
        assert_eq!(imagej_value(d, "unit"), Some("micron"));
        assert_eq!(imagej_value(d, "frames"), None);
    }
}
