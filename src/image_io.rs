//! Reading images as linear RGB and writing results.
//!
//! In: PNG and TIFF (8/16-bit), JPEG, OpenEXR, Radiance HDR, PNM. 8-bit input is sRGB-decoded
//! under [`Transfer::Auto`]; 16-bit and float input is taken as linear. Values are relative to the
//! format's full scale (255, 65535, or 1.0 for float). Out: linear 16-bit PNG/TIFF/PPM or float EXR,
//! and an 8-bit sRGB preview PNG. Decoding is bounded by [`MAX_PIXELS`] so a hostile header cannot
//! make us allocate gigabytes.

use crate::probe::transfer::{srgb8_table, srgb_encode, Transfer};
use std::path::{Path, PathBuf};

/// Largest image accepted, in pixels (a 12k × 10k frame).
pub const MAX_PIXELS: u64 = 120_000_000;

#[derive(Debug, thiserror::Error)]
pub enum ImageIoError {
    #[error("cannot read image {path}: {source}")]
    Read { path: PathBuf, source: image::ImageError },
    #[error("cannot open image {path}: {source}")]
    Open { path: PathBuf, source: std::io::Error },
    #[error("image {path} is {width}x{height}, larger than the {MAX_PIXELS}-pixel limit")]
    TooLarge { path: PathBuf, width: u32, height: u32 },
    #[error("image {path} holds a non-finite value at pixel ({x}, {y}); fix or re-export it")]
    NonFinite { path: PathBuf, x: u32, y: u32 },
    #[error("cannot write image {path}: {source}")]
    Write { path: PathBuf, source: image::ImageError },
    #[error("cannot write {path}: unknown extension (use .png, .tif, .tiff, .ppm or .exr)")]
    UnknownExtension { path: PathBuf },
}

/// A linear RGB image, interleaved, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<f32>,
}

impl LinearImage {
    pub fn new(width: u32, height: u32) -> Self {
        LinearImage { width, height, data: vec![0.0; width as usize * height as usize * 3] }
    }

    pub fn pixel(&self, x: u32, y: u32) -> [f32; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    pub fn set(&mut self, x: u32, y: u32, rgb: [f32; 3]) {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        self.data[i..i + 3].copy_from_slice(&rgb);
    }

    /// Copy of the rectangle (x, y, w, h), which must lie inside.
    pub fn crop(&self, x: u32, y: u32, w: u32, h: u32) -> LinearImage {
        let mut out = LinearImage::new(w, h);
        for row in 0..h {
            let src = ((y + row) as usize * self.width as usize + x as usize) * 3;
            let dst = row as usize * w as usize * 3;
            out.data[dst..dst + w as usize * 3].copy_from_slice(&self.data[src..src + w as usize * 3]);
        }
        out
    }
}

/// Bit depth class of a decoded image, which decides the transfer under `Auto`.
fn is_eight_bit(color: image::ColorType) -> bool {
    use image::ColorType::*;
    matches!(color, L8 | La8 | Rgb8 | Rgba8)
}

fn reader(path: &Path) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>, ImageIoError> {
    image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|source| ImageIoError::Open { path: path.to_owned(), source })
}

/// Loads an image as linear RGB.
pub fn load(path: &Path, transfer: Transfer) -> Result<LinearImage, ImageIoError> {
    let read_err = |source| ImageIoError::Read { path: path.to_owned(), source };
    let (width, height) = reader(path)?.into_dimensions().map_err(read_err)?;
    if u64::from(width) * u64::from(height) > MAX_PIXELS {
        return Err(ImageIoError::TooLarge { path: path.to_owned(), width, height });
    }
    let img = reader(path)?.decode().map_err(read_err)?;
    let srgb = match transfer {
        Transfer::Srgb => true,
        Transfer::Linear => false,
        Transfer::Auto => is_eight_bit(img.color()),
    };
    let data: Vec<f32> = if is_eight_bit(img.color()) {
        let rgb = img.to_rgb8();
        if srgb {
            let table = srgb8_table();
            rgb.as_raw().iter().map(|&v| table[v as usize]).collect()
        } else {
            rgb.as_raw().iter().map(|&v| f32::from(v) / 255.0).collect()
        }
    } else {
        let rgb = img.to_rgb32f();
        let mut v = rgb.into_raw();
        if srgb {
            v.iter_mut().for_each(|x| *x = crate::probe::transfer::srgb_decode(*x));
        }
        v
    };
    if let Some(i) = data.iter().position(|x| !x.is_finite()) {
        let p = (i / 3) as u32;
        return Err(ImageIoError::NonFinite { path: path.to_owned(), x: p % width, y: p / width });
    }
    Ok(LinearImage { width, height, data })
}

