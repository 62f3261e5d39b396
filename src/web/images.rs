//! Images as the page gets them: encoded in memory (nothing is written on the card for a
//! download), thumbnails box-averaged from frames.

use super::routes::Format;
use crate::base::transfer::srgb_encode8;
use crate::base::LinearImage;
use crate::image_io;

/// Why an image could not be encoded for the page.
#[derive(Debug, thiserror::Error)]
pub enum EncodeError {
    #[error("encoding the image: {0}")]
    Image(#[from] image::ImageError),
    #[error("encoding the PNG: {0}")]
    Png(#[from] png::EncodingError),
    #[error("the image's buffer does not match its size")]
    Size,
}

/// Longest side of a capture thumbnail.
pub const THUMB_SIDE: u32 = 240;

fn srgb8(img: &LinearImage, exposure: f32) -> Vec<u8> {
    img.data.iter().map(|&x| srgb_encode8(x * exposure)).collect()
}

/// Encodes a linear image: JPEG (8-bit sRGB, for looking at), PNG (16-bit linear, with gAMA
/// and cHRM), EXR (float).
pub fn encode(img: &LinearImage, format: Format) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::new();
    match format {
        Format::Jpeg => {
            let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 88);
            enc.encode(&srgb8(img, 1.0), img.width, img.height, image::ExtendedColorType::Rgb8)?;
        }
        Format::Png => {
            let enc = image_io::png_encoder(&mut out, img.width, img.height, png::BitDepth::Sixteen, true);
            let mut w = enc.write_header()?;
            let bytes: Vec<u8> = img.data.iter().flat_map(|&x| image_io::to_u16(x).to_be_bytes()).collect();
            w.write_image_data(&bytes)?;
            w.finish()?;
        }
        Format::Exr => {
            let buf = image::Rgb32FImage::from_raw(img.width, img.height, img.data.clone()).ok_or(EncodeError::Size)?;
            image::DynamicImage::ImageRgb32F(buf)
                .write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::OpenExr)?;
        }
    }
    Ok(out)
}

/// An 8-bit sRGB PNG (figures: the coverage map, probes).
pub fn png8(img: &LinearImage) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::new();
    let enc = image_io::png_encoder(&mut out, img.width, img.height, png::BitDepth::Eight, false);
    let mut w = enc.write_header()?;
    w.write_image_data(&srgb8(img, 1.0))?;
    w.finish()?;
    Ok(out)
}

/// `img` box-averaged until its longest side is at most `side`.
pub fn shrink(img: &LinearImage, side: u32) -> LinearImage {
    let f = img.width.max(img.height).div_ceil(side.max(1)).max(1);
    if f == 1 {
        img.clone()
    } else {
        crate::probe::envmap::downsample(img, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::transfer::Transfer;
    use std::path::Path;

    #[test]
    fn encoded_images_decode_to_what_was_encoded() {
        // A smooth ramp, different per channel (JPEG keeps smooth images close).
        let mut img = LinearImage::new(13, 7);
        for (i, v) in img.data.iter_mut().enumerate() {
            let (p, c) = (i / 3, i % 3);
            *v = ((p % 13 + p / 13) as f32 / 20.0 + 0.1 * c as f32).min(1.0);
        }
        for (format, ext, tol) in [(Format::Png, "png", 1e-4), (Format::Exr, "exr", 1e-6), (Format::Jpeg, "jpg", 0.06)]
        {
            let bytes = encode(&img, format).unwrap();
            let back = image_io::decode(Path::new(&format!("x.{ext}")), &bytes, Transfer::Auto, None).unwrap();
            assert_eq!((back.width, back.height), (13, 7));
            let worst = back.data.iter().zip(&img.data).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(worst <= tol, "{ext}: off by {worst}");
        }
        let small = shrink(&LinearImage::new(700, 300), 240);
        assert_eq!((small.width, small.height), (233, 100));
    }
}
