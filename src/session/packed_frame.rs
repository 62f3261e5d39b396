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
//! ([`crate::camera::decode::demosaic_window`]) and the band's neighbour rows, so a region reads
//! back exactly as the whole demosaiced frame would (regions are stored with a one-pixel margin
//! for that). The capture log keeps the header's CRC; the header keeps each band's.

use super::codec::{self, CodecError};
use super::frame::FrameError;
use super::frame_preview;
use crate::base::transfer::{srgb8_table, Srgb8Inverse};
use crate::base::{LinearImage, Rect};
use crate::camera::decode::demosaic_window;
use crate::camera::sensor_profile::SensorProfile;
use crate::camera::RawMosaic;
use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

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
    /// Interleaved 8-bit sRGB codes, decoded by [`srgb8_table`]: what an 8-bit camera gave,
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

/// A packed frame open for reads of rectangles inside its stored regions.
pub struct PackedReader {
    path: PathBuf,
    file: File,
    pub header: Header,
    data_offset: u64,
    /// The last decoded band: (region, band) and its samples; training reads bands of its own
    /// height, so neighbouring reads share bands. (The rows a read gathers from it are not kept:
    /// 272 readers kept 5.6 MB of them at 2592 wide.)
    cache: Option<((usize, usize), Vec<u16>)>,
}

