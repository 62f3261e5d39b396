//! Frames on disk. Sessions of format version 2 store them in their sensor's own form
//! ([`super::packed_frame`]); version 1 stored binary 16-bit PPM (Netpbm `P6`, maxval 65535,
//! big-endian samples), linear, relative to sensor white, which still reads: any image tool
//! opens them, rows sit at a fixed offset, and each band of [`CRC_BAND_ROWS`] rows has a CRC32
//! (kept in the capture log), checked as the rows stream past. [`FrameReader`] reads both.

use super::packed_frame::{self, PackedReader};
use crate::base::{LinearImage, Rect};
use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Rows per checksummed band.
pub const CRC_BAND_ROWS: u32 = 16;

#[derive(Debug, thiserror::Error)]
pub enum FrameError {
    #[error("cannot read frame {path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("frame {path} is not a 16-bit binary PPM: {why}")]
    Ppm { path: PathBuf, why: PpmError },
    #[error("frame {path} is damaged or not a probelight frame: {why}")]
    Packed { path: PathBuf, why: packed_frame::PackedError },
    #[error("frame {path} is {got_w}x{got_h}, the session is {want_w}x{want_h}")]
    Size { path: PathBuf, got_w: u32, got_h: u32, want_w: u32, want_h: u32 },
    #[error("frame {path}: rows {row0}..{row1} fail their checksum (the file changed on disk)")]
    Checksum { path: PathBuf, row0: u32, row1: u32 },
    #[error("frame {path} does not store {rect:?} (it stores only {stored:?}: the session's target box and ball)")]
    NotStored { path: PathBuf, rect: Rect, stored: Vec<Rect> },
}

/// What is wrong with a 16-bit PPM frame's header or length.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PpmError {
    #[error("header ends early")]
    HeaderEndsEarly,
    #[error("header too long")]
    HeaderTooLong,
    #[error("expected P6 with maxval 65535")]
    NotP6,
    #[error("bad width")]
    Width,
    #[error("bad height")]
    Height,
    #[error("file length does not match its header (truncated?)")]
    Length,
}

/// A frame open for band reads, in either stored form.
pub enum FrameReader {
    Ppm(PpmReader),
    Packed(PackedReader),
}

impl FrameReader {
    /// Opens a frame by its form; `crcs` are the checksums from the log (a PPM's band CRCs, a
    /// packed frame's header CRC; empty: not checked).
    pub fn open(path: &Path, crcs: Vec<u32>) -> Result<Self, FrameError> {
        if packed_frame::is_packed(path) {
            Ok(FrameReader::Packed(PackedReader::open(path, crcs.first().copied())?))
        } else {
            Ok(FrameReader::Ppm(PpmReader::open(path, crcs)?))
        }
    }

    pub fn size(&self) -> (u32, u32) {
        match self {
            FrameReader::Ppm(r) => (r.width, r.height),
            FrameReader::Packed(r) => (r.header.width, r.header.height),
        }
    }

    /// Checks the frame's size against the session's.
    pub fn expect_size(&self, width: u32, height: u32) -> Result<(), FrameError> {
        let (got_w, got_h) = self.size();
        if (got_w, got_h) != (width, height) {
            let path = match self {
                FrameReader::Ppm(r) => r.path.clone(),
                FrameReader::Packed(r) => r.path().to_owned(),
            };
            return Err(FrameError::Size { path, got_w, got_h, want_w: width, want_h: height });
        }
        Ok(())
    }

    /// Reads rows `y0..y1`, columns `x0..x0+w`, as linear RGB into `out` (w × rows × 3).
    pub fn read_rows(&mut self, y0: u32, y1: u32, x0: u32, w: u32, out: &mut [f32]) -> Result<(), FrameError> {
        match self {
            FrameReader::Ppm(r) => r.read_rows(y0, y1, x0, w, out),
            FrameReader::Packed(r) => r.read_rows(y0, y1, x0, w, out),
        }
    }

    /// As [`FrameReader::read_rows`], and sets in `clipped` (w × rows) bit c of each pixel whose
    /// channel c the sensor clipped: a sample at the format's largest code (relative value ≥
    /// [`CLIP_LEVEL`]); for a raw mosaic all three bits when any site of the demosaic's 3 × 3
    /// neighbourhood is at the sensor's white level (the colour matrix mixes the channels).
    pub fn read_rows_clipped(
        &mut self,
        y0: u32,
        y1: u32,
        x0: u32,
        w: u32,
        out: &mut [f32],
        clipped: &mut [u8],
    ) -> Result<(), FrameError> {
        assert_eq!(clipped.len(), (y1 - y0) as usize * w as usize);
        match self {
            FrameReader::Ppm(r) => {
                r.read_rows(y0, y1, x0, w, out)?;
                mark_clipped(out, clipped);
                Ok(())
            }
            FrameReader::Packed(r) => r.read_rows_clipped(y0, y1, x0, w, out, Some(clipped)),
        }
    }

