//! Turning camera buffers into linear RGB relative to white.
//!
//! * Raw Bayer (8- or 16-bit little-endian containers): black/white level from the sensor
//!   profile, bilinear demosaicing (each missing colour is the mean of its nearest same-colour
//!   neighbours), white balance gains, then the profile's colour matrix.
//! * YUYV 4:2:2 (BT.601, limited range) and MJPEG: decoded to sRGB-encoded RGB, then linearised.

use super::sensor_profile::SensorProfile;
use crate::base::transfer::srgb8_table;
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

/// Packed 24-bit RGB (`bgr`: bytes in B, G, R order), sRGB-encoded, rows `stride` bytes apart, to
/// linear RGB.
pub fn rgb24(buf: &[u8], width: u32, height: u32, stride: usize, bgr: bool) -> Option<LinearImage> {
    let row = width as usize * 3;
    if height == 0 || stride < row || buf.len() < stride * (height as usize - 1) + row {
        return None;
    }
    let table = srgb8_table();
    let mut out = LinearImage::new(width, height);
    for y in 0..height as usize {
        let src = &buf[y * stride..y * stride + row];
        let dst = &mut out.data[y * row..(y + 1) * row];
        for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(3)) {
            let (r, g, b) = if bgr { (s[2], s[1], s[0]) } else { (s[0], s[1], s[2]) };
            d.copy_from_slice(&[table[r as usize], table[g as usize], table[b as usize]]);
        }
    }
    Some(out)
}

/// YUYV 4:2:2, BT.601 limited range, to linear RGB.
pub fn yuyv(buf: &[u8], width: u32, height: u32) -> Option<LinearImage> {
    if buf.len() < width as usize * height as usize * 2 || !width.is_multiple_of(2) {
        return None;
    }
    let table = srgb8_table();
    let mut out = LinearImage::new(width, height);
    let to8 = |v: f32| table[v.round().clamp(0.0, 255.0) as usize];
    for y in 0..height {
        for x in (0..width).step_by(2) {
            let i = ((y * width + x) * 2) as usize;
            let (y0, u, y1, v) = (buf[i], buf[i + 1], buf[i + 2], buf[i + 3]);
            for (dx, luma) in [(0, y0), (1, y1)] {
                let c = 1.164 * (f32::from(luma) - 16.0);
                let (d, e) = (f32::from(u) - 128.0, f32::from(v) - 128.0);
                let rgb = [to8(c + 1.596 * e), to8(c - 0.392 * d - 0.813 * e), to8(c + 2.017 * d)];
                out.set(x + dx, y, rgb);
            }
        }
    }
    Some(out)
}

