//! Figures for people: labels in an 8 × 8 bitmap font (`font8x8`, public-domain glyphs), a
//! colour map for linear errors and its colour bar.
//!
//! Figures are [`LinearImage`]s written with [`crate::image_io::save_preview`], which encodes
//! linear values as sRGB. Colours meant to be seen as given (the colour map, the label grey)
//! are therefore decoded from sRGB here, so the file shows exactly the colour map's values.

use crate::base::transfer::srgb_decode;
use crate::base::LinearImage;
use font8x8::UnicodeFonts;

/// Glyph cell in font pixels.
const GLYPH: u32 = 8;

/// Width in pixels of `text` drawn at `scale`.
pub fn text_width(text: &str, scale: u32) -> u32 {
    text.chars().count() as u32 * GLYPH * scale
}

/// Height in pixels of one line at `scale`.
pub fn line_height(scale: u32) -> u32 {
    GLYPH * scale
}

/// Draws `text` with its top-left corner at `(x, y)`, each font pixel a `scale × scale` square
/// of the display colour `srgb`; clipped to the image. Characters outside Basic Latin are drawn
/// as `?`.
pub fn draw_text(img: &mut LinearImage, x: u32, y: u32, text: &str, scale: u32, srgb: [f32; 3]) {
    let rgb = srgb.map(srgb_decode);
    for (i, ch) in text.chars().enumerate() {
        let glyph = font8x8::BASIC_FONTS.get(ch).or_else(|| font8x8::BASIC_FONTS.get('?')).unwrap_or([0; 8]);
        let x0 = x + i as u32 * GLYPH * scale;
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..GLYPH {
                // Bit 0 is the leftmost pixel.
                if bits >> col & 1 == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let (px, py) = (x0 + col * scale + dx, y + row as u32 * scale + dy);
                        if px < img.width && py < img.height {
                            img.set(px, py, rgb);
                        }
                    }
                }
            }
        }
    }
}

/// Fills a rectangle (clipped) with the display colour `srgb`.
pub fn fill(img: &mut LinearImage, x: u32, y: u32, w: u32, h: u32, srgb: [f32; 3]) {
    let rgb = srgb.map(srgb_decode);
    for py in y..(y + h).min(img.height) {
        for px in x..(x + w).min(img.width) {
            img.set(px, py, rgb);
        }
    }
}

/// Viridis at `t ∈ [0, 1]` (clamped; NaN as 0), as a display (sRGB) colour: piecewise linear
/// through nine of the map's published samples. Perceptually uniform, readable in grey, and
/// safe for the common colour-vision deficiencies.
pub fn viridis(t: f32) -> [f32; 3] {
    const STOPS: [[u8; 3]; 9] = [
        [68, 1, 84],
        [71, 45, 123],
        [59, 82, 139],
        [44, 114, 142],
        [33, 145, 140],
        [39, 173, 129],
        [92, 200, 99],
        [170, 220, 50],
        [253, 231, 37],
    ];
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let pos = t * (STOPS.len() - 1) as f32;
    let i = (pos.floor() as usize).min(STOPS.len() - 2);
    let f = pos - i as f32;
    [0, 1, 2].map(|c| (f32::from(STOPS[i][c]) * (1.0 - f) + f32::from(STOPS[i + 1][c]) * f) / 255.0)
}

/// The error tile: per pixel `|a − b|` averaged over the channels (linear, in units of sensor
/// white), shown through [`viridis`] with `full_scale` at the top of the map.
pub fn error_tile(a: &LinearImage, b: &LinearImage, full_scale: f32) -> LinearImage {
    let mut out = LinearImage::new(a.width, a.height);
    for (o, (pa, pb)) in out.data.chunks_exact_mut(3).zip(a.data.chunks_exact(3).zip(b.data.chunks_exact(3))) {
        let e = (0..3).map(|c| (pa[c] - pb[c]).abs()).sum::<f32>() / 3.0;
        o.copy_from_slice(&viridis(e / full_scale).map(srgb_decode));
    }
    out
}

/// A horizontal colour bar `w × h` for [`error_tile`] with its scale written under it: `0` at
/// the left, `full_scale` at the right, and `caption` between.
pub fn colour_bar(w: u32, h: u32, full_scale: f32, caption: &str, background: [f32; 3]) -> LinearImage {
    let text_h = line_height(1) + 4;
    let mut img = LinearImage::new(w, h + text_h);
    fill(&mut img, 0, 0, w, h + text_h, background);
    for x in 0..w {
        let rgb = viridis(x as f32 / (w.max(2) - 1) as f32).map(srgb_decode);
        for y in 0..h {
            img.set(x, y, rgb);
        }
    }
    let grey = [0.85; 3];
    draw_text(&mut img, 0, h + 3, "0", 1, grey);
    let top = format!("{full_scale}");
    draw_text(&mut img, w.saturating_sub(text_width(&top, 1)), h + 3, &top, 1, grey);
    let cx = (w.saturating_sub(text_width(caption, 1))) / 2;
    draw_text(&mut img, cx, h + 3, caption, 1, grey);
    img
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::transfer::srgb_encode;

    #[test]
    fn text_is_drawn_in_its_colour_and_clipped() {
        let mut img = LinearImage::new(40, 10);
        draw_text(&mut img, 1, 1, "1", 1, [1.0; 3]);
        // The '1' glyph's bottom bar spans six font pixels on row 6.
        let lit: Vec<u32> = (0..40).filter(|&x| img.pixel(x, 7)[0] > 0.5).collect();
        assert_eq!(lit, vec![1, 2, 3, 4, 5, 6]);
        assert_eq!(img.pixel(0, 7), [0.0; 3]);
        // Past the edge nothing is written and nothing panics.
        draw_text(&mut img, 36, 5, "WWW", 2, [1.0; 3]);
        assert_eq!(text_width("abc", 2), 48);
        assert!(img.pixel(37, 6)[0] > 0.5 || img.pixel(36, 6)[0] > 0.5, "the part inside is drawn");
    }

    #[test]
    fn the_colour_map_runs_dark_to_bright_and_the_tile_shows_it_as_given() {
        let lum = |c: [f32; 3]| 0.2126 * srgb_decode(c[0]) + 0.7152 * srgb_decode(c[1]) + 0.0722 * srgb_decode(c[2]);
        let l: Vec<f32> = (0..=10).map(|i| lum(viridis(i as f32 / 10.0))).collect();
        assert!(l.windows(2).all(|w| w[1] > w[0]), "{l:?}");
        assert_eq!(viridis(f32::NAN), viridis(0.0));
        assert_eq!(viridis(7.0), viridis(1.0));
        // An error of half the full scale shows viridis(0.5) once the preview encodes it.
        let a = LinearImage { width: 1, height: 1, data: vec![0.3, 0.3, 0.3] };
        let b = LinearImage { width: 1, height: 1, data: vec![0.25, 0.25, 0.25] };
        let tile = error_tile(&a, &b, 0.1);
        let shown = tile.pixel(0, 0).map(srgb_encode);
        let want = viridis(0.5);
        for c in 0..3 {
            assert!((shown[c] - want[c]).abs() < 1e-3, "{shown:?} vs {want:?}");
        }
    }
}
