//! Reading images as linear RGB and writing results.
//!
//! In: PNG and TIFF (8/16-bit), JPEG, OpenEXR, Radiance HDR, PNM, TGA. 8-bit input is sRGB-decoded
//! under [`Transfer::Auto`]; 16-bit and float input is taken as linear. Values are relative to the
//! format's full scale (255, 65535, or 1.0 for float). Out: linear 16-bit PNG/TIFF/PPM or float EXR,
//! and an 8-bit sRGB preview PNG.
//!
//! Hostile or damaged input is refused before it costs memory or poisons a session:
//! * the header is read first; an image of another size than expected ([`load_sized`]: a
//!   session's frames) is refused without decoding;
//! * decoding is bounded by a byte budget ([`decode_budget`], default [`DEFAULT_BUDGET_MB`],
//!   `PROBELIGHT_DECODE_BUDGET_MB` to change it): the estimate `pixels × 20` bytes (a 16-bit
//!   RGBA decode plus the f32 RGB result) must fit, and the decoder itself is held to it;
//! * a JPEG whose entropy-coded data ends before its end-of-image marker is truncated (the
//!   decoder would fill the missing rows with grey), an error naming the file.

use crate::base::transfer::{srgb8_table, srgb_encode8, Transfer};
use crate::base::LinearImage;
use std::path::{Path, PathBuf};

/// Largest image accepted, in pixels (a 12k × 10k frame), whatever the budget.
pub const MAX_PIXELS: u64 = 120_000_000;
/// The decode budget without `PROBELIGHT_DECODE_BUDGET_MB`, MiB: a 24-megapixel photo fits, a
/// box with a few hundred MB is not pushed into the OOM killer.
pub const DEFAULT_BUDGET_MB: u64 = 512;
/// Bytes per pixel the budget counts (a 16-bit RGBA decode, 8, and the f32 RGB copy, 12).
const BYTES_PER_PIXEL: u64 = 20;

/// The decode budget in bytes.
pub fn decode_budget() -> u64 {
    let mb = std::env::var("PROBELIGHT_DECODE_BUDGET_MB").ok().and_then(|v| v.trim().parse::<u64>().ok());
    mb.filter(|&m| m > 0).unwrap_or(DEFAULT_BUDGET_MB) << 20
}

#[derive(Debug, thiserror::Error)]
pub enum ImageIoError {
    #[error("cannot read image {path}: {source}")]
    Read { path: PathBuf, source: image::ImageError },
    #[error("cannot open image {path}: {source}")]
    Open { path: PathBuf, source: std::io::Error },
    #[error("image {path} is {width}x{height}, larger than the {MAX_PIXELS}-pixel limit")]
    TooLarge { path: PathBuf, width: u32, height: u32 },
    #[error(
        "image {path} is {width}x{height}: decoding it needs about {need_mb} MB, over the budget of {budget_mb} MB (downscale it, or raise PROBELIGHT_DECODE_BUDGET_MB)"
    )]
    OverBudget { path: PathBuf, width: u32, height: u32, need_mb: u64, budget_mb: u64 },
    #[error("image {path} is {width}x{height}, but this session's frames are {want_w}x{want_h}")]
    WrongSize { path: PathBuf, width: u32, height: u32, want_w: u32, want_h: u32 },
    #[error("image {path} is truncated: its data ends before the end-of-image marker (copy it again)")]
    Truncated { path: PathBuf },
    #[error("image {path} holds a non-finite value at pixel ({x}, {y}); fix or re-export it")]
    NonFinite { path: PathBuf, x: u32, y: u32 },
    #[error("cannot write image {path}: {source}")]
    Write { path: PathBuf, source: image::ImageError },
    #[error("cannot write {path}: unknown extension (use .png, .tif, .tiff, .ppm, .exr, or .jpg for an 8-bit sRGB copy to share)")]
    UnknownExtension { path: PathBuf },
}

/// Bit depth class of a decoded image, which decides the transfer under `Auto`.
fn is_eight_bit(color: image::ColorType) -> bool {
    use image::ColorType::*;
    matches!(color, L8 | La8 | Rgb8 | Rgba8)
}