/// MJPEG (a JPEG per frame) to linear RGB.
pub fn mjpeg(buf: &[u8]) -> Result<LinearImage, image::ImageError> {
    let img = image::load_from_memory_with_format(buf, image::ImageFormat::Jpeg)?.to_rgb8();
    let table = srgb8_table();
    Ok(LinearImage {
        width: img.width(),
        height: img.height(),
        data: img.as_raw().iter().map(|&v| table[v as usize]).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::sensor_profile::Cfa;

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

    #[test]
    fn rgb24_decodes_both_byte_orders_and_skips_row_padding() {
        // 2 × 2, rows padded to 8 bytes: red, green / blue, white.
        let rows = [[255u8, 0, 0, 0, 255, 0, 9, 9], [0, 0, 255, 255, 255, 255, 9, 9]];
        let buf: Vec<u8> = rows.concat();
        let img = rgb24(&buf, 2, 2, 8, false).unwrap();
        assert_eq!(img.pixel(0, 0), [1.0, 0.0, 0.0]);
        assert_eq!(img.pixel(1, 0), [0.0, 1.0, 0.0]);
        assert_eq!(img.pixel(0, 1), [0.0, 0.0, 1.0]);
        assert_eq!(img.pixel(1, 1), [1.0, 1.0, 1.0]);
        let swapped = rgb24(&buf, 2, 2, 8, true).unwrap();
        assert_eq!(swapped.pixel(0, 0), [0.0, 0.0, 1.0]);
        assert!(rgb24(&buf[..13], 2, 2, 8, false).is_none());
        assert!(rgb24(&buf, 2, 2, 5, false).is_none());
    }

    #[test]
    fn yuyv_grey_and_mjpeg_decode() {
        // Y = 126 (mid grey in limited range), no chroma.
        let buf = [126u8, 128, 126, 128].repeat(8);
        let img = yuyv(&buf, 4, 4).unwrap();
        let p = img.pixel(1, 2);
        assert!((p[0] - p[1]).abs() < 1e-6 && (p[1] - p[2]).abs() < 1e-6);
        assert!((p[0] - crate::base::transfer::srgb_decode(128.0 / 255.0)).abs() < 0.01);
        assert!(yuyv(&buf[..10], 4, 4).is_none());
        let mut jpeg = Vec::new();
        image::RgbImage::from_pixel(8, 8, image::Rgb([200, 200, 200]))
            .write_to(&mut std::io::Cursor::new(&mut jpeg), image::ImageFormat::Jpeg)
            .unwrap();
        let j = mjpeg(&jpeg).unwrap();
        assert!((j.pixel(3, 3)[0] - crate::base::transfer::srgb_decode(200.0 / 255.0)).abs() < 0.02);
        assert!(mjpeg(&jpeg[..20]).is_err());
    }
}

/// How raw samples are packed in a buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawPacking {
    /// One byte per sample.
    Eight,
    /// Little-endian 16-bit containers (10/12/16-bit data).
    Sixteen,
    /// MIPI CSI-2 packed 10-bit: four samples in five bytes.
    Csi2P10,
    /// MIPI CSI-2 packed 12-bit: two samples in three bytes.
    Csi2P12,
}

/// Unpacks `height` rows of `width` raw samples with row stride `stride` bytes.
pub fn unpack_raw(buf: &[u8], width: u32, height: u32, stride: usize, packing: RawPacking) -> Option<Vec<u16>> {
    let w = width as usize;
    let row_bytes = match packing {
        RawPacking::Eight => w,
        RawPacking::Sixteen => 2 * w,
        RawPacking::Csi2P10 => w.div_ceil(4) * 5,
        RawPacking::Csi2P12 => w.div_ceil(2) * 3,
    };
    if stride < row_bytes || buf.len() < stride * (height as usize - 1) + row_bytes {
        return None;
    }
    let mut out = Vec::with_capacity(w * height as usize);
    for y in 0..height as usize {
        let row = &buf[y * stride..y * stride + row_bytes];
        match packing {
            RawPacking::Eight => out.extend(row.iter().map(|&b| u16::from(b))),
            RawPacking::Sixteen => out.extend(row.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]))),
            RawPacking::Csi2P10 => {
                for g in row.chunks_exact(5) {
                    for i in 0..4 {
                        out.push((u16::from(g[i]) << 2) | ((u16::from(g[4]) >> (2 * i)) & 3));
                    }
                }
                out.truncate(y * w + w);
            }
            RawPacking::Csi2P12 => {
                for g in row.chunks_exact(3) {
                    out.push((u16::from(g[0]) << 4) | (u16::from(g[2]) & 0xf));
                    out.push((u16::from(g[1]) << 4) | (u16::from(g[2]) >> 4));
                }
                out.truncate(y * w + w);
            }
        }
    }
    Some(out)
}

#[cfg(test)]
mod unpack_tests {
    use super::*;

    #[test]
    fn csi2_packing_round_trips() {
        let samples: Vec<u16> = (0..8).map(|i| (i * 131 + 7) % 1024).collect();
        let mut packed = Vec::new();
        for g in samples.chunks(4) {
            packed.extend(g.iter().map(|&s| (s >> 2) as u8));
            packed.push(g.iter().enumerate().fold(0u8, |acc, (i, &s)| acc | (((s & 3) as u8) << (2 * i))));
        }
        assert_eq!(unpack_raw(&packed, 8, 1, 10, RawPacking::Csi2P10).unwrap(), samples);
        let s12: Vec<u16> = vec![0xabc, 0x123, 0xfff, 0x001];
        let mut p12 = Vec::new();
        for g in s12.chunks(2) {
            p12.extend([(g[0] >> 4) as u8, (g[1] >> 4) as u8, ((g[0] & 0xf) | ((g[1] & 0xf) << 4)) as u8]);
        }
        assert_eq!(unpack_raw(&p12, 4, 1, 6, RawPacking::Csi2P12).unwrap(), s12);
        assert!(unpack_raw(&p12[..4], 4, 1, 6, RawPacking::Csi2P12).is_none());
    }
}
