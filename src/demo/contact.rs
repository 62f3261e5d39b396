//! The contact sheet: rows of equally sized tiles, written as an 8-bit sRGB PNG.

use crate::image_io::{self, ImageIoError, LinearImage};
use std::path::Path;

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

/// `|a − b| · gain`, per channel.
pub fn error_map(a: &LinearImage, b: &LinearImage, gain: f32) -> LinearImage {
    LinearImage { data: a.data.iter().zip(&b.data).map(|(x, y)| (x - y).abs() * gain).collect(), ..a.clone() }
}

/// Lays `rows` of tiles (each resized to `tile_w × tile_h`) on a grey background and saves them.
pub fn save_sheet(path: &Path, rows: &[Vec<LinearImage>], tile_w: u32, tile_h: u32) -> Result<(), ImageIoError> {
    let gap = 4;
    let cols = rows.iter().map(Vec::len).max().unwrap_or(1) as u32;
    let (w, h) = (cols * (tile_w + gap) + gap, rows.len() as u32 * (tile_h + gap) + gap);
    let mut sheet = LinearImage::new(w, h);
    sheet.data.iter_mut().for_each(|x| *x = 0.05);
    for (r, row) in rows.iter().enumerate() {
        for (c, tile) in row.iter().enumerate() {
            let t = resize(tile, tile_w, tile_h);
            let (ox, oy) = (gap + c as u32 * (tile_w + gap), gap + r as u32 * (tile_h + gap));
            for y in 0..tile_h {
                for x in 0..tile_w {
                    sheet.set(ox + x, oy + y, t.pixel(x, y));
                }
            }
        }
    }
    image_io::save_preview(path, &sheet, 1.0)
}
