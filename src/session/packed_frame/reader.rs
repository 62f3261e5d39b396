//! Reading a packed frame: the header checked against itself and the file, then rectangles
//! decoded band by band (CRC-checked, a raw mosaic demosaiced with its neighbour rows), with
//! the sites at sensor white marked for the clip map.

use super::bayer::bayer_rows;
use super::{Band, Header, Layout, MAGIC, MAX_HEADER, MAX_PIXELS};
use crate::base::transfer::srgb8_table;
use crate::base::{LinearImage, Rect};
use crate::session::codec::{self, CodecError};
use crate::session::frame::FrameError;
use crate::session::frame_preview;
use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// A packed frame open for reads of rectangles inside its stored regions.
pub struct PackedReader {
    path: PathBuf,
    file: File,
    pub header: Header,
    data_offset: u64,
    /// The last band read: (region, band), its samples and how far they are decoded. Training
    /// reads bands of its own height, so neighbouring reads share bands; a lattice's rows need
    /// only a band's first rows, and only those are decoded. (The rows a read gathers from it
    /// are not kept: 272 readers kept 5.6 MB of them at 2592 wide; nor are the band's bytes,
    /// read again where a later read needs more of its rows.)
    cache: Option<Box<Cached>>,
}

/// [`PackedReader`]'s last band.
struct Cached {
    key: (usize, usize),
    samples: Vec<u16>,
    progress: codec::Progress,
}

/// What is wrong with a stored frame (`.plf`): its header, its index or a band.
#[derive(Debug, thiserror::Error)]
pub enum PackedError {
    #[error("shorter than its header")]
    ShortHeader,
    #[error("not a probelight frame (no PLFRAME1 mark)")]
    NoMark,
    #[error("header length {hlen} does not fit the file of {len} bytes (truncated?)")]
    HeaderLength { hlen: u32, len: u64 },
    #[error("bad header: {0}")]
    Header(serde_json::Error),
    #[error("bit depth {0} outside 1..16")]
    BitDepth(u32),
    #[error("zero rows a band")]
    ZeroBandRows,
    #[error("{width}x{height} is larger than any sensor")]
    TooLarge { width: u32, height: u32 },
    #[error("region {index} ({rect:?}) lies outside the {width}x{height} frame")]
    RegionOutside { index: usize, rect: Rect, width: u32, height: u32 },
    #[error("region {index} has {bands} bands for {rows} rows")]
    Bands { index: usize, bands: usize, rows: u32 },
    #[error("region {index}: a band ends at byte {end} of {len} (truncated?)")]
    BandPastEnd { index: usize, end: u64, len: u64 },
    #[error("preview scale {scale} for a {width}x{height} frame")]
    PreviewScale { scale: u32, width: u32, height: u32 },
    #[error("the preview ends at byte {end} of {len} (truncated?)")]
    PreviewPastEnd { end: u64, len: u64 },
    #[error("rows {row0}..{row1}: {source}")]
    Rows { row0: u32, row1: u32, source: CodecError },
    #[error("{what} fails its checksum")]
    Checksum { what: &'static str },
    #[error("the preview: {0}")]
    Preview(CodecError),
    #[error("holds RGB, not a raw sensor mosaic (train it with RGB factors)")]
    NotMosaic,
}

impl PackedReader {
    /// Opens a frame; `crc` is the header's CRC from the log (`None`: not checked).
    pub fn open(path: &Path, crc: Option<u32>) -> Result<Self, FrameError> {
        let io_err = |source| FrameError::Io { path: path.to_owned(), source };
        let fmt_err = |why: PackedError| FrameError::Packed { path: path.to_owned(), why };
        let mut file = File::open(path).map_err(io_err)?;
        let len = file.seek(SeekFrom::End(0)).map_err(io_err)?;
        file.seek(SeekFrom::Start(0)).map_err(io_err)?;
        let mut head = [0u8; 12];
        file.read_exact(&mut head).map_err(|_| fmt_err(PackedError::ShortHeader))?;
        if &head[..8] != MAGIC {
            return Err(fmt_err(PackedError::NoMark));
        }
        let hlen = u32::from_le_bytes([head[8], head[9], head[10], head[11]]);
        if hlen > MAX_HEADER || u64::from(hlen) + 16 > len {
            return Err(fmt_err(PackedError::HeaderLength { hlen, len }));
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
        let header: Header = serde_json::from_slice(&json).map_err(|e| fmt_err(PackedError::Header(e)))?;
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
        self.read_rows_clipped(y0, y1, x0, w, out, None)
    }

    /// As [`PackedReader::read_rows`], marking in `clipped` the pixels the sensor clipped (see
    /// [`crate::session::frame::FrameReader::read_rows_clipped`]).
    pub fn read_rows_clipped(
        &mut self,
        y0: u32,
        y1: u32,
        x0: u32,
        w: u32,
        out: &mut [f32],
        clipped: Option<&mut [u8]>,
    ) -> Result<(), FrameError> {
        let want = Rect { x: x0, y: y0, w, h: y1 - y0 };
        assert_eq!(out.len(), want.w as usize * want.h as usize * 3);
        let ri = self.region_holding(want)?;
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
                if let Some(clipped) = clipped {
                    crate::session::frame::mark_clipped(out, clipped);
                }
            }
            Layout::Bayer { profile, gains } => {
                // The rows a demosaic reads: one beyond each side, inside the region.
                let ya = y0.saturating_sub(1).max(rect.y);
                let yb = (y1 + 1).min(rect.y + rect.h);
                let mut window = Vec::new();
                self.samples(ri, ya, yb, &mut window)?;
                let win = Rect { x: rect.x, y: ya, w: rect.w, h: yb - ya };
                bayer_rows(&window, win, want, (&profile, gains), out, clipped);
            }
        }
        Ok(())
    }

