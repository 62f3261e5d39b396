//! The contact sheet: labelled rows of equally sized tiles, each with a caption, written as an
//! 8-bit sRGB PNG (see [`crate::figure`] for the labels and the error colour map).

use crate::base::LinearImage;
use crate::figure::{self, draw_text, fill, line_height, text_width};
use crate::image_io::{self, ImageIoError};
use std::path::Path;

/// One tile and the line written under it.
pub struct Tile {
    pub image: LinearImage,
    pub caption: String,
}

/// A row: its label (written over it), column titles over its tiles if any, the tiles.
pub struct Row {
    pub label: String,
    pub titles: Vec<String>,
    pub tiles: Vec<Tile>,
}

/// Background and text colours (display values).
const BACKGROUND: [f32; 3] = [0.12; 3];
const LABEL: [f32; 3] = [0.95; 3];
const CAPTION: [f32; 3] = [0.8; 3];
const GAP: u32 = 6;

/// Nearest-neighbour resize to `w × h` (tiles only need to be looked at).
pub fn resize(img: &LinearImage, w: u32, h: u32) -> LinearImage {
    let mut out = LinearImage::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let sx = (u64::from(x) * u64::from(img.width) / u64::from(w)) as u32;
            let sy = (u64::from(y) * u64::from(img.height) / u64::from(h)) as u32;
            out.set(x, y, img.pixel(sx, sy));
        }
    }
    out
}

/// Text scale for a line that must fit in `width` pixels: 2 when it fits, else 1 (clipped).
fn scale_for(text: &str, width: u32) -> u32 {
    if text_width(text, 2) <= width {
        2
    } else {
        1
    }
}

/// Lays the rows out (each tile resized to `tile_w × tile_h`), then `footer` (the error colour
/// bar) under the last column, and saves the sheet.
pub fn save_sheet(
    path: &Path,
    rows: &[Row],
    tile_w: u32,
    tile_h: u32,
    footer: Option<&LinearImage>,
) -> Result<(), ImageIoError> {
    let cols = rows.iter().map(|r| r.tiles.len()).max().unwrap_or(1).max(1) as u32;
    let line = line_height(2);
    let row_h = |r: &Row| line + 4 + if r.titles.is_empty() { 0 } else { line + 4 } + tile_h + 4 + line + GAP;
    let footer_h = footer.map_or(0, |f| f.height + GAP);
    let w = cols * (tile_w + GAP) + GAP;
    let h = GAP + rows.iter().map(row_h).sum::<u32>() + footer_h;
    let mut sheet = LinearImage::new(w, h);
    fill(&mut sheet, 0, 0, w, h, BACKGROUND);
    let mut y = GAP;
    for row in rows {
        draw_text(&mut sheet, GAP, y, &row.label, scale_for(&row.label, w - 2 * GAP), LABEL);
        y += line + 4;
        let x_of = |c: usize| GAP + c as u32 * (tile_w + GAP);
        if !row.titles.is_empty() {
            for (c, t) in row.titles.iter().enumerate() {
                draw_text(&mut sheet, x_of(c), y + 4, t, 1, CAPTION);
            }
            y += line + 4;
        }
        for (c, tile) in row.tiles.iter().enumerate() {
            let t = resize(&tile.image, tile_w, tile_h);
            let ox = x_of(c);
            for ty in 0..tile_h {
                for tx in 0..tile_w {
                    sheet.set(ox + tx, y + ty, t.pixel(tx, ty));
                }
            }
            draw_text(&mut sheet, ox, y + tile_h + 4, &tile.caption, scale_for(&tile.caption, tile_w), CAPTION);
        }
        y += tile_h + 4 + line + GAP;
    }
    if let Some(f) = footer {
        let ox = w.saturating_sub(GAP + f.width);
        for fy in 0..f.height.min(h - y) {
            for fx in 0..f.width.min(w - ox) {
                sheet.set(ox + fx, y + fy, f.pixel(fx, fy));
            }
        }
    }
    image_io::save_preview(path, &sheet, 1.0)
}

/// The error colour bar for tiles `tile_w` wide, on the sheet's background.
pub fn error_bar(tile_w: u32, full_scale: f32) -> LinearImage {
    figure::colour_bar(tile_w, 12, full_scale, "|error|", BACKGROUND)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sheet_has_its_labels_tiles_and_bar() {
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("sheet.png");
        let mut white = LinearImage::new(10, 10);
        white.data.iter_mut().for_each(|x| *x = 1.0);
        let rows = vec![Row {
            label: "light".into(),
            titles: vec!["a".into()],
            tiles: vec![
                Tile { image: white.clone(), caption: "24.0 dB".into() },
                Tile { image: white, caption: String::new() },
            ],
        }];
        let bar = error_bar(40, 0.1);
        save_sheet(&path, &rows, 40, 30, Some(&bar)).unwrap();
        let img = image::open(&path).unwrap().to_rgb8();
        let line = line_height(2);
        assert_eq!(img.width(), 2 * (40 + GAP) + GAP);
        assert_eq!(img.height(), GAP + (line + 4) * 2 + 30 + 4 + line + GAP + bar.height + GAP);
        // The label's first glyph row holds lit pixels; the tiles are white; the bar is there.
        let lit =
            |x0: u32, y0: u32, w: u32, h: u32| (y0..y0 + h).any(|y| (x0..x0 + w).any(|x| img.get_pixel(x, y)[0] > 200));
        assert!(lit(GAP, GAP, 80, line), "label");
        let tile_top = GAP + 2 * (line + 4);
        assert_eq!(img.get_pixel(GAP + 20, tile_top + 15)[0], 255);
        assert!(lit(GAP, tile_top + 34, 40, line), "caption");
        let bar_y = tile_top + 30 + 4 + line + GAP;
        let bar_x = img.width() - GAP - 40;
        assert!(img.get_pixel(bar_x + 39, bar_y + 5)[0] > 200, "the bar's bright end");
        assert!(img.get_pixel(bar_x, bar_y + 5)[1] < 30, "the bar's dark end");
    }
}