    /// A raw mosaic's samples and clip bits ([`PackedReader::read_mosaic`]); any other frame is
    /// refused.
    pub fn read_mosaic(
        &mut self,
        y0: u32,
        y1: u32,
        x0: u32,
        w: u32,
        out: &mut [f32],
        clipped: &mut [u8],
    ) -> Result<(), FrameError> {
        match self {
            FrameReader::Ppm(r) => {
                Err(FrameError::Packed { path: r.path.clone(), why: packed_frame::PackedError::NotMosaic })
            }
            FrameReader::Packed(r) => r.read_mosaic(y0, y1, x0, w, out, clipped),
        }
    }

    /// Reads the whole frame (a packed frame that stores only some regions: black elsewhere).
    pub fn read_all(&mut self) -> Result<LinearImage, FrameError> {
        match self {
            FrameReader::Ppm(r) => r.read_all(),
            FrameReader::Packed(r) => r.read_all(),
        }
    }
}

/// A relative value at or above this is the format's largest code: above `(2¹⁶ − 2)/(2¹⁶ − 1)`,
/// the next code down at 16 bits, and below 1 by more than f32 rounding of `code / (2^bits − 1)`.
pub const CLIP_LEVEL: f32 = 1.0 - 1.0 / 262_144.0;

/// Bit c of `clipped[p]`: channel c of pixel p (interleaved RGB in `rgb`) is at [`CLIP_LEVEL`].
pub fn mark_clipped(rgb: &[f32], clipped: &mut [u8]) {
    for (m, px) in clipped.iter_mut().zip(rgb.chunks_exact(3)) {
        *m = px.iter().enumerate().fold(0, |m, (c, &x)| m | (u8::from(x >= CLIP_LEVEL) << c));
    }
}

/// Writes a frame and returns the CRC of each band of rows.
pub fn write_ppm16(w: &mut impl Write, img: &LinearImage) -> io::Result<Vec<u32>> {
    let mut crcs = Vec::new();
    let mut hasher = crc32fast::Hasher::new();
    crate::image_io::write_ppm16(w, img, |y, row| {
        hasher.update(row);
        if (y + 1) % CRC_BAND_ROWS == 0 || y + 1 == img.height {
            crcs.push(std::mem::take(&mut hasher).finalize());
        }
    })?;
    Ok(crcs)
}

/// A 16-bit PPM frame open for band reads, checking band CRCs as rows are read in order.
pub struct PpmReader {
    path: PathBuf,
    file: File,
    pub width: u32,
    pub height: u32,
    data_offset: u64,
    crcs: Vec<u32>,
    hasher: crc32fast::Hasher,
    next_row: u32,
    buf: Vec<u8>,
}

impl PpmReader {
    /// Opens a frame; `crcs` are the band checksums from the log (empty: no checking).
    pub fn open(path: &Path, crcs: Vec<u32>) -> Result<Self, FrameError> {
        let io_err = |source| FrameError::Io { path: path.to_owned(), source };
        let fmt_err = |why: PpmError| FrameError::Ppm { path: path.to_owned(), why };
        let file = File::open(path).map_err(io_err)?;
        let mut reader = BufReader::new(file);
        let mut header = Vec::new();
        // P6 <ws> W <ws> H <ws> 65535 <single ws>; no comments in our own files.
        let mut fields = Vec::new();
        while fields.len() < 4 {
            let mut tok = Vec::new();
            loop {
                let mut byte = [0u8];
                reader.read_exact(&mut byte).map_err(|_| fmt_err(PpmError::HeaderEndsEarly))?;
                header.push(byte[0]);
                if byte[0].is_ascii_whitespace() {
                    if !tok.is_empty() {
                        break;
                    }
                } else {
                    tok.push(byte[0]);
                }
                if header.len() > 64 {
                    return Err(fmt_err(PpmError::HeaderTooLong));
                }
            }
            fields.push(String::from_utf8_lossy(&tok).into_owned());
        }
        if fields[0] != "P6" || fields[3] != "65535" {
            return Err(fmt_err(PpmError::NotP6));
        }
        let width: u32 = fields[1].parse().map_err(|_| fmt_err(PpmError::Width))?;
        let height: u32 = fields[2].parse().map_err(|_| fmt_err(PpmError::Height))?;
        let data_offset = header.len() as u64;
        let mut file = reader.into_inner();
        let len = file.seek(SeekFrom::End(0)).map_err(io_err)?;
        if len != data_offset + u64::from(width) * u64::from(height) * 6 {
            return Err(fmt_err(PpmError::Length));
        }
        Ok(PpmReader {
            path: path.to_owned(),
            file,
            width,
            height,
            data_offset,
            crcs,
            hasher: crc32fast::Hasher::new(),
            next_row: 0,
            buf: Vec::new(),
        })
    }