    /// The raw mosaic's samples of rows `y0..y1`, columns `x0..x0+w`, into `out` (w × rows):
    /// each relative to white with its colour's white-balance gain, `g_c (code − black) /
    /// (white − black)`, nothing clamped (what the mosaic factors are built from); in `clipped`
    /// bit c of each sample of colour c at or above the sensor's white level. A frame that is not
    /// a raw mosaic is refused.
    pub fn read_mosaic(
        &mut self,
        y0: u32,
        y1: u32,
        x0: u32,
        w: u32,
        out: &mut [f32],
        clipped: &mut [u8],
    ) -> Result<(), FrameError> {
        let want = Rect { x: x0, y: y0, w, h: y1 - y0 };
        assert_eq!(out.len(), want.w as usize * want.h as usize);
        assert_eq!(clipped.len(), out.len());
        let Layout::Bayer { profile, gains } = self.header.layout.clone() else {
            return Err(FrameError::Packed { path: self.path.clone(), why: PackedError::NotMosaic });
        };
        let ri = self.region_holding(want)?;
        let rect = self.header.regions[ri].rect;
        let mut window = Vec::new();
        self.samples(ri, y0, y1, &mut window)?;
        let span = 1.0 / (profile.white_level - profile.black_level);
        let gain = [gains[0] * span, span, gains[1] * span];
        let (black, white) = (profile.black_level, profile.white_level);
        for (r, (dst, flags)) in out.chunks_exact_mut(w as usize).zip(clipped.chunks_exact_mut(w as usize)).enumerate()
        {
            let y = y0 + r as u32;
            let colours = [profile.cfa.colour_at(x0, y), profile.cfa.colour_at(x0 + 1, y)];
            let src = &window[r * rect.w as usize + (x0 - rect.x) as usize..][..w as usize];
            for (col, ((d, f), &code)) in dst.iter_mut().zip(flags.iter_mut()).zip(src).enumerate() {
                let c = colours[col & 1];
                let code = f64::from(code);
                *d = ((code - black) * gain[c]) as f32;
                *f = if code >= white { 1 << c } else { 0 };
            }
        }
        Ok(())
    }