/// A reader of `bytes` in the format `path`'s name gives, unless the content says otherwise
/// (TGA has no magic number).
fn reader_of<'a>(path: &Path, bytes: &'a [u8]) -> Result<image::ImageReader<std::io::Cursor<&'a [u8]>>, ImageIoError> {
    let mut r = image::ImageReader::new(std::io::Cursor::new(bytes));
    if let Ok(format) = image::ImageFormat::from_path(path) {
        r.set_format(format);
    }
    r.with_guessed_format().map_err(|source| ImageIoError::Open { path: path.to_owned(), source })
}

/// Whether `path` holds an 8-bit image (from its header; false if it cannot be read).
pub fn is_eight_bit_file(path: &Path) -> bool {
    use image::ImageDecoder;
    let Ok(bytes) = std::fs::read(path) else { return false };
    reader_of(path, &bytes).ok().and_then(|r| r.into_decoder().ok()).is_some_and(|d| is_eight_bit(d.color_type()))
}

/// The largest code of `path`'s samples: 255 for 8-bit images, 65535 for 16-bit ones, `None` for
/// floating-point images (EXR, HDR), which hold radiance without a white level, or a file that
/// cannot be read.
pub fn largest_code(path: &Path) -> Option<u32> {
    use image::ColorType::*;
    use image::ImageDecoder;
    let bytes = std::fs::read(path).ok()?;
    let decoder = reader_of(path, &bytes).ok()?.into_decoder().ok()?;
    match decoder.color_type() {
        L8 | La8 | Rgb8 | Rgba8 => Some(255),
        L16 | La16 | Rgb16 | Rgba16 => Some(65535),
        _ => None,
    }
}

/// Whether an image of `largest` codes is decoded as sRGB under `transfer`.
pub fn decodes_as_srgb(transfer: Transfer, largest: u32) -> bool {
    match transfer {
        Transfer::Srgb => true,
        Transfer::Linear => false,
        Transfer::Auto => largest == 255,
    }
}

/// Extensions [`save_linear`] writes.
pub const WRITABLE: &[&str] = &["png", "tif", "tiff", "ppm", "exr", "jpg", "jpeg"];

/// The exposure time a photo's EXIF records (`ExposureTime`, in seconds), `None` when the file
/// carries no EXIF or no such field (PPM, a PNG without an eXIf chunk). JPEG, TIFF, PNG and WebP
/// are read by the `kamadak-exif` crate.
pub fn exposure_time(path: &Path) -> Result<Option<f64>, ImageIoError> {
    let file = std::fs::File::open(path).map_err(|e| ImageIoError::Open { path: path.to_owned(), source: e })?;
    // No EXIF, or a container or EXIF block it cannot parse (the image's own decoder says what
    // is wrong with the file): no time known from the file.
    let Ok(exif) = exif::Reader::new().read_from_container(&mut std::io::BufReader::new(file)) else {
        return Ok(None);
    };
    let seconds = exif.get_field(exif::Tag::ExposureTime, exif::In::PRIMARY).and_then(|f| match &f.value {
        exif::Value::Rational(v) => v.first().map(exif::Rational::to_f64),
        _ => None,
    });
    Ok(seconds.filter(|t| t.is_finite() && *t > 0.0))
}

/// Whether [`save_linear`] can write `path` (by its extension).
pub fn writable(path: &Path) -> bool {
    path.extension().and_then(|e| e.to_str()).is_some_and(|e| WRITABLE.contains(&e.to_ascii_lowercase().as_str()))
}

/// Loads an image as linear RGB.
pub fn load(path: &Path, transfer: Transfer) -> Result<LinearImage, ImageIoError> {
    load_sized(path, transfer, None)
}

/// Loads an image as linear RGB, refusing from its header alone one that is not `expect`
/// (width, height) pixels.
pub fn load_sized(path: &Path, transfer: Transfer, expect: Option<(u32, u32)>) -> Result<LinearImage, ImageIoError> {
    let bytes = std::fs::read(path).map_err(|source| ImageIoError::Open { path: path.to_owned(), source })?;
    decode(path, &bytes, transfer, expect)
}