    /// Reads rows `y0..y1`, columns `x0..x0+w`, as linear RGB into `out` (w × rows × 3).
    /// Bands are checksummed when rows are read from the top in order (as training does).
    pub fn read_rows(&mut self, y0: u32, y1: u32, x0: u32, w: u32, out: &mut [f32]) -> Result<(), FrameError> {
        assert!(y1 <= self.height && x0 + w <= self.width);
        assert_eq!(out.len(), (y1 - y0) as usize * w as usize * 3);
        let row_bytes = self.width as usize * 6;
        self.buf.resize((y1 - y0) as usize * row_bytes, 0);
        let io_err = |source| FrameError::Io { path: self.path.clone(), source };
        self.file.seek(SeekFrom::Start(self.data_offset + u64::from(y0) * row_bytes as u64)).map_err(io_err)?;
        self.file.read_exact(&mut self.buf).map_err(io_err)?;
        if !self.crcs.is_empty() && y0 == self.next_row {
            for y in y0..y1 {
                let r = (y - y0) as usize;
                self.hasher.update(&self.buf[r * row_bytes..(r + 1) * row_bytes]);
                if (y + 1) % CRC_BAND_ROWS == 0 || y + 1 == self.height {
                    let band = (y / CRC_BAND_ROWS) as usize;
                    let got = std::mem::take(&mut self.hasher).finalize();
                    if self.crcs.get(band) != Some(&got) {
                        return Err(FrameError::Checksum {
                            path: self.path.clone(),
                            row0: band as u32 * CRC_BAND_ROWS,
                            row1: y + 1,
                        });
                    }
                }
            }
            self.next_row = y1;
        }
        for r in 0..(y1 - y0) as usize {
            let src = &self.buf[r * row_bytes + x0 as usize * 6..r * row_bytes + (x0 + w) as usize * 6];
            let dst = &mut out[r * w as usize * 3..(r + 1) * w as usize * 3];
            for (d, s) in dst.iter_mut().zip(src.chunks_exact(2)) {
                *d = f32::from(u16::from_be_bytes([s[0], s[1]])) / 65535.0;
            }
        }
        Ok(())
    }

    /// Reads the whole frame.
    pub fn read_all(&mut self) -> Result<LinearImage, FrameError> {
        let mut img = LinearImage::new(self.width, self.height);
        let (w, h) = (self.width, self.height);
        self.read_rows(0, h, 0, w, &mut img.data)?;
        Ok(img)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(w: u32, h: u32) -> LinearImage {
        let mut img = LinearImage::new(w, h);
        for (i, x) in img.data.iter_mut().enumerate() {
            *x = (i % 1000) as f32 / 999.0;
        }
        img
    }

    #[test]
    fn band_reads_match_and_checksums_catch_a_flipped_byte() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.ppm");
        let img = sample(37, 41);
        let mut bytes = Vec::new();
        let crcs = write_ppm16(&mut bytes, &img).unwrap();
        assert_eq!(crcs.len(), 3);
        std::fs::write(&path, &bytes).unwrap();
        // The image crate (an ordinary tool) reads it too.
        let other = crate::image_io::load(&path, crate::base::transfer::Transfer::Auto).unwrap();
        assert_eq!(other.width, 37);
        let mut r = PpmReader::open(&path, crcs.clone()).unwrap();
        let mut all = Vec::new();
        for (y0, y1) in [(0, 5), (5, 20), (20, 41)] {
            let mut out = vec![0.0; (y1 - y0) as usize * 37 * 3];
            r.read_rows(y0, y1, 0, 37, &mut out).unwrap();
            all.extend(out);
        }
        for (a, b) in all.iter().zip(&img.data) {
            assert!((a - b).abs() <= 0.5 / 65535.0 + 1e-7);
        }
        let mut sub = vec![0.0; 2 * 4 * 3];
        r.read_rows(10, 12, 3, 4, &mut sub).unwrap();
        assert!((sub[0] - img.pixel(3, 10)[0]).abs() < 1e-4);

        let last = bytes.len() - 3;
        bytes[last] ^= 0x40;
        std::fs::write(&path, &bytes).unwrap();
        let mut r = PpmReader::open(&path, crcs).unwrap();
        let mut out = vec![0.0; 41 * 37 * 3];
        match r.read_rows(0, 41, 0, 37, &mut out) {
            Err(FrameError::Checksum { row0: 32, .. }) => {}
            other => panic!("expected a checksum error in the last band, got {other:?}"),
        }
        std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
        assert!(matches!(PpmReader::open(&path, vec![]), Err(FrameError::Ppm { .. })));
    }
}