/// Writes a linear image: 16-bit for PNG/TIFF/PPM (clamped to [0, 1]), float for EXR.
pub fn save_linear(path: &Path, img: &LinearImage) -> Result<(), ImageIoError> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let write_err = |source| ImageIoError::Write { path: path.to_owned(), source };
    match ext.as_deref() {
        Some("exr") => {
            let buf = image::Rgb32FImage::from_raw(img.width, img.height, img.data.clone())
                .expect("buffer length matches dimensions");
            image::DynamicImage::ImageRgb32F(buf).save(path).map_err(write_err)
        }
        Some("png" | "tif" | "tiff" | "ppm") => {
            let raw: Vec<u16> = img.data.iter().map(|&x| to_u16(x)).collect();
            let buf = image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(img.width, img.height, raw)
                .expect("buffer length matches dimensions");
            buf.save(path).map_err(write_err)
        }
        _ => Err(ImageIoError::UnknownExtension { path: path.to_owned() }),
    }
}

/// Writes an 8-bit sRGB preview PNG, after scaling linear values by `exposure`.
pub fn save_preview(path: &Path, img: &LinearImage, exposure: f32) -> Result<(), ImageIoError> {
    let raw: Vec<u8> = img.data.iter().map(|&x| (srgb_encode(x * exposure) * 255.0).round() as u8).collect();
    let buf = image::RgbImage::from_raw(img.width, img.height, raw).expect("buffer length matches dimensions");
    buf.save(path).map_err(|source| ImageIoError::Write { path: path.to_owned(), source })
}

/// Linear [0, 1] to u16, rounding, saturating; NaN becomes 0.
pub fn to_u16(x: f32) -> u16 {
    if x.is_nan() {
        0
    } else {
        (x.clamp(0.0, 1.0) * 65535.0).round() as u16
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_bit_round_trip_is_exact_to_quantisation() {
        let dir = tempfile::tempdir().unwrap();
        let mut img = LinearImage::new(5, 3);
        for (i, x) in img.data.iter_mut().enumerate() {
            *x = i as f32 / 45.0;
        }
        for name in ["a.png", "a.tif", "a.ppm"] {
            let p = dir.path().join(name);
            save_linear(&p, &img).unwrap();
            let back = load(&p, Transfer::Auto).unwrap();
            for (a, b) in img.data.iter().zip(&back.data) {
                assert!((a - b).abs() <= 0.5 / 65535.0 + 1e-7, "{name}: {a} vs {b}");
            }
        }
        let p = dir.path().join("a.exr");
        save_linear(&p, &img).unwrap();
        assert_eq!(load(&p, Transfer::Auto).unwrap().data, img.data);
    }

    #[test]
    fn eight_bit_is_srgb_decoded_unless_told() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("g.png");
        image::RgbImage::from_pixel(2, 2, image::Rgb([128, 128, 128])).save(&p).unwrap();
        let auto = load(&p, Transfer::Auto).unwrap();
        assert!((auto.data[0] - crate::probe::transfer::srgb_decode(128.0 / 255.0)).abs() < 1e-6);
        let lin = load(&p, Transfer::Linear).unwrap();
        assert!((lin.data[0] - 128.0 / 255.0).abs() < 1e-6);
    }

    #[test]
    fn truncated_and_missing_files_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.png");
        save_linear(&p, &LinearImage::new(40, 40)).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        let err = load(&p, Transfer::Auto).unwrap_err().to_string();
        assert!(err.contains("t.png"), "{err}");
        let err = load(&dir.path().join("none.png"), Transfer::Auto).unwrap_err().to_string();
        assert!(err.contains("none.png"), "{err}");
    }

    #[test]
    fn nan_pixels_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("n.exr");
        let mut img = LinearImage::new(4, 4);
        img.set(2, 1, [f32::NAN, 0.0, 0.0]);
        save_linear(&p, &img).unwrap();
        match load(&p, Transfer::Auto) {
            Err(ImageIoError::NonFinite { x: 2, y: 1, .. }) => {}
            other => panic!("expected NonFinite at (2, 1), got {other:?}"),
        }
    }
}