/// Decodes `bytes` (named `path` in errors); see [`load_sized`].
pub fn decode(
    path: &Path,
    bytes: &[u8],
    transfer: Transfer,
    expect: Option<(u32, u32)>,
) -> Result<LinearImage, ImageIoError> {
    let read_err = |source| ImageIoError::Read { path: path.to_owned(), source };
    let reader = || reader_of(path, bytes);
    let (width, height) = reader()?.into_dimensions().map_err(read_err)?;
    if let Some((want_w, want_h)) = expect.filter(|&e| e != (width, height)) {
        return Err(ImageIoError::WrongSize { path: path.to_owned(), width, height, want_w, want_h });
    }
    let pixels = u64::from(width) * u64::from(height);
    if pixels > MAX_PIXELS {
        return Err(ImageIoError::TooLarge { path: path.to_owned(), width, height });
    }
    let budget = decode_budget();
    let need = pixels * BYTES_PER_PIXEL;
    if need > budget {
        return Err(ImageIoError::OverBudget {
            path: path.to_owned(),
            width,
            height,
            need_mb: need.div_ceil(1 << 20),
            budget_mb: budget >> 20,
        });
    }
    let mut r = reader()?;
    if r.format() == Some(image::ImageFormat::Jpeg) && !jpeg_complete(bytes) {
        return Err(ImageIoError::Truncated { path: path.to_owned() });
    }
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(budget);
    r.limits(limits);
    let img = r.decode().map_err(read_err)?;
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
            v.iter_mut().for_each(|x| *x = crate::base::transfer::srgb_decode(*x));
        }
        v
    };
    if let Some(i) = data.iter().position(|x| !x.is_finite()) {
        let p = (i / 3) as u32;
        return Err(ImageIoError::NonFinite { path: path.to_owned(), x: p % width, y: p / width });
    }
    Ok(LinearImage { width, height, data })
}

/// Whether a JPEG's entropy-coded data reaches its end-of-image marker. The segments up to the
/// first start-of-scan are walked by their lengths (an EXIF thumbnail's own markers sit inside
/// them); after it, `FF D9` can only be the end of the image, since the coder stuffs every
/// `FF` data byte as `FF 00`.
pub fn jpeg_complete(bytes: &[u8]) -> bool {
    if bytes.len() < 4 || bytes[0] != 0xFF || bytes[1] != 0xD8 {
        return false;
    }
    let mut i = 2;
    while i + 4 <= bytes.len() {
        if bytes[i] != 0xFF {
            return false;
        }
        let marker = bytes[i + 1];
        if marker == 0xFF {
            i += 1; // fill byte
            continue;
        }
        let len = usize::from(bytes[i + 2]) << 8 | usize::from(bytes[i + 3]);
        if marker == 0xDA {
            let scan = i + 2 + len;
            return scan <= bytes.len() && bytes[scan..].windows(2).any(|w| w == [0xFF, 0xD9]);
        }
        i += 2 + len;
    }
    false
}

/// A PNG encoder for RGB rows that says how to show them: `linear` data carries `gAMA` 1.0 and
/// `cHRM` with the sRGB/Rec. 709 primaries (viewers that read them show it right, not too dark),
/// sRGB data the `sRGB` chunk. Compression is fast: deflate dominates a streamed relight.
pub fn png_encoder<W: std::io::Write>(
    w: W,
    width: u32,
    height: u32,
    depth: png::BitDepth,
    linear: bool,
) -> png::Encoder<'static, W> {
    let mut enc = png::Encoder::new(w, width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(depth);
    enc.set_compression(png::Compression::Fast);
    if linear {
        enc.set_source_gamma(png::ScaledFloat::new(1.0));
        enc.set_source_chromaticities(png::SourceChromaticities::new(
            (0.3127, 0.3290),
            (0.64, 0.33),
            (0.30, 0.60),
            (0.15, 0.06),
        ));
    } else {
        enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    }
    enc
}

