//! Labelled comparison grids: renders of the same view side by side, each with a caption
//! (level, mode, frame time, PSNR), composed into one image. Used by `hsne-volume compare` and
//! by the viewer's comparison button.
//!
//! Captions are drawn with the Hack font that egui ships (`epaint_default_fonts`), rasterised
//! by ab_glyph, so the grid needs no system fonts and looks the same on every machine.

use super::RenderError;
use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use image::{Rgb, RgbImage};

/// Caption text height in pixels.
pub const CAPTION_PX: f32 = 14.0;
/// Space around cells and between caption lines, in pixels.
const PAD: u32 = 6;
const BACKGROUND: Rgb<u8> = Rgb([24, 24, 28]);
const INK: [f32; 3] = [235.0, 235.0, 235.0];

/// One cell of a grid: an image and the caption lines drawn under it.
#[derive(Debug, Clone)]
pub struct GridCell {
    /// The render.
    pub image: RgbImage,
    /// Caption, one entry per line.
    pub caption: Vec<String>,
}

fn font() -> FontRef<'static> {
    FontRef::try_from_slice(epaint_default_fonts::HACK_REGULAR).expect("the font egui ships parses")
}

/// Draws `text` with its top-left corner at (`x`, `y`), `px` pixels high, blending `colour`
/// by the glyph coverage; what falls outside the image is clipped.
pub fn draw_text(image: &mut RgbImage, x: i32, y: i32, px: f32, text: &str, colour: [f32; 3]) {
    let font = font();
    let scaled = font.as_scaled(PxScale::from(px));
    let mut caret = x as f32;
    let baseline = y as f32 + scaled.ascent();
    let (w, h) = image.dimensions();
    let mut previous = None;
    for ch in text.chars() {
        let id = scaled.glyph_id(ch);
        if let Some(p) = previous {
            caret += scaled.kern(p, id);
        }
        let glyph = id.with_scale_and_position(px, ab_glyph::point(caret, baseline));
        caret += scaled.h_advance(id);
        previous = Some(id);
        let Some(outline) = font.outline_glyph(glyph) else {
            continue;
        };
        let b = outline.px_bounds();
        outline.draw(|gx, gy, coverage| {
            let (px_x, px_y) = (b.min.x as i32 + gx as i32, b.min.y as i32 + gy as i32);
            if px_x < 0 || px_y < 0 || px_x >= w as i32 || px_y >= h as i32 {
                return;
            }
            let p = image.get_pixel_mut(px_x as u32, px_y as u32);
            let a = coverage.clamp(0.0, 1.0);
            for (c, ink) in p.0.iter_mut().zip(colour) {
                *c = (*c as f32 * (1.0 - a) + ink * a).round() as u8;
            }
        });
    }
}

/// Width in pixels of `text` at `px` pixels high.
pub fn text_width(text: &str, px: f32) -> f32 {
    let font = font();
    let scaled = font.as_scaled(PxScale::from(px));
    text.chars()
        .map(|c| scaled.h_advance(scaled.glyph_id(c)))
        .sum()
}

/// Composes `cells` row by row into a grid of `columns` columns, each cell's caption under
/// its image. Cells may differ in size; every slot takes the largest.
pub fn compose(cells: &[GridCell], columns: usize) -> Result<RgbImage, RenderError> {
    if cells.is_empty() || columns == 0 {
        return Err(RenderError::BadSettings(
            "a comparison grid needs at least one cell and one column".into(),
        ));
    }
    let lines = cells.iter().map(|c| c.caption.len()).max().unwrap_or(0) as u32;
    let line_h = CAPTION_PX.ceil() as u32 + 2;
    let cell_w = cells
        .iter()
        .map(|c| {
            let captions = c
                .caption
                .iter()
                .map(|l| text_width(l, CAPTION_PX).ceil() as u32)
                .max()
                .unwrap_or(0);
            c.image.width().max(captions)
        })
        .max()
        .unwrap_or(1);
    let image_h = cells.iter().map(|c| c.image.height()).max().unwrap_or(1);
    let cell_h = image_h + lines * line_h + PAD;
    let columns = columns.min(cells.len());
    let rows = cells.len().div_ceil(columns);
    let width = PAD + columns as u32 * (cell_w + PAD);
    let height = PAD + rows as u32 * (cell_h + PAD);
    let mut out = RgbImage::from_pixel(width, height, BACKGROUND);
    for (i, cell) in cells.iter().enumerate() {
        let (r, c) = ((i / columns) as u32, (i % columns) as u32);
        let (x0, y0) = (PAD + c * (cell_w + PAD), PAD + r * (cell_h + PAD));
        image::imageops::replace(&mut out, &cell.image, x0 as i64, y0 as i64);
        for (l, line) in cell.caption.iter().enumerate() {
            let y = y0 + image_h + 2 + l as u32 * line_h;
            draw_text(&mut out, x0 as i32, y as i32, CAPTION_PX, line, INK);
        }
    }
    Ok(out)
}

/// Where a single render of the grid is written.
pub fn cell_path(grid: &std::path::Path, level: usize, mode: &str) -> std::path::PathBuf {
    let stem = grid
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "compare".into());
    grid.with_file_name(format!("{stem}-level{level}-{mode}.png"))
}

/// A PSNR for a caption: "∞ dB" for identical images.
pub fn format_db(p: f64) -> String {
    if p.is_finite() {
        format!("{p:.1} dB")
    } else {
        "∞ dB (identical)".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn captions_are_drawn_and_cells_placed() {
        let red = RgbImage::from_pixel(40, 30, Rgb([255, 0, 0]));
        let blue = RgbImage::from_pixel(40, 30, Rgb([0, 0, 255]));
        let cells = [
            GridCell {
                image: red,
                caption: vec!["level 1 full".into()],
            },
            GridCell {
                image: blue,
                caption: vec!["level 1 position".into(), "12.5 dB".into()],
            },
        ];
        let grid = compose(&cells, 2).unwrap();
        // Both images sit at the top of their slots.
        assert_eq!(grid.get_pixel(PAD + 5, PAD + 5).0, [255, 0, 0]);
        let second_x = grid.width() - PAD - 5;
        let slot_w = (grid.width() - 3 * PAD) / 2;
        assert_eq!(
            grid.get_pixel(PAD + slot_w + PAD + 5, PAD + 5).0,
            [0, 0, 255]
        );
        assert!(second_x > PAD + slot_w);
        // Captions put light pixels under the images.
        let caption_rows = PAD + 30..grid.height();
        let lit = caption_rows
            .flat_map(|y| (0..grid.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| grid.get_pixel(x, y).0[0] > 150 && grid.get_pixel(x, y).0[2] > 150)
            .count();
        assert!(lit > 50, "only {lit} caption pixels");
        assert!(compose(&[], 2).is_err());
    }

    #[test]
    fn text_outside_the_image_is_clipped() {
        let mut img = RgbImage::new(10, 10);
        draw_text(&mut img, -50, -50, 40.0, "clipped", INK);
        draw_text(&mut img, 8, 8, 40.0, "W", INK);
        assert!(text_width("abc", 14.0) > text_width("a", 14.0));
    }
}
