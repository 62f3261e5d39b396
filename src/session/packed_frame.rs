//! Frames on disk in their sensor's own form (format version 2): a raw sensor's Bayer mosaic at
//! its bit depth; RGB as the 8-bit sRGB codes an 8-bit camera gave (YUYV, MJPEG), when every
//! stored value is exactly one such code decoded; otherwise RGB at 16 bits. Each band of [`Layout::band_rows`] rows coded on its own
//! ([`super::codec`]: bit-packed, or predicted and Rice-coded where that is smaller) and
//! CRC-checked, and only the regions relighting reads (the target box and the ball) when the
//! session has a target box.
//!
//! ```text
//! "PLFRAME1"  u32 LE header length  header (JSON: size, layout, regions, band index)  u32 LE CRC of the header
//! band bytes, each region's bands in row order
//! ```
//!
//! A raw frame is demosaiced as it is read, with the camera's own rule
//! ([`crate::sensor::mosaic::demosaic_window`]) and the band's neighbour rows, so a region reads
//! back exactly as the whole demosaiced frame would (regions are stored with a one-pixel margin
//! for that). The capture log keeps the header's CRC; the header keeps each band's.

use super::codec;
use super::frame_preview;
use crate::base::transfer::Srgb8Inverse;
use crate::base::{LinearImage, Rect};
use crate::sensor::profile::SensorProfile;
use crate::sensor::RawMosaic;
use std::fs::File;
use std::io::{self, Read, Write};
use std::path::Path;

pub const MAGIC: &[u8; 8] = b"PLFRAME1";
/// Rows per coded band of a mosaic and of RGB. Training holds one decoded band of every capture
/// at a time, so these bound its memory: for 272 captures 2592 pixels wide, 11 MB of mosaics
/// (2 bytes a pixel) or 17 MB of RGB (6 bytes a pixel).
pub const BAYER_BAND_ROWS: u32 = 8;
pub const RGB_BAND_ROWS: u32 = 4;
/// The largest frame a reader accepts (2^28 pixels: 16384 × 16384).
const MAX_PIXELS: u64 = 1 << 28;
/// The largest header a reader accepts.
const MAX_HEADER: u32 = 1 << 22;

/// What the samples are.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    /// Interleaved linear RGB, `bits` a sample, relative to white at `2^bits − 1`.
    Rgb { bits: u32 },
    /// Interleaved 8-bit sRGB codes, decoded by [`srgb8_table`](crate::base::transfer::srgb8_table): what an 8-bit camera gave,
    /// stored without loss in half the bits of [`Layout::Rgb`].
    Srgb8,
    /// One code a pixel in the sensor's colour filter pattern, turned into RGB by `profile` and
    /// the white-balance `gains` (red, blue) it was captured with.
    Bayer { profile: SensorProfile, gains: [f64; 2] },
}

impl Layout {
    fn bits(&self) -> u32 {
        match self {
            Layout::Rgb { bits } => *bits,
            Layout::Srgb8 => 8,
            Layout::Bayer { profile, .. } => profile.bits,
        }
    }

    /// Rows per coded band ([`BAYER_BAND_ROWS`], [`RGB_BAND_ROWS`]). A band's first rows are
    /// predicted from the left only, so shorter bands code a little longer.
    pub fn band_rows(&self) -> u32 {
        match self {
            Layout::Rgb { .. } | Layout::Srgb8 => RGB_BAND_ROWS,
            Layout::Bayer { .. } => BAYER_BAND_ROWS,
        }
    }

    fn samples_per_pixel(&self) -> usize {
        match self {
            Layout::Rgb { .. } | Layout::Srgb8 => 3,
            Layout::Bayer { .. } => 1,
        }
    }

    fn codec(&self, width: u32) -> codec::Layout {
        let spp = self.samples_per_pixel();
        let (left, up) = if spp == 3 { (3, 1) } else { (2, 2) };
        codec::Layout { bits: self.bits(), row_len: width as usize * spp, left, up }
    }
}

/// One band's place in the file (from the start of the band bytes) and its CRC32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Band {
    pub offset: u64,
    pub len: u32,
    pub crc: u32,
}

/// A stored rectangle of the frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Region {
    pub rect: Rect,
    pub bands: Vec<Band>,
}

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Header {
    pub width: u32,
    pub height: u32,
    pub layout: Layout,
    pub band_rows: u32,
    pub regions: Vec<Region>,
    /// A small picture of the whole frame, when the regions do not cover it
    /// ([`super::frame_preview`]; frames written before it have none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preview: Option<Preview>,
}

/// Where a frame's preview is: one band of 8-bit sRGB codes, `scale × scale` pixels a code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Preview {
    pub scale: u32,
    pub band: Band,
}

/// What a frame stores: its pixels in their sensor's form.
pub enum Source<'a> {
    Rgb(&'a LinearImage),
    Bayer(&'a RawMosaic),
}

impl Source<'_> {
    pub fn size(&self) -> (u32, u32) {
        match self {
            Source::Rgb(img) => (img.width, img.height),
            Source::Bayer(raw) => (raw.width, raw.height),
        }
    }
}

