//! A Bayer mosaic to linear RGB relative to white: black and white level from the sensor
//! profile, bilinear demosaicing (each missing colour is the mean of its nearest same-colour
//! neighbours), white balance gains, then the profile's colour matrix.

use super::profile::SensorProfile;
use crate::base::{LinearImage, Rect};

/// Demosaics a raw frame given as codes, row-major.
pub fn demosaic(raw: &[u16], width: u32, height: u32, profile: &SensorProfile, gains: [f64; 2]) -> LinearImage {
    assert_eq!(raw.len(), width as usize * height as usize);
    let mut out = LinearImage::new(width, height);
    let all = Rect { x: 0, y: 0, w: width, h: height };
    demosaic_window(raw, all, all, profile, gains, &mut out.data);
    out
}

/// Demosaics the pixels `out_rect` of a frame from the codes of the window `win` of it (frame
/// coordinates, `win` row-major in `codes`) into `out` (`out_rect` row-major, RGB). Neighbours
/// outside `win` count as missing, as those outside the frame do, so where `win` holds every
/// neighbour of `out_rect` that the frame has, the result is the whole frame's [`demosaic`],
/// value for value.
pub fn demosaic_window(
    codes: &[u16],
    win: Rect,
    out_rect: Rect,
    profile: &SensorProfile,
    gains: [f64; 2],
    out: &mut [f32],
) {
    assert_eq!(codes.len(), win.w as usize * win.h as usize);
    assert_eq!(out.len(), out_rect.w as usize * out_rect.h as usize * 3);
    let (wx0, wy0) = (i64::from(win.x), i64::from(win.y));
    let (wx1, wy1) = (wx0 + i64::from(win.w), wy0 + i64::from(win.h));
    // Every code's value relative to white, once per code of the window: through a table of the
    // codes up to the largest where that is shorter than the window (a whole frame), directly
    // otherwise (a few rows of 16-bit codes); the values are `normalise`'s either way.
    let max_code = usize::from(codes.iter().copied().max().unwrap_or(0));
    let values: Vec<f32> = if max_code < codes.len() {
        let table: Vec<f32> = (0..=max_code).map(|c| profile.normalise(c as f64)).collect();
        codes.iter().map(|&c| table[usize::from(c)]).collect()
    } else {
        codes.iter().map(|&c| profile.normalise(f64::from(c))).collect()
    };
    let cell = [
        [profile.cfa.colour_at(0, 0), profile.cfa.colour_at(1, 0)],
        [profile.cfa.colour_at(0, 1), profile.cfa.colour_at(1, 1)],
    ];
    let colour = |x: i64, y: i64| cell[(y & 1) as usize][(x & 1) as usize];
    let stride = win.w as usize;
    let wb = [gains[0] as f32, 1.0, gains[1] as f32];
    for (row, y) in (out_rect.y..out_rect.y + out_rect.h).enumerate() {
        let y = i64::from(y);
        for (col, x) in (out_rect.x..out_rect.x + out_rect.w).enumerate() {
            let x = i64::from(x);
            let mut sum = [0.0f32; 3];
            let mut count = [0u32; 3];
            let own = colour(x, y);
            // Neighbours in the order dy = -1..=1, dx = -1..=1, those outside the window
            // missing; the pixel's own colour comes from itself only.
            for dy in -1i64..=1 {
                let ny = y + dy;
                if ny < wy0 || ny >= wy1 {
                    continue;
                }
                let base = (ny - wy0) as usize * stride;
                for dx in -1i64..=1 {
                    let nx = x + dx;
                    if nx < wx0 || nx >= wx1 {
                        continue;
                    }
                    let c = colour(nx, ny);
                    if c == own && (dx != 0 || dy != 0) {
                        continue;
                    }
                    sum[c] += values[base + (nx - wx0) as usize];
                    count[c] += 1;
                }
            }
            let mut rgb = [0.0f32; 3];
            for c in 0..3 {
                rgb[c] = if count[c] > 0 { sum[c] / count[c] as f32 * wb[c] } else { 0.0 };
            }
            let i = (row * out_rect.w as usize + col) * 3;
            out[i..i + 3].copy_from_slice(&apply_matrix(profile, rgb));
        }
    }
}

/// The sensor's colour matrix (camera RGB to linear sRGB primaries) applied to `rgb`, negative
/// results clipped to 0.
pub fn apply_matrix(profile: &SensorProfile, rgb: [f32; 3]) -> [f32; 3] {
    match profile.colour_matrix {
        None => rgb,
        Some(m) => {
            let m = nalgebra::Matrix3::from_fn(|r, c| m[r][c] as f32);
            (m * nalgebra::Vector3::from(rgb)).map(|v| v.max(0.0)).into()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::profile::Cfa;

    #[test]
    fn demosaicing_a_smooth_image_recovers_it() {
        let p = SensorProfile {
            name: "t".into(),
            bits: 12,
            black_level: 256.0,
            white_level: 4095.0,
            cfa: Cfa::Rggb,
            colour_matrix: None,
        };
        let (w, h) = (32u32, 24u32);
        let truth = |x: u32, y: u32| [0.2 + 0.01 * x as f32, 0.5 - 0.01 * y as f32, 0.3 + 0.004 * (x + y) as f32];
        let raw: Vec<u16> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                let v = truth(x, y)[p.cfa.colour_at(x, y)];
                (f64::from(v) * (p.white_level - p.black_level) + p.black_level).round() as u16
            })
            .collect();
        let img = demosaic(&raw, w, h, &p, [1.0, 1.0]);
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let (got, want) = (img.pixel(x, y), truth(x, y));
                for c in 0..3 {
                    assert!((got[c] - want[c]).abs() < 2e-3, "({x},{y}) c{c}: {} vs {}", got[c], want[c]);
                }
            }
        }
        // White balance scales red and blue.
        let wb = demosaic(&raw, w, h, &p, [2.0, 0.5]);
        assert!((wb.pixel(5, 5)[0] - 2.0 * img.pixel(5, 5)[0]).abs() < 1e-5);
    }

    #[test]
    fn the_colour_matrix_maps_rows_to_outputs_and_clips_below_zero() {
        let mut p = SensorProfile {
            name: "t".into(),
            bits: 12,
            black_level: 0.0,
            white_level: 4095.0,
            cfa: Cfa::Rggb,
            colour_matrix: None,
        };
        assert_eq!(apply_matrix(&p, [0.1, 0.2, 0.3]), [0.1, 0.2, 0.3]);
        // Row r gives output channel r: out = (2 R − B, G, B − R).
        p.colour_matrix = Some([[2.0, 0.0, -1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 1.0]]);
        let out = apply_matrix(&p, [0.4, 0.2, 0.1]);
        let want = [0.7, 0.2, 0.0];
        for c in 0..3 {
            assert!((out[c] - want[c]).abs() < 1e-6, "{out:?}");
        }
    }
}
