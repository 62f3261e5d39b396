//! Each capture's values on the training lattice, stored as the capture is: training's strided
//! target Gram (which chooses the rank and η) reads these instead of decoding every frame again.
//!
//! The lattice is every `s`-th row and column of the relit region from its corner, `s =
//! ⌈√(w·h / LATTICE_PIXELS)⌉` ([`stride_for`]); a capture's values there are exactly what a
//! pass over the stored frames reads ([`read_frame_lattice`]): a raw mosaic's formed from its
//! codes in memory by the reader's own demosaic of the same window
//! ([`crate::session::packed_frame::read_rows_of_mosaic`]), an RGB frame's read back from the
//! file. So a Gram from these files is the Gram from the frames, bit for bit.
//!
//! `lattice/NNNNNN.bin` (the capture's sequence number):
//!
//! ```text
//! "PLLATT01"
//! u32 × 8  stride, region x, y, w, h, the frame's checksum, lattice rows, lattice columns
//! rows × { columns × 3 f32 (the values), columns u8 (the clip bits), u32 CRC-32 of the two }
//! ```
//!
//! little-endian. The file is a cache of what the frame holds: one that is missing, made for
//! another lattice or another frame (a retaken capture, a changed target box), or damaged
//! leaves the pass to decode that capture's frame, which gives the same values.

use super::frame::{FrameError, FrameReader};
use crate::base::Rect;
use crate::solver::factors::CHANNELS;
use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// The directory of the lattice files in a session.
pub const DIR: &str = "lattice";
const MAGIC: &[u8; 8] = b"PLLATT01";
const HEADER_LEN: u64 = 8 + 8 * 4;

/// Pixels of the lattice training's strided Gram samples by default (`train`'s `eta_pixels`).
pub const LATTICE_PIXELS: usize = 1 << 16;

/// The lattice stride that picks at most about `max_pixels` pixels of `region`:
/// `⌈√(w·h / max_pixels)⌉`, at least 1.
pub fn stride_for(region: Rect, max_pixels: usize) -> u32 {
    let area = f64::from(region.w) * f64::from(region.h);
    (area / max_pixels.max(1) as f64).sqrt().ceil().max(1.0) as u32
}

/// The rows and columns a lattice of `stride` picks in `region` (relative to its corner).
pub fn lattice(region: Rect, stride: u32) -> (Vec<u32>, Vec<usize>) {
    let s = stride.max(1);
    ((0..region.h).step_by(s as usize).collect(), (0..region.w as usize).step_by(s as usize).collect())
}

/// Capture `seq`'s lattice file in the session `dir`.
pub fn path(dir: &Path, seq: u32) -> PathBuf {
    dir.join(DIR).join(format!("{seq:06}.bin"))
}

/// Reads `reader`'s values at the lattice rows `rows` and columns `cols` of `region` into
/// `out` (`rows × cols × 3`, row-major) and their clip bits into `flags`: each row read on its
/// own over the region's width, then the columns picked. `row` and `row_bits` are scratch.
pub fn read_frame_lattice(
    reader: &mut FrameReader,
    region: Rect,
    rows: &[u32],
    cols: &[usize],
    out: &mut [f32],
    flags: &mut [u8],
    (row, row_bits): &mut (Vec<f32>, Vec<u8>),
) -> Result<(), FrameError> {
    let w = region.w as usize;
    row.resize(w * CHANNELS, 0.0);
    row_bits.resize(w, 0);
    for (a, &ry) in rows.iter().enumerate() {
        let (y0, y1) = (region.y + ry, region.y + ry + 1);
        reader.read_rows_clipped(y0, y1, region.x, region.w, row, row_bits)?;
        pick(row, row_bits, cols, &mut out[a * cols.len() * CHANNELS..], &mut flags[a * cols.len()..]);
    }
    Ok(())
}

/// The columns `cols` of a row's values and clip bits.
fn pick(row: &[f32], row_bits: &[u8], cols: &[usize], out: &mut [f32], flags: &mut [u8]) {
    for (b, &cx) in cols.iter().enumerate() {
        out[b * CHANNELS..(b + 1) * CHANNELS].copy_from_slice(&row[cx * CHANNELS..(cx + 1) * CHANNELS]);
        flags[b] = row_bits[cx];
    }
}

/// What a lattice file is for: its stride, the region and the frame it was read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Key {
    pub stride: u32,
    pub region: Rect,
    pub frame_crc: u32,
}

impl Key {
    fn words(&self, rows: usize, cols: usize) -> [u32; 8] {
        let r = self.region;
        [self.stride, r.x, r.y, r.w, r.h, self.frame_crc, rows as u32, cols as u32]
    }
}

