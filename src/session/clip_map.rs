//! Where the captures clipped, `factors/clip.bin`: for each pixel of the relit region that the
//! sensor clipped in at least one capture, which captures clipped there and the pixel's value in
//! every capture, so relighting can re-solve it without them ([`crate::solver::clipped`]).
//!
//! ```text
//! "PLCLIP01"  u32 LE n
//! entries in pixel order, each:
//!   u32 pixel (row-major in the region)  u16 count  count × u16 capture  count × u8 channels
//!   (bit c: channel c clipped in that capture)  3 × f32 scale t_c
//!   3 × n i16 q_ci (channel-major: each channel's n values together, as relighting reads them),
//!   the value being v_ci ≈ t_c q_ci, t_c = max_i |v_ci| / 32767
//! ```
//!
//! Little-endian throughout. Most pixels clip nowhere and take no room; a pixel that clips takes
//! `6n + 18 + 3·count` bytes (1650 at n = 272). The file is written into `factors.new/` beside the
//! factors and swapped in with them; its CRC32 and entry count are in `meta.json`
//! ([`ClipMeta`]), checked by [`ClipReader::finish`] after the last entry.

use super::SessionError;
use crate::solver::factors::{round_i16, CHANNELS};
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

pub const FILE: &str = "clip.bin";
const MAGIC: &[u8; 8] = b"PLCLIP01";

/// What `meta.json` records of the clip map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClipMeta {
    /// Pixels that clip in at least one capture.
    pub pixels: u64,
    /// Σ over those pixels of the captures that clip there.
    pub clipped_samples: u64,
    /// Pixels of the region.
    pub region_pixels: u64,
    pub crc: u32,
}

impl ClipMeta {
    /// Share of the region's pixels that clip in some capture.
    pub fn fraction(&self) -> f64 {
        self.pixels as f64 / self.region_pixels.max(1) as f64
    }

    /// Mean number of captures that clip at a pixel that clips.
    pub fn mean_captures(&self) -> f64 {
        self.clipped_samples as f64 / self.pixels.max(1) as f64
    }
}

/// Writes the clip map in pixel order.
pub struct ClipWriter {
    path: PathBuf,
    out: BufWriter<File>,
    hasher: crc32fast::Hasher,
    n: usize,
    meta: ClipMeta,
    last: Option<u32>,
    buf: ClipRecords,
}

impl ClipWriter {
    pub fn create(path: &Path, n: usize, region_pixels: u64) -> Result<Self, SessionError> {
        assert!(n <= usize::from(u16::MAX), "captures are indexed by u16");
        let f = File::create(path).map_err(|e| SessionError::io(path, e))?;
        let mut w = ClipWriter {
            path: path.to_owned(),
            out: BufWriter::with_capacity(1 << 20, f),
            hasher: crc32fast::Hasher::new(),
            n,
            meta: ClipMeta { pixels: 0, clipped_samples: 0, region_pixels, crc: 0 },
            last: None,
            buf: ClipRecords::new(n),
        };
        let mut head = MAGIC.to_vec();
        head.extend((n as u32).to_le_bytes());
        w.emit(&head)?;
        Ok(w)
    }

    fn emit(&mut self, bytes: &[u8]) -> Result<(), SessionError> {
        self.hasher.update(bytes);
        self.out.write_all(bytes).map_err(|e| SessionError::io(&self.path, e))
    }

    /// Adds pixel `pixel` (after the last one added), clipped in the captures `clipped`
    /// (non-empty, with the channels that clipped as bits), with `value(i, c)` its value in
    /// capture i, channel c.
    pub fn push(
        &mut self,
        pixel: u32,
        clipped: &[(u16, u8)],
        value: impl Fn(usize, usize) -> f32,
    ) -> Result<(), SessionError> {
        let mut one = std::mem::replace(&mut self.buf, ClipRecords::new(self.n));
        one.clear();
        one.push(pixel, clipped, value);
        let r = self.append(&one);
        self.buf = one;
        r
    }

    /// Adds the pixels of `records` (each after the last one added), as [`ClipWriter::push`]
    /// would one by one: records are built where the values are (a thread's half of a band)
    /// and appended in pixel order.
    pub fn append(&mut self, records: &ClipRecords) -> Result<(), SessionError> {
        assert_eq!(records.n, self.n, "records of the session's captures");
        let Some((first, last)) = records.span else { return Ok(()) };
        assert!(self.last.is_none_or(|l| l < first), "pixels in order");
        self.last = Some(last);
        self.emit(&records.bytes)?;
        self.meta.pixels += records.pixels;
        self.meta.clipped_samples += records.clipped_samples;
        Ok(())
    }

