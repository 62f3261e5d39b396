//! Turning camera buffers into linear RGB relative to white.
//!
//! * Raw Bayer (8- or 16-bit little-endian containers, CSI-2 packed): unpacked to codes here
//!   ([`unpack_raw`]), then demosaiced by [`crate::sensor::mosaic`] with the sensor profile's black
//!   and white levels, white balance gains and colour matrix.
//! * YUYV 4:2:2 (BT.601, limited range) and MJPEG: decoded to sRGB-encoded RGB, then linearised.

use crate::base::transfer::srgb8_table;
use crate::base::LinearImage;

/// Packed 24-bit RGB (`bgr`: bytes in B, G, R order), sRGB-encoded, rows `stride` bytes apart, to
/// linear RGB.
#[cfg_attr(not(feature = "v4l"), allow(dead_code))]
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
#[cfg_attr(not(feature = "v4l"), allow(dead_code))]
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
#[cfg_attr(not(feature = "v4l"), allow(dead_code))]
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
/// (The replay of raw recordings reads `Sixteen`; the others are the libcamera backend's.)
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(not(feature = "libcamera"), allow(dead_code))]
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