impl PackedReader {
    /// Opens a frame; `crc` is the header's CRC from the log (`None`: not checked).
    pub fn open(path: &Path, crc: Option<u32>) -> Result<Self, FrameError> {
        let io_err = |source| FrameError::Io { path: path.to_owned(), source };
        let fmt_err = |why: String| FrameError::Format { path: path.to_owned(), why };
        let mut file = File::open(path).map_err(io_err)?;
        let len = file.seek(SeekFrom::End(0)).map_err(io_err)?;
        file.seek(SeekFrom::Start(0)).map_err(io_err)?;
        let mut head = [0u8; 12];
        file.read_exact(&mut head).map_err(|_| fmt_err("shorter than its header".into()))?;
        if &head[..8] != MAGIC {
            return Err(fmt_err("not a probelight frame (no PLFRAME1 mark)".into()));
        }
        let hlen = u32::from_le_bytes([head[8], head[9], head[10], head[11]]);
        if hlen > MAX_HEADER || u64::from(hlen) + 16 > len {
            return Err(fmt_err(format!("header length {hlen} does not fit the file of {len} bytes (truncated?)")));
        }
        let mut json = vec![0u8; hlen as usize + 4];
        file.read_exact(&mut json).map_err(io_err)?;
        let stored = u32::from_le_bytes([
            json[hlen as usize],
            json[hlen as usize + 1],
            json[hlen as usize + 2],
            json[hlen as usize + 3],
        ]);
        json.truncate(hlen as usize);
        let got = crc32fast::hash(&json);
        if got != stored || crc.is_some_and(|c| c != got) {
            return Err(FrameError::Checksum { path: path.to_owned(), row0: 0, row1: 0 });
        }
        let header: Header = serde_json::from_slice(&json).map_err(|e| fmt_err(format!("bad header: {e}")))?;
        let data_offset = 12 + u64::from(hlen) + 4;
        validate(&header, len - data_offset).map_err(fmt_err)?;
        Ok(PackedReader { path: path.to_owned(), file, header, data_offset, cache: None })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads rows `y0..y1`, columns `x0..x0+w`, as linear RGB into `out` (w × rows × 3). The
    /// rectangle must lie inside one stored region.
    pub fn read_rows(&mut self, y0: u32, y1: u32, x0: u32, w: u32, out: &mut [f32]) -> Result<(), FrameError> {
        let want = Rect { x: x0, y: y0, w, h: y1 - y0 };
        assert_eq!(out.len(), want.w as usize * want.h as usize * 3);
        let Some(ri) = self.header.regions.iter().position(|r| contains(&r.rect, &want)) else {
            return Err(FrameError::NotStored {
                path: self.path.clone(),
                rect: want,
                stored: self.header.regions.iter().map(|r| r.rect).collect(),
            });
        };
        let rect = self.header.regions[ri].rect;
        match self.header.layout.clone() {
            layout @ (Layout::Rgb { .. } | Layout::Srgb8) => {
                let mut window = Vec::new();
                self.samples(ri, y0, y1, &mut window)?;
                let row_len = rect.w as usize * 3;
                let rows = out.chunks_exact_mut(w as usize * 3).enumerate();
                let src = |r: usize| &window[r * row_len + (x0 - rect.x) as usize * 3..][..w as usize * 3];
                if let Layout::Rgb { bits } = layout {
                    let scale = 1.0 / ((1u32 << bits) - 1) as f32;
                    for (r, dst) in rows {
                        dst.iter_mut().zip(src(r)).for_each(|(d, &s)| *d = f32::from(s) * scale);
                    }
                } else {
                    let table = srgb8_table();
                    for (r, dst) in rows {
                        dst.iter_mut().zip(src(r)).for_each(|(d, &s)| *d = table[usize::from(s).min(255)]);
                    }
                }
            }
            Layout::Bayer { profile, gains } => {
                // The rows a demosaic reads: one beyond each side, inside the region.
                let ya = y0.saturating_sub(1).max(rect.y);
                let yb = (y1 + 1).min(rect.y + rect.h);
                let mut window = Vec::new();
                self.samples(ri, ya, yb, &mut window)?;
                let win = Rect { x: rect.x, y: ya, w: rect.w, h: yb - ya };
                demosaic_window(&window, win, want, &profile, gains, out);
            }
        }
        Ok(())
    }

    /// The samples of rows `y0..y1` of region `ri`, all its columns, into `out`.
    fn samples(&mut self, ri: usize, y0: u32, y1: u32, out: &mut Vec<u16>) -> Result<(), FrameError> {
        let rect = self.header.regions[ri].rect;
        let lay = self.header.layout.codec(rect.w);
        out.clear();
        let band_rows = self.header.band_rows;
        let (b0, b1) = ((y0 - rect.y) / band_rows, (y1 - rect.y).div_ceil(band_rows));
        for b in b0..b1 {
            let band_y0 = rect.y + b * band_rows;
            let rows = band_rows.min(rect.y + rect.h - band_y0);
            let decoded = self.band(ri, b as usize, rows, &lay)?;
            let from = y0.max(band_y0) - band_y0;
            let to = y1.min(band_y0 + rows) - band_y0;
            out.extend_from_slice(&decoded[from as usize * lay.row_len..to as usize * lay.row_len]);
        }
        Ok(())
    }

    /// Band `b` of region `ri`, decoded (from the cache when it was the last one).
    fn band(&mut self, ri: usize, b: usize, rows: u32, lay: &codec::Layout) -> Result<&[u16], FrameError> {
        if self.cache.as_ref().is_none_or(|(key, _)| *key != (ri, b)) {
            let band = self.header.regions[ri].bands[b];
            // Read, checked and decoded, then let go: only the decoded band is kept.
            let rect = self.header.regions[ri].rect;
            let row0 = rect.y + b as u32 * self.header.band_rows;
            let bytes = self.band_bytes(band).map_err(|e| match e {
                BandRead::Io(source) => FrameError::Io { path: self.path.clone(), source },
                BandRead::Crc => FrameError::Checksum { path: self.path.clone(), row0, row1: row0 + rows },
            })?;
            let mut samples = self.cache.take().map(|(_, v)| v).unwrap_or_default();
            samples.resize(rows as usize * lay.row_len, 0);
            codec::decode(&bytes, lay, &mut samples).map_err(|e: CodecError| FrameError::Format {
                path: self.path.clone(),
                why: format!("rows {row0}..{}: {e}", row0 + rows),
            })?;
            self.cache = Some(((ri, b), samples));
        }
        Ok(self.cache.as_ref().map(|(_, v)| v.as_slice()).unwrap_or(&[]))
    }

    /// A band's bytes, checked against its CRC.
    fn band_bytes(&mut self, band: Band) -> Result<Vec<u8>, BandRead> {
        let mut bytes = vec![0u8; band.len as usize];
        self.file.seek(SeekFrom::Start(self.data_offset + band.offset)).map_err(BandRead::Io)?;
        self.file.read_exact(&mut bytes).map_err(BandRead::Io)?;
        if crc32fast::hash(&bytes) != band.crc {
            return Err(BandRead::Crc);
        }
        Ok(bytes)
    }

    fn damaged(&self, e: BandRead, what: &str) -> FrameError {
        match e {
            BandRead::Io(source) => FrameError::Io { path: self.path.clone(), source },
            BandRead::Crc => FrameError::Format { path: self.path.clone(), why: format!("{what} fails its checksum") },
        }
    }

    /// The whole frame: its stored regions, and elsewhere its preview (black without one).
    pub fn read_all(&mut self) -> Result<LinearImage, FrameError> {
        let (width, height) = (self.header.width, self.header.height);
        let mut img = match self.header.preview {
            Some(p) => {
                let (pw, ph) = frame_preview::size(width, height, p.scale);
                let lay = codec::Layout { bits: 8, row_len: pw as usize * 3, left: 3, up: 1 };
                let bytes = self.band_bytes(p.band).map_err(|e| self.damaged(e, "the preview"))?;
                let mut codes = vec![0u16; lay.row_len * ph as usize];
                codec::decode(&bytes, &lay, &mut codes)
                    .map_err(|e| FrameError::Format { path: self.path.clone(), why: format!("the preview: {e}") })?;
                frame_preview::expand(&codes, width, height, p.scale)
            }
            None => LinearImage::new(width, height),
        };
        let rects: Vec<Rect> = self.header.regions.iter().map(|r| r.rect).collect();
        for r in rects {
            let mut px = vec![0.0f32; r.w as usize * r.h as usize * 3];
            self.read_rows(r.y, r.y + r.h, r.x, r.w, &mut px)?;
            for (row, src) in px.chunks_exact(r.w as usize * 3).enumerate() {
                let start = ((r.y as usize + row) * img.width as usize + r.x as usize) * 3;
                img.data[start..start + src.len()].copy_from_slice(src);
            }
        }
        Ok(img)
    }
}

/// Why a band could not be read.
enum BandRead {
    Io(io::Error),
    Crc,
}

fn contains(outer: &Rect, inner: &Rect) -> bool {
    inner.x >= outer.x
        && inner.y >= outer.y
        && inner.x + inner.w <= outer.x + outer.w
        && inner.y + inner.h <= outer.y + outer.h
}

/// Checks a header against itself and the `data_len` bytes that follow it.
fn validate(h: &Header, data_len: u64) -> Result<(), String> {
    let bits = h.layout.bits();
    if !(1..=16).contains(&bits) {
        return Err(format!("bit depth {bits} outside 1..16"));
    }
    if h.band_rows == 0 {
        return Err("zero rows a band".into());
    }
    if u64::from(h.width) * u64::from(h.height) > MAX_PIXELS {
        return Err(format!("{}x{} is larger than any sensor", h.width, h.height));
    }
    for (i, r) in h.regions.iter().enumerate() {
        let rect = r.rect;
        if rect.w == 0
            || rect.h == 0
            || u64::from(rect.x) + u64::from(rect.w) > u64::from(h.width)
            || u64::from(rect.y) + u64::from(rect.h) > u64::from(h.height)
        {
            return Err(format!("region {i} ({rect:?}) lies outside the {}x{} frame", h.width, h.height));
        }
        if r.bands.len() as u64 != u64::from(rect.h.div_ceil(h.band_rows)) {
            return Err(format!("region {i} has {} bands for {} rows", r.bands.len(), rect.h));
        }
        if let Some(b) = r.bands.iter().find(|b| b.offset + u64::from(b.len) > data_len) {
            return Err(format!(
                "region {i}: a band ends at byte {} of {data_len} (truncated?)",
                b.offset + u64::from(b.len)
            ));
        }
    }
    if let Some(p) = h.preview {
        if p.scale == 0 || p.scale > h.width.max(h.height).max(2) {
            return Err(format!("preview scale {} for a {}x{} frame", p.scale, h.width, h.height));
        }
        if p.band.offset + u64::from(p.band.len) > data_len {
            return Err(format!(
                "the preview ends at byte {} of {data_len} (truncated?)",
                p.band.offset + u64::from(p.band.len)
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::transfer::srgb_encode;
    use crate::camera::decode::demosaic;
    use crate::camera::sensor_profile::Cfa;
    use crate::rng::Rng;

    fn raw(w: u32, h: u32, seed: u64) -> RawMosaic {
        let mut rng = Rng::new(seed);
        let profile = SensorProfile {
            name: "test".into(),
            bits: 12,
            black_level: 256.0,
            white_level: 4095.0,
            cfa: Cfa::Grbg,
            colour_matrix: Some([[1.6, -0.4, -0.2], [-0.3, 1.5, -0.2], [0.0, -0.5, 1.5]]),
        };
        let codes = (0..w * h)
            .map(|i| {
                let (x, y) = (f64::from(i % w), f64::from(i / w));
                (300.0 + 3000.0 * (x / f64::from(w)) * (0.5 + 0.5 * (y / 7.0).sin()) + 40.0 * rng.uniform()) as u16
            })
            .collect();
        RawMosaic { width: w, height: h, codes, profile, gains: [1.9, 1.4] }
    }

    fn stored(source: &Source<'_>, keep: Option<&[Rect]>) -> (tempfile::TempDir, PathBuf, u32) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.plf");
        let (w, h) = source.size();
        let mut bytes = Vec::new();
        let crc = write(&mut bytes, source, &stored_rects(w, h, keep)).unwrap();
        std::fs::write(&path, bytes).unwrap();
        (dir, path, crc)
    }

    #[test]
    fn a_raw_frame_reads_back_as_the_whole_frame_demosaiced_in_any_band_and_region() {
        let m = raw(61, 53, 1);
        let full = demosaic(&m.codes, m.width, m.height, &m.profile, m.gains);
        let target = Rect { x: 7, y: 9, w: 30, h: 33 };
        let ball = Rect { x: 40, y: 0, w: 21, h: 20 };
        for keep in [None, Some(&[target, ball][..])] {
            let (_d, path, crc) = stored(&Source::Bayer(&m), keep);
            assert!(is_packed(&path));
            let mut r = PackedReader::open(&path, Some(crc)).unwrap();
            let rect = if keep.is_some() { target } else { Rect { x: 0, y: 0, w: 61, h: 53 } };
            // Bands of odd heights that straddle the stored bands, as training reads them.
            let mut y = rect.y;
            for rows in [1u32, 5, 16, 17, 3, 100] {
                let y1 = (y + rows).min(rect.y + rect.h);
                if y >= y1 {
                    break;
                }
                let mut out = vec![0.0; (y1 - y) as usize * rect.w as usize * 3];
                r.read_rows(y, y1, rect.x, rect.w, &mut out).unwrap();
                for (i, v) in out.iter().enumerate() {
                    let (px, c) = (i / 3, i % 3);
                    let (x, yy) = (rect.x + px as u32 % rect.w, y + px as u32 / rect.w);
                    assert_eq!(*v, full.pixel(x, yy)[c], "pixel ({x}, {yy}) channel {c}");
                }
                y = y1;
            }
            let mut out = vec![0.0; 20 * 21 * 3];
            let got = r.read_rows(0, 20, 40, 21, &mut out);
            assert!(got.is_ok(), "the ball's region reads: {got:?}");
            assert_eq!(out[5 * 21 * 3 + 4 * 3 + 1], full.pixel(44, 5)[1]);
        }
    }

    #[test]
    fn rgb_frames_round_trip_to_sixteen_bits_and_cropped_frames_refuse_what_they_do_not_hold() {
        let mut img = LinearImage::new(40, 37);
        let mut rng = Rng::new(4);
        img.data.iter_mut().for_each(|v| *v = rng.uniform() as f32);
        let target = Rect { x: 10, y: 10, w: 12, h: 12 };
        let (_d, path, crc) = stored(&Source::Rgb(&img), Some(&[target]));
        let mut r = PackedReader::open(&path, Some(crc)).unwrap();
        let mut out = vec![0.0; 12 * 12 * 3];
        r.read_rows(10, 22, 10, 12, &mut out).unwrap();
        for (i, v) in out.iter().enumerate() {
            let (px, c) = (i / 3, i % 3);
            let want = img.pixel(10 + px as u32 % 12, 10 + px as u32 / 12)[c];
            assert!((v - want).abs() <= 0.5 / 65535.0 + 1e-7);
        }
        let mut out = vec![0.0; 3 * 3 * 3];
        match r.read_rows(0, 3, 0, 3, &mut out) {
            Err(FrameError::NotStored { stored, .. }) => assert_eq!(stored, vec![Rect { x: 9, y: 9, w: 14, h: 14 }]),
            other => panic!("expected NotStored, got {other:?}"),
        }
        // The whole frame: the stored box as stored, elsewhere the preview: the average of four
        // 2 × 2 cells of each 8 × 8 block.
        let all = r.read_all().unwrap();
        assert_eq!(all.pixel(12, 12)[..], read_box(&mut r, 12, 12)[..]);
        let cell = |i: u32| (4 * (i / 4 % 2) + i % 2, 4 * (i / 8) + i / 2 % 2);
        for c in 0..3 {
            let avg = (0..16).map(|i| img.pixel(cell(i).0, cell(i).1)[c]).sum::<f32>() / 16.0;
            let (got, want) = (srgb_encode(all.pixel(0, 0)[c]), srgb_encode(avg));
            assert!((got - want).abs() <= 0.5 / 255.0 + 1e-5, "channel {c}: {got} vs {want}");
        }
        assert!(matches!(PackedReader::open(&path, Some(crc ^ 1)), Err(FrameError::Checksum { .. })));
    }

    fn read_box(r: &mut PackedReader, x: u32, y: u32) -> Vec<f32> {
        let mut px = vec![0.0; 3];
        r.read_rows(y, y + 1, x, 1, &mut px).unwrap();
        px
    }

    /// A raw frame stored as a target box and a ball keeps a preview of the rest: `read_all`
    /// shows it outside the regions, near the whole demosaic's block averages; a damaged preview
    /// fails `read_all` by name and leaves the regions readable.
    #[test]
    fn cropped_frames_keep_a_preview_of_the_whole_frame() {
        let m = raw(96, 70, 3);
        let full = demosaic(&m.codes, m.width, m.height, &m.profile, m.gains);
        let target = Rect { x: 30, y: 20, w: 20, h: 20 };
        let (_d, path, crc) = stored(&Source::Bayer(&m), Some(&[target]));
        let mut r = PackedReader::open(&path, Some(crc)).unwrap();
        let p = r.header.preview.expect("a cropped frame has a preview");
        assert_eq!(p.scale, 8);
        let all = r.read_all().unwrap();
        for (x, y) in [(0u32, 0u32), (10, 60), (80, 7), (95, 63)] {
            let (bx, by) = (x / 8 * 8, y / 8 * 8);
            // The four 2 × 2 cells at the block's corner, half-way across, down and both.
            let cell = |i: u32| (bx + 4 * (i / 4 % 2) + i % 2, by + 4 * (i / 8) + i / 2 % 2);
            for c in 0..3 {
                let avg = (0..16).map(|i| full.pixel(cell(i).0, cell(i).1)[c]).sum::<f32>() / 16.0;
                let (got, want) = (srgb_encode(all.pixel(x, y)[c]), srgb_encode(avg));
                assert!((got - want).abs() < 0.06, "({x}, {y}) channel {c}: {got} vs {want}");
            }
        }
        assert_eq!(all.pixel(35, 25)[..], read_box(&mut r, 35, 25)[..]);
        // The whole frame stored: no preview.
        let (_d2, whole, _) = stored(&Source::Bayer(&m), None);
        assert_eq!(PackedReader::open(&whole, None).unwrap().header.preview, None);

        let mut bytes = std::fs::read(&path).unwrap();
        let at = bytes.len() - 3;
        bytes[at] ^= 0x10;
        std::fs::write(&path, &bytes).unwrap();
        let mut r = PackedReader::open(&path, Some(crc)).unwrap();
        let e = r.read_all().unwrap_err().to_string();
        assert!(e.contains("preview"), "{e}");
        let mut out = vec![0.0; 20 * 20 * 3];
        r.read_rows(20, 40, 30, 20, &mut out).unwrap();
    }

    /// An 8-bit camera's frame (values decoded from 8-bit sRGB) is stored as its codes, reads
    /// back value for value, and takes at most half the bytes of 16 bits; one value that is no
    /// such code keeps the frame at 16 bits.
    #[test]
    fn eight_bit_srgb_frames_are_stored_as_their_codes() {
        let table = srgb8_table();
        let mut img = LinearImage::new(33, 21);
        let mut rng = Rng::new(8);
        img.data
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = table[(i / 3 % 33 * 7 + (rng.uniform() * 9.0) as usize) % 256]);
        let header = |path: &Path| PackedReader::open(path, None).unwrap().header;
        let (_d, path, crc) = stored(&Source::Rgb(&img), None);
        assert_eq!(header(&path).layout, Layout::Srgb8);
        let back = PackedReader::open(&path, Some(crc)).unwrap().read_all().unwrap();
        assert_eq!(back.data, img.data);
        let eight = std::fs::metadata(&path).unwrap().len();

        img.data[100] = (img.data[100] + table[img.data[100].to_bits() as usize % 200 + 1]) * 0.5 + 1e-4;
        let (_d2, path16, _) = stored(&Source::Rgb(&img), None);
        assert_eq!(header(&path16).layout, Layout::Rgb { bits: 16 });
        let sixteen = std::fs::metadata(&path16).unwrap().len();
        assert!(2 * eight <= sixteen + 64, "8-bit {eight} bytes against 16-bit {sixteen}");
        // Only the stored regions decide: the odd value outside a target box does not count.
        let target = Rect { x: 20, y: 10, w: 10, h: 8 };
        let (_d3, boxed, _) = stored(&Source::Rgb(&img), Some(&[target]));
        assert_eq!(header(&boxed).layout, Layout::Srgb8);
    }

    #[test]
    fn a_flipped_byte_is_caught_in_its_band_and_a_truncated_file_on_open() {
        let m = raw(64, 48, 2);
        let (_d, path, crc) = stored(&Source::Bayer(&m), None);
        let mut bytes = std::fs::read(&path).unwrap();
        let last = bytes.len() - 2;
        bytes[last] ^= 0x10;
        std::fs::write(&path, &bytes).unwrap();
        let mut r = PackedReader::open(&path, Some(crc)).unwrap();
        let mut out = vec![0.0; 64 * 16 * 3];
        r.read_rows(0, 16, 0, 64, &mut out).unwrap();
        match r.read_rows(32, 48, 0, 64, &mut out) {
            Err(FrameError::Checksum { row0: 40, row1: 48, .. }) => {}
            other => panic!("expected a checksum error in the last band, got {other:?}"),
        }
        std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
        assert!(matches!(PackedReader::open(&path, Some(crc)), Err(FrameError::Format { .. })));
        std::fs::write(&path, &bytes[..20]).unwrap();
        assert!(matches!(PackedReader::open(&path, None), Err(FrameError::Format { .. })));
        std::fs::write(&path, b"P6\n1 1\n65535\n\0\0\0\0\0\0").unwrap();
        assert!(!is_packed(&path));
    }

    #[test]
    fn a_raw_twelve_bit_frame_takes_at_most_its_packed_size() {
        let m = raw(256, 64, 3);
        let (_d, path, _) = stored(&Source::Bayer(&m), None);
        let size = std::fs::metadata(&path).unwrap().len() as usize;
        let packed = 256 * 64 * 12 / 8;
        assert!(size < packed + 1024, "{size} bytes against {packed} packed");
    }
}