    /// Flushes and syncs the file; returns what `meta.json` records.
    pub fn finish(self) -> Result<ClipMeta, SessionError> {
        let f = self.out.into_inner().map_err(|e| SessionError::io(&self.path, e.into_error()))?;
        f.sync_all().map_err(|e| SessionError::io(&self.path, e))?;
        Ok(ClipMeta { crc: self.hasher.finalize(), ..self.meta })
    }
}

/// Clipped pixels encoded as the clip map stores them, in pixel order, for
/// [`ClipWriter::append`].
#[derive(Debug, Clone)]
pub struct ClipRecords {
    n: usize,
    bytes: Vec<u8>,
    /// A pixel's values, `(channel, capture)`, while it is encoded.
    values: Vec<f32>,
    /// The first and the last pixel held.
    span: Option<(u32, u32)>,
    pixels: u64,
    clipped_samples: u64,
}

impl ClipRecords {
    /// No pixels yet, of `n` captures.
    pub fn new(n: usize) -> Self {
        ClipRecords { n, bytes: Vec::new(), values: Vec::new(), span: None, pixels: 0, clipped_samples: 0 }
    }

    /// Empties the records, keeping the buffer.
    pub fn clear(&mut self) {
        self.bytes.clear();
        self.span = None;
        self.pixels = 0;
        self.clipped_samples = 0;
    }

    /// Pixel `pixel` (after the last one held), clipped in the captures `clipped` (non-empty,
    /// with the channels that clipped as bits), with `value(i, c)` its value in capture i,
    /// channel c: its per-channel step `t_c = max_i |value| / 32767`, then every value in steps.
    pub fn push(&mut self, pixel: u32, clipped: &[(u16, u8)], value: impl Fn(usize, usize) -> f32) {
        assert!(!clipped.is_empty() && self.span.is_none_or(|(_, l)| l < pixel), "pixels in order, each clipped");
        self.span = Some((self.span.map_or(pixel, |(f, _)| f), pixel));
        let n = self.n;
        // The pixel's values channel by channel, gathered once: the step is the largest of
        // each channel's, and every value is stored in steps.
        self.values.clear();
        self.values.extend((0..CHANNELS).flat_map(|c| (0..n).map(move |i| (c, i))).map(|(c, i)| value(i, c)));
        let mut scale = [0.0f32; CHANNELS];
        for (s, vals) in scale.iter_mut().zip(self.values.chunks_exact(n.max(1))) {
            *s = vals.iter().map(|v| v.abs()).fold(0.0, f32::max) / 32767.0;
        }
        let buf = &mut self.bytes;
        buf.extend(pixel.to_le_bytes());
        buf.extend((clipped.len() as u16).to_le_bytes());
        clipped.iter().for_each(|(i, _)| buf.extend(i.to_le_bytes()));
        buf.extend(clipped.iter().map(|&(_, m)| m));
        scale.iter().for_each(|s| buf.extend(s.to_le_bytes()));
        let start = buf.len();
        buf.resize(start + CHANNELS * n * 2, 0);
        for (c, &s) in scale.iter().enumerate() {
            let out = &mut buf[start + c * n * 2..start + (c + 1) * n * 2];
            for (dst, &v) in out.chunks_exact_mut(2).zip(&self.values[c * n..(c + 1) * n]) {
                let q = if s > 0.0 { round_i16(v / s) } else { 0 };
                dst.copy_from_slice(&q.to_le_bytes());
            }
        }
        self.pixels += 1;
        self.clipped_samples += clipped.len() as u64;
    }
}

/// One pixel of the clip map.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClipEntry {
    pub pixel: u32,
    /// Captures that clipped here, as stored.
    pub clipped: Vec<u16>,
    /// For each of `clipped`, the channels that clipped (bit c).
    pub channels: Vec<u8>,
    /// The pixel's value in every capture, `values[c * n + i]` (as stored in i16, see the module
    /// docs).
    pub values: Vec<f32>,
    /// Per channel, the storage step `t_c`: each value is within `t_c / 2` of the frame's.
    pub scale: [f32; CHANNELS],
}

impl ClipEntry {
    /// The captures that clipped here in channel `c`, in stored order.
    pub fn clipped_in(&self, c: usize) -> impl Iterator<Item = u16> + '_ {
        self.clipped.iter().zip(&self.channels).filter(move |(_, &m)| m & (1 << c) != 0).map(|(&i, _)| i)
    }
}