/// Writes a linear image: 16-bit for PNG (marked linear), TIFF and binary PPM (`P6`, 16-bit,
/// what common readers take), clamped to [0, 1]; float for EXR; 8-bit sRGB for JPEG (to share).
pub fn save_linear(path: &Path, img: &LinearImage) -> Result<(), ImageIoError> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    let write_err = |source| ImageIoError::Write { path: path.to_owned(), source };
    let io_err =
        |e: std::io::Error| ImageIoError::Write { path: path.to_owned(), source: image::ImageError::IoError(e) };
    match ext.as_deref() {
        Some("exr") => {
            let buf = image::Rgb32FImage::from_raw(img.width, img.height, img.data.clone())
                .expect("buffer length matches dimensions");
            image::DynamicImage::ImageRgb32F(buf).save(path).map_err(write_err)
        }
        Some("png") => {
            let file = std::fs::File::create(path).map_err(io_err)?;
            let enc = png_encoder(std::io::BufWriter::new(file), img.width, img.height, png::BitDepth::Sixteen, true);
            let mut w = enc.write_header().map_err(|e| io_err(std::io::Error::other(e)))?;
            let bytes: Vec<u8> = img.data.iter().flat_map(|&x| to_u16(x).to_be_bytes()).collect();
            w.write_image_data(&bytes).map_err(|e| io_err(std::io::Error::other(e)))?;
            w.finish().map_err(|e| io_err(std::io::Error::other(e)))
        }
        Some("ppm") => {
            let file = std::fs::File::create(path).map_err(io_err)?;
            let mut w = std::io::BufWriter::new(file);
            write_ppm16(&mut w, img, |_, _| {}).map_err(io_err)?;
            std::io::Write::flush(&mut w).map_err(io_err)
        }
        Some("tif" | "tiff") => {
            let raw: Vec<u16> = img.data.iter().map(|&x| to_u16(x)).collect();
            let buf = image::ImageBuffer::<image::Rgb<u16>, _>::from_raw(img.width, img.height, raw)
                .expect("buffer length matches dimensions");
            buf.save(path).map_err(write_err)
        }
        Some("jpg" | "jpeg") => {
            let raw: Vec<u8> = img.data.iter().map(|&x| srgb_encode8(x)).collect();
            let buf = image::RgbImage::from_raw(img.width, img.height, raw).expect("buffer length matches dimensions");
            buf.save(path).map_err(write_err)
        }
        _ => Err(ImageIoError::UnknownExtension { path: path.to_owned() }),
    }
}

/// Writes an 8-bit sRGB preview PNG, after scaling linear values by `exposure`.
pub fn save_preview(path: &Path, img: &LinearImage, exposure: f32) -> Result<(), ImageIoError> {
    let raw: Vec<u8> = img.data.iter().map(|&x| srgb_encode8(x * exposure)).collect();
    let buf = image::RgbImage::from_raw(img.width, img.height, raw).expect("buffer length matches dimensions");
    buf.save(path).map_err(|source| ImageIoError::Write { path: path.to_owned(), source })
}

/// Writes `img` as a 16-bit binary PPM (P6, maxval 65535, big-endian samples), handing each
/// row to `row_done` (its index, its bytes) as it is written.
pub fn write_ppm16(
    w: &mut impl std::io::Write,
    img: &LinearImage,
    mut row_done: impl FnMut(u32, &[u8]),
) -> std::io::Result<()> {
    write!(w, "P6\n{} {}\n65535\n", img.width, img.height)?;
    let row_len = img.width as usize * 3;
    let mut row = vec![0u8; row_len * 2];
    for y in 0..img.height {
        let src = &img.data[y as usize * row_len..(y as usize + 1) * row_len];
        for (dst, &x) in row.chunks_exact_mut(2).zip(src) {
            dst.copy_from_slice(&to_u16(x).to_be_bytes());
        }
        w.write_all(&row)?;
        row_done(y, &row);
    }
    Ok(())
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
mod tests;