/// The lattice file of `key`, each lattice row's values over the region's width read by
/// `read_row(y, values, clip bits)` (`y` in frame coordinates): what a frame reader gives, or
/// its equal from the mosaic in memory.
pub fn bytes<E>(key: Key, mut read_row: impl FnMut(u32, &mut [f32], &mut [u8]) -> Result<(), E>) -> Result<Vec<u8>, E> {
    let (rows, cols) = lattice(key.region, key.stride);
    let mut out = Vec::with_capacity(HEADER_LEN as usize + rows.len() * LatticeFile::row_bytes(cols.len()));
    out.extend_from_slice(MAGIC);
    out.extend(key.words(rows.len(), cols.len()).iter().flat_map(|w| w.to_le_bytes()));
    let (mut values, mut bits) = (vec![0.0f32; cols.len() * CHANNELS], vec![0u8; cols.len()]);
    let w = key.region.w as usize;
    let (mut row, mut row_bits) = (vec![0.0f32; w * CHANNELS], vec![0u8; w]);
    for &ry in &rows {
        read_row(key.region.y + ry, &mut row, &mut row_bits)?;
        pick(&row, &row_bits, &cols, &mut values, &mut bits);
        let start = out.len();
        out.extend(values.iter().flat_map(|v| v.to_le_bytes()));
        out.extend_from_slice(&bits);
        let crc = crc32fast::hash(&out[start..]);
        out.extend_from_slice(&crc.to_le_bytes());
    }
    Ok(out)
}

/// Why a lattice file was not used.
#[derive(Debug, thiserror::Error)]
pub enum LatticeError {
    #[error(transparent)]
    Io(#[from] io::Error),
    #[error("a lattice row fails its checksum")]
    Damaged,
}

/// An open lattice file, read a band of lattice rows at a time.
pub struct LatticeFile {
    file: File,
    cols: usize,
    rows: usize,
}

impl LatticeFile {
    /// The file at `path` when it holds the lattice `key` names; `None` when it is missing or
    /// made for another lattice or frame.
    pub fn open(path: &Path, key: Key) -> Result<Option<Self>, LatticeError> {
        let mut file = match File::open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e.into()),
        };
        let mut head = [0u8; HEADER_LEN as usize];
        if file.read_exact(&mut head).is_err() || &head[..8] != MAGIC {
            return Ok(None);
        }
        let word =
            |i: usize| u32::from_le_bytes([head[8 + 4 * i], head[9 + 4 * i], head[10 + 4 * i], head[11 + 4 * i]]);
        let (rows, cols) = lattice(key.region, key.stride);
        if (0..8).any(|i| word(i) != key.words(rows.len(), cols.len())[i]) {
            return Ok(None);
        }
        let want = HEADER_LEN + (rows.len() * Self::row_bytes(cols.len())) as u64;
        if file.metadata()?.len() != want {
            return Ok(None);
        }
        Ok(Some(LatticeFile { file, cols: cols.len(), rows: rows.len() }))
    }

    fn row_bytes(cols: usize) -> usize {
        cols * (CHANNELS * 4 + 1) + 4
    }

    /// Lattice rows `r0..r1` into `out` (`(r1 − r0) × cols × 3`) and `flags`, each row checked
    /// against its checksum.
    pub fn read_rows(&mut self, r0: usize, r1: usize, out: &mut [f32], flags: &mut [u8]) -> Result<(), LatticeError> {
        assert!(r0 <= r1 && r1 <= self.rows);
        let (cols, rb) = (self.cols, Self::row_bytes(self.cols));
        let mut bytes = vec![0u8; (r1 - r0) * rb];
        self.file.seek(SeekFrom::Start(HEADER_LEN + (r0 * rb) as u64))?;
        self.file.read_exact(&mut bytes)?;
        for (a, rec) in bytes.chunks_exact(rb).enumerate() {
            let (body, crc) = rec.split_at(rb - 4);
            if crc32fast::hash(body).to_le_bytes() != crc {
                return Err(LatticeError::Damaged);
            }
            let (values, bits) = body.split_at(cols * CHANNELS * 4);
            let dst = &mut out[a * cols * CHANNELS..(a + 1) * cols * CHANNELS];
            for (d, v) in dst.iter_mut().zip(values.chunks_exact(4)) {
                *d = f32::from_le_bytes([v[0], v[1], v[2], v[3]]);
            }
            flags[a * cols..(a + 1) * cols].copy_from_slice(bits);
        }
        Ok(())
    }
}

#[cfg(test)]
#[path = "lattice_tests.rs"]
mod tests;
