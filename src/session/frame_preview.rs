//! A small picture of the whole frame, kept in a packed frame that stores only some regions
//! ([`super::packed_frame`]), so that thumbnails show the scene around the target and the ball
//! rather than black.
//!
//! Each `scale × scale` block of the frame (`scale` even) is averaged over four 2 × 2 cells
//! spread over it, at even offsets so that each cell of a mosaic is one whole colour-filter cell:
//! each colour is averaged over its own sites, then white-balanced and put through the sensor's
//! colour matrix, as a demosaic would. The result is kept as 8-bit sRGB codes. Averaging every
//! pixel of a 2592×1944 frame took 13 ms a capture; four cells a block, 3.9 ms. The preview is
//! for display only: nothing is relit from it.

use super::packed_frame::Source;
use crate::base::transfer::{srgb8_table, srgb_decode};
use crate::base::LinearImage;
use crate::sensor::mosaic::apply_matrix;

/// The preview's longest side at most.
pub const SIDE: u32 = 256;

/// The block side for a `width × height` frame: even, at least 8 (so the preview holds at most
/// a 64th of the frame's pixels), and the preview's longest side ≤ [`SIDE`].
pub fn scale(width: u32, height: u32) -> u32 {
    width.max(height).div_ceil(SIDE).max(8).next_multiple_of(2)
}

/// The preview's size (whole blocks; at least one pixel each way).
pub fn size(width: u32, height: u32, scale: u32) -> (u32, u32) {
    ((width / scale).max(1), (height / scale).max(1))
}

/// The preview of `source`, interleaved 8-bit sRGB codes.
pub fn codes(source: &Source<'_>, scale: u32) -> Vec<u16> {
    let (width, height) = source.size();
    let (pw, ph) = size(width, height, scale);
    // A linear value's 8-bit code, `round(255 · srgb_encode(v))`: how many of the codes' rounding
    // edges lie at or below it (no power function a pixel).
    let edges: Vec<f32> = (0..255).map(|c| srgb_decode((c as f32 + 0.5) / 255.0)).collect();
    let encode = |v: f32| edges.partition_point(|&e| e <= v) as u16;
    let inside = |&(x, y): &(u32, u32)| x < width && y < height;
    let at = |x: u32, y: u32| y as usize * width as usize + x as usize;
    let mut out = Vec::with_capacity(pw as usize * ph as usize * 3);
    for py in 0..ph {
        for px in 0..pw {
            let mut sum = [0.0f32; 3];
            let mut count = [0u32; 3];
            let block = cells(px * scale, py * scale, scale).filter(inside);
            let rgb = match source {
                Source::Rgb(img) => {
                    for (x, y) in block {
                        for (s, v) in sum.iter_mut().zip(&img.data[at(x, y) * 3..][..3]) {
                            *s += v;
                        }
                        count[0] += 1;
                    }
                    sum.map(|s| s / count[0].max(1) as f32)
                }
                Source::Bayer(raw) => {
                    let p = &raw.profile;
                    let (black, inv) = (p.black_level as f32, 1.0 / (p.white_level - p.black_level) as f32);
                    for (x, y) in block {
                        let c = p.cfa.colour_at(x, y);
                        sum[c] += ((f32::from(raw.codes[at(x, y)]) - black) * inv).clamp(0.0, 1.0);
                        count[c] += 1;
                    }
                    let mean = |c: usize| if count[c] > 0 { sum[c] / count[c] as f32 } else { 0.0 };
                    apply_matrix(p, [mean(0) * raw.gains[0] as f32, mean(1), mean(2) * raw.gains[1] as f32])
                }
            };
            out.extend(rgb.map(encode));
        }
    }
    out
}

/// The pixels a block at `(x0, y0)` is averaged over: the 2 × 2 cells at its corner, half-way
/// across, half-way down and both (even offsets; one cell when `scale` is 2).
fn cells(x0: u32, y0: u32, scale: u32) -> impl Iterator<Item = (u32, u32)> {
    let half = (scale / 2) & !1;
    let corners = if half == 0 { 1 } else { 4 };
    (0..corners).flat_map(move |q| {
        let (ox, oy) = (half * (q % 2), half * (q / 2));
        (0..4).map(move |i| (x0 + ox + i % 2, y0 + oy + i / 2))
    })
}

/// The whole frame from its preview's codes: each pixel its block's value (edges take the last
/// block's).
pub fn expand(codes: &[u16], width: u32, height: u32, scale: u32) -> LinearImage {
    let (pw, ph) = size(width, height, scale);
    assert_eq!(codes.len(), pw as usize * ph as usize * 3);
    let table = srgb8_table();
    let mut img = LinearImage::new(width, height);
    for y in 0..height {
        let py = (y / scale).min(ph - 1) as usize;
        for x in 0..width {
            let px = (x / scale).min(pw - 1) as usize;
            let src = &codes[(py * pw as usize + px) * 3..][..3];
            let at = (y as usize * width as usize + x as usize) * 3;
            for c in 0..3 {
                img.data[at + c] = table[usize::from(src[c]).min(255)];
            }
        }
    }
    img
}