/// The rectangles to store for `keep` (`None`: the whole frame), each grown by the one pixel a
/// demosaic reads beyond it and clipped to the frame.
pub fn stored_rects(width: u32, height: u32, keep: Option<&[Rect]>) -> Vec<Rect> {
    let Some(rects) = keep else {
        return vec![Rect { x: 0, y: 0, w: width, h: height }];
    };
    rects
        .iter()
        .filter(|r| r.w > 0 && r.h > 0)
        .map(|r| {
            let (x0, y0) = (r.x.saturating_sub(1).min(width), r.y.saturating_sub(1).min(height));
            let (x1, y1) = ((r.x + r.w + 1).min(width), (r.y + r.h + 1).min(height));
            Rect { x: x0, y: y0, w: x1.saturating_sub(x0), h: y1.saturating_sub(y0) }
        })
        .filter(|r| r.w > 0 && r.h > 0)
        .collect()
}

/// Writes a frame storing the rectangles `rects` (see [`stored_rects`]); returns the header's CRC,
/// which the capture log keeps.
pub fn write(w: &mut impl Write, source: &Source<'_>, rects: &[Rect]) -> io::Result<u32> {
    let (width, height) = source.size();
    let inverse = Srgb8Inverse::new();
    let layout = match source {
        Source::Rgb(img) if is_srgb8(img, rects, &inverse) => Layout::Srgb8,
        Source::Rgb(_) => Layout::Rgb { bits: 16 },
        Source::Bayer(raw) => Layout::Bayer { profile: raw.profile.clone(), gains: raw.gains },
    };
    let band_rows = layout.band_rows();
    let mut data = Vec::new();
    let mut regions = Vec::with_capacity(rects.len());
    let mut samples = Vec::new();
    for &rect in rects {
        assert!(rect.x + rect.w <= width && rect.y + rect.h <= height, "stored rect inside the frame");
        let lay = layout.codec(rect.w);
        let mut bands = Vec::new();
        let mut y = rect.y;
        while y < rect.y + rect.h {
            let rows = band_rows.min(rect.y + rect.h - y);
            samples.clear();
            for row in y..y + rows {
                match source {
                    Source::Rgb(img) => {
                        let start = (row as usize * width as usize + rect.x as usize) * 3;
                        let px = &img.data[start..start + rect.w as usize * 3];
                        if layout == Layout::Srgb8 {
                            samples.extend(px.iter().map(|&v| u16::from(inverse.code(v).unwrap_or(0))));
                        } else {
                            samples.extend(px.iter().map(|&v| (v.clamp(0.0, 1.0) * 65535.0 + 0.5) as u16));
                        }
                    }
                    Source::Bayer(raw) => {
                        let start = row as usize * width as usize + rect.x as usize;
                        let max = ((1u32 << raw.profile.bits) - 1) as u16;
                        samples.extend(raw.codes[start..start + rect.w as usize].iter().map(|&c| c.min(max)));
                    }
                }
            }
            let offset = data.len();
            codec::encode(&samples, &lay, &mut data);
            let bytes = &data[offset..];
            bands.push(Band { offset: offset as u64, len: bytes.len() as u32, crc: crc32fast::hash(bytes) });
            y += rows;
        }
        regions.push(Region { rect, bands });
    }
    let whole = rects.iter().any(|r| r.w == width && r.h == height);
    let preview = (!whole).then(|| {
        let scale = frame_preview::scale(width, height);
        let (pw, _) = frame_preview::size(width, height, scale);
        let offset = data.len();
        let lay = codec::Layout { bits: 8, row_len: pw as usize * 3, left: 3, up: 1 };
        codec::encode(&frame_preview::codes(source, scale), &lay, &mut data);
        let bytes = &data[offset..];
        Preview { scale, band: Band { offset: offset as u64, len: bytes.len() as u32, crc: crc32fast::hash(bytes) } }
    });
    let header = Header { width, height, layout, band_rows, regions, preview };
    let json = serde_json::to_vec(&header).map_err(io::Error::other)?;
    let crc = crc32fast::hash(&json);
    w.write_all(MAGIC)?;
    w.write_all(&(json.len() as u32).to_le_bytes())?;
    w.write_all(&json)?;
    w.write_all(&crc.to_le_bytes())?;
    w.write_all(&data)?;
    Ok(crc)
}

/// Whether every value of `img` inside `rects` is an 8-bit sRGB code decoded.
fn is_srgb8(img: &LinearImage, rects: &[Rect], inverse: &Srgb8Inverse) -> bool {
    let width = img.width as usize;
    rects.iter().all(|r| {
        (r.y..r.y + r.h).all(|row| {
            let start = (row as usize * width + r.x as usize) * 3;
            img.data[start..start + r.w as usize * 3].iter().all(|&v| inverse.code(v).is_some())
        })
    })
}

/// Whether the file starts as a packed frame does.
pub fn is_packed(path: &Path) -> bool {
    let mut magic = [0u8; 8];
    File::open(path).and_then(|mut f| f.read_exact(&mut magic)).is_ok() && &magic == MAGIC
}

mod bayer;
mod reader;
pub use bayer::read_rows_of_mosaic;
pub use reader::{PackedError, PackedReader};

#[cfg(test)]
mod tests;