    /// The stored region that holds `want`.
    fn region_holding(&self, want: Rect) -> Result<usize, FrameError> {
        self.header.regions.iter().position(|r| r.rect.contains(&want)).ok_or_else(|| FrameError::NotStored {
            path: self.path.clone(),
            rect: want,
            stored: self.header.regions.iter().map(|r| r.rect).collect(),
        })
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
            let from = y0.max(band_y0) - band_y0;
            let to = y1.min(band_y0 + rows) - band_y0;
            let decoded = self.band(ri, b as usize, rows, to, &lay)?;
            out.extend_from_slice(&decoded[from as usize * lay.row_len..to as usize * lay.row_len]);
        }
        Ok(())
    }

    /// Band `b` of region `ri` (`rows` rows), decoded at least to row `need` (from the cache
    /// when it was the last one and got that far).
    fn band(&mut self, ri: usize, b: usize, rows: u32, need: u32, lay: &codec::Layout) -> Result<&[u16], FrameError> {
        let key = (ri, b);
        let done = self.cache.as_ref().filter(|c| c.key == key).map_or(0, |c| c.progress.rows);
        if self.cache.as_ref().is_none_or(|c| c.key != key) || done < need as usize {
            let band = self.header.regions[ri].bands[b];
            // Read and checked, decoded as far as asked, then let go: only the decoded rows are
            // kept.
            let rect = self.header.regions[ri].rect;
            let row0 = rect.y + b as u32 * self.header.band_rows;
            let bytes = self.band_bytes(band).map_err(|e| match e {
                BandRead::Io(source) => FrameError::Io { path: self.path.clone(), source },
                BandRead::Crc => FrameError::Checksum { path: self.path.clone(), row0, row1: row0 + rows },
            })?;
            let mut cached = match self.cache.take() {
                Some(c) if c.key == key => c,
                other => Box::new(Cached {
                    key,
                    samples: other.map(|c| c.samples).unwrap_or_default(),
                    progress: codec::Progress::default(),
                }),
            };
            cached.samples.resize(rows as usize * lay.row_len, 0);
            codec::decode_rows(&bytes, lay, &mut cached.samples, need as usize, &mut cached.progress).map_err(
                |source: CodecError| FrameError::Packed {
                    path: self.path.clone(),
                    why: PackedError::Rows { row0, row1: row0 + rows, source },
                },
            )?;
            self.cache = Some(cached);
        }
        Ok(self.cache.as_ref().map(|c| c.samples.as_slice()).unwrap_or(&[]))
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

    fn damaged(&self, e: BandRead, what: &'static str) -> FrameError {
        match e {
            BandRead::Io(source) => FrameError::Io { path: self.path.clone(), source },
            BandRead::Crc => FrameError::Packed { path: self.path.clone(), why: PackedError::Checksum { what } },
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
                    .map_err(|e| FrameError::Packed { path: self.path.clone(), why: PackedError::Preview(e) })?;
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

/// Checks a header against itself and the `data_len` bytes that follow it.
fn validate(h: &Header, data_len: u64) -> Result<(), PackedError> {
    let bits = h.layout.bits();
    if !(1..=16).contains(&bits) {
        return Err(PackedError::BitDepth(bits));
    }
    if h.band_rows == 0 {
        return Err(PackedError::ZeroBandRows);
    }
    if u64::from(h.width) * u64::from(h.height) > MAX_PIXELS {
        return Err(PackedError::TooLarge { width: h.width, height: h.height });
    }
    for (i, r) in h.regions.iter().enumerate() {
        let rect = r.rect;
        if rect.w == 0
            || rect.h == 0
            || u64::from(rect.x) + u64::from(rect.w) > u64::from(h.width)
            || u64::from(rect.y) + u64::from(rect.h) > u64::from(h.height)
        {
            return Err(PackedError::RegionOutside { index: i, rect, width: h.width, height: h.height });
        }
        if r.bands.len() as u64 != u64::from(rect.h.div_ceil(h.band_rows)) {
            return Err(PackedError::Bands { index: i, bands: r.bands.len(), rows: rect.h });
        }
        if let Some(b) = r.bands.iter().find(|b| b.offset + u64::from(b.len) > data_len) {
            return Err(PackedError::BandPastEnd { index: i, end: b.offset + u64::from(b.len), len: data_len });
        }
    }
    if let Some(p) = h.preview {
        if p.scale == 0 || p.scale > h.width.max(h.height).max(2) {
            return Err(PackedError::PreviewScale { scale: p.scale, width: h.width, height: h.height });
        }
        if p.band.offset + u64::from(p.band.len) > data_len {
            return Err(PackedError::PreviewPastEnd { end: p.band.offset + u64::from(p.band.len), len: data_len });
        }
    }
    Ok(())
}