/// Streams the clip map back in pixel order.
pub struct ClipReader {
    path: PathBuf,
    input: BufReader<File>,
    hasher: crc32fast::Hasher,
    n: usize,
    meta: ClipMeta,
    read: u64,
    /// The next entry, read ahead.
    next: Option<ClipEntry>,
    bytes: Vec<u8>,
}

/// A clip map that does not check out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("clip map {path} is damaged ({why}); run `probelight train` again")]
pub struct ClipDamaged {
    pub path: PathBuf,
    pub why: &'static str,
}

impl ClipReader {
    pub fn open(factors_dir: &Path, meta: ClipMeta, n: usize) -> Result<Self, SessionError> {
        let path = factors_dir.join(FILE);
        let f = File::open(&path).map_err(|e| SessionError::io(&path, e))?;
        let mut r = ClipReader {
            path,
            input: BufReader::with_capacity(1 << 20, f),
            hasher: crc32fast::Hasher::new(),
            n,
            meta,
            read: 0,
            next: None,
            bytes: Vec::new(),
        };
        let mut head = [0u8; 12];
        r.take(&mut head)?;
        if &head[..8] != MAGIC || u32::from_le_bytes([head[8], head[9], head[10], head[11]]) as usize != n {
            return Err(r.damaged("not a clip map of the session's captures").into());
        }
        r.advance()?;
        Ok(r)
    }

    fn damaged(&self, why: &'static str) -> ClipDamaged {
        ClipDamaged { path: self.path.clone(), why }
    }

    fn take(&mut self, buf: &mut [u8]) -> Result<(), ClipDamaged> {
        self.input.read_exact(buf).map_err(|_| self.damaged("shorter than its meta says"))?;
        self.hasher.update(buf);
        Ok(())
    }

    /// Reads the entry after the current one into `next` (none after the last).
    fn advance(&mut self) -> Result<(), ClipDamaged> {
        if self.read == self.meta.pixels {
            self.next = None;
            return Ok(());
        }
        let mut head = [0u8; 6];
        self.take(&mut head)?;
        let pixel = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let count = usize::from(u16::from_le_bytes([head[4], head[5]]));
        if count == 0 || count > self.n || self.next.as_ref().is_some_and(|e| e.pixel >= pixel) {
            return Err(self.damaged("an entry is out of order or out of range"));
        }
        let mut bytes = std::mem::take(&mut self.bytes);
        bytes.resize(3 * count + 4 * CHANNELS + 6 * self.n, 0);
        let r = self.take(&mut bytes);
        let mut e = self.next.take().unwrap_or_default();
        e.pixel = pixel;
        e.clipped.clear();
        e.clipped.extend(bytes[..2 * count].chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])));
        e.channels.clear();
        e.channels.extend_from_slice(&bytes[2 * count..3 * count]);
        let sb = &bytes[3 * count..3 * count + 4 * CHANNELS];
        for (c, s) in e.scale.iter_mut().enumerate() {
            *s = f32::from_le_bytes([sb[4 * c], sb[4 * c + 1], sb[4 * c + 2], sb[4 * c + 3]]);
        }
        e.values.clear();
        let qs = &bytes[3 * count + 4 * CHANNELS..];
        for (plane, &t) in qs.chunks_exact(2 * self.n).zip(&e.scale) {
            e.values.extend(plane.chunks_exact(2).map(|b| f32::from(i16::from_le_bytes([b[0], b[1]])) * t));
        }
        self.bytes = bytes;
        r?;
        if e.clipped.iter().any(|&i| usize::from(i) >= self.n) || e.channels.iter().any(|&m| m == 0 || m > 0b111) {
            return Err(self.damaged("a capture index or channel mask is out of range"));
        }
        self.read += 1;
        self.next = Some(e);
        Ok(())
    }

    /// Calls `f` for each entry whose pixel lies before `end`, in order.
    pub fn until(&mut self, end: u32, mut f: impl FnMut(&ClipEntry)) -> Result<(), ClipDamaged> {
        while let Some(e) = self.next.as_ref().filter(|e| e.pixel < end) {
            f(e);
            self.advance()?;
        }
        Ok(())
    }

    /// After the last entry: whether what was read is what training wrote.
    pub fn finish(mut self) -> Result<(), ClipDamaged> {
        self.until(u32::MAX, |_| {})?;
        if self.hasher.clone().finalize() != self.meta.crc {
            return Err(self.damaged("checksum mismatch"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests;
