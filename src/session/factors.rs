//! Trained factors on disk, `factors/`:
//!
//! * `meta.json`: sizes, ranks, checksums, the η chosen for the session (if any), and for
//!   factors kept in a raw sensor's mosaic where its samples are (`meta.rs`);
//! * `prior.bin`: per channel `S̄`, `σ`, `U_k`, `V_k` as little-endian f64 (magic `PLPRIOR1`);
//! * `b.i16`: `B` as little-endian i16 (scales from `V_k`, see [`crate::solver::factors`]),
//!   band after band of whole rows; within a row, blocks of 8 pixels, each block laid out
//!   `(channel, j / 2, lane, j % 2)` ([`B_LAYOUT`]; the rank padded to even, a row's last block
//!   to 8 lanes). Factors written before as `(channel, j, lane)` ([`LEGACY_B_LAYOUT`]) are
//!   rearranged band by band as they are read;
//! * `mean.f32`: `Ī` pixel-major `(pixel, channel)`, little-endian f32;
//! * a raw session's `b.i16` and `mean.f32` hold one value a sample of the mosaic instead
//!   ([`MOSAIC_B_LAYOUT`], [`crate::solver::factors::plane`]);
//! * `clip.bin`: where the captures clipped ([`super::clip_map`]).
//!
//! This module owns the format: the names, the layout, the checksums. [`FactorWriter`] writes a
//! complete `factors.new/` band by band and swaps it in with renames, so a crash leaves the old
//! factors or the new ones, never a mix; [`FactorReader`] streams the bands back and checks the
//! checksums at the end.

use super::{atomic, BadFile, SessionError};
use crate::solver::factors::plane;
use crate::solver::factors::{b_index, b_len, blocks_per_row, CHANNELS, LANES};
use crate::solver::ChannelPrior;
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

pub const DIR: &str = "factors";
/// Where a training writes before the swap.
const NEW_DIR: &str = "factors.new";
const META: &str = "meta.json";
const PRIOR: &str = "prior.bin";
const B_FILE: &str = "b.i16";
const MEAN_FILE: &str = "mean.f32";
/// The layout of `b.i16` this build writes: blocks of 8 pixels of a row,
/// `(channel, j / 2, lane, j % 2)`.
pub const B_LAYOUT: &str = "blocks8-c-jpair-lane";
/// The layout of earlier builds, `(channel, j, lane)`, which this build reads.
pub const LEGACY_B_LAYOUT: &str = "blocks8-c-j-lane";
/// The layout of factors kept in a raw sensor's mosaic ([`MosaicFactors`],
/// [`crate::solver::factors::plane`]): one value a sample, each row's two colour phases in
/// blocks of 8, `(j / 2, lane, j % 2)`.
pub const MOSAIC_B_LAYOUT: &str = "mosaic-phases-blocks8-jpair-lane";
const MAGIC: &[u8; 8] = b"PLPRIOR1";

pub use meta::{load_meta, meta_path, save_meta, FactorMeta, MosaicFactors};

/// The bytes a relight streams from the session's factors: `b.i16` and `mean.f32`.
pub fn streamed_bytes(session: &Path) -> Result<u64, SessionError> {
    [B_FILE, MEAN_FILE].iter().try_fold(0, |sum, name| {
        let path = session.join(DIR).join(name);
        Ok(sum + std::fs::metadata(&path).map_err(|e| SessionError::io(&path, e))?.len())
    })
}

/// Serialises the three channel priors.
pub fn encode_priors(priors: &[ChannelPrior]) -> Vec<u8> {
    let mut out = MAGIC.to_vec();
    let (m, n) = (priors[0].m, priors[0].n);
    for v in [m, n, priors.len()] {
        out.extend_from_slice(&(v as u32).to_le_bytes());
    }
    for p in priors {
        out.extend_from_slice(&(p.rank() as u32).to_le_bytes());
        out.extend_from_slice(&p.total_variance.to_le_bytes());
        for v in [&p.mean, &p.sigma, &p.u, &p.v] {
            for x in v.iter() {
                out.extend_from_slice(&x.to_le_bytes());
            }
        }
    }
    out
}

/// Parses what [`encode_priors`] wrote.
pub fn decode_priors(bytes: &[u8], path: &Path) -> Result<Vec<ChannelPrior>, SessionError> {
    let bad = |why: &'static str| SessionError::BadManifest { path: path.to_owned(), why: BadFile::Prior(why) };
    let mut r = bytes;
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic).map_err(|_| bad("too short"))?;
    if &magic != MAGIC {
        return Err(bad("not a probelight prior"));
    }
    let u32s = |r: &mut &[u8]| -> Result<usize, SessionError> {
        let mut b = [0u8; 4];
        r.read_exact(&mut b).map_err(|_| bad("truncated"))?;
        Ok(u32::from_le_bytes(b) as usize)
    };
    let (m, n, channels) = (u32s(&mut r)?, u32s(&mut r)?, u32s(&mut r)?);
    let f64s = |r: &mut &[u8], count: usize| -> Result<Vec<f64>, SessionError> {
        if r.len() < count * 8 {
            return Err(bad("truncated"));
        }
        let (head, tail) = r.split_at(count * 8);
        *r = tail;
        Ok(head.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect())
    };
    let mut priors = Vec::with_capacity(channels);
    for _ in 0..channels {
        let k = u32s(&mut r)?;
        let total_variance = f64s(&mut r, 1)?[0];
        let mean = f64s(&mut r, m)?;
        let sigma = f64s(&mut r, k)?;
        let u = f64s(&mut r, m * k)?;
        let v = f64s(&mut r, n * k)?;
        let v_sum = (0..k).map(|j| v[j * n..(j + 1) * n].iter().sum()).collect();
        priors.push(ChannelPrior { n, m, mean, u, sigma, v, v_sum, total_variance });
    }
    Ok(priors)
}

/// Loads and checks the priors of a trained session.
pub fn load_priors(session: &Path, meta: &FactorMeta) -> Result<Vec<ChannelPrior>, SessionError> {
    let path = session.join(DIR).join(PRIOR);
    let bytes = std::fs::read(&path).map_err(|e| SessionError::io(&path, e))?;
    if crc32fast::hash(&bytes) != meta.prior_crc {
        return Err(SessionError::BadManifest { path, why: BadFile::Checksum });
    }
    decode_priors(&bytes, &path)
}

/// A file written through a CRC as it goes.
struct CrcWriter<W: Write> {
    inner: W,
    hasher: crc32fast::Hasher,
}

impl<W: Write> Write for CrcWriter<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.hasher.update(&buf[..n]);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// Writes the factors of a training: [`FactorWriter::write_band`] for each band in order, then
/// [`FactorWriter::commit`].
pub struct FactorWriter {
    session: PathBuf,
    b: (PathBuf, CrcWriter<BufWriter<File>>),
    mean: (PathBuf, CrcWriter<BufWriter<File>>),
}

impl FactorWriter {
    /// Starts a fresh `factors.new/` in the session (what an interrupted training left is
    /// removed).
    pub fn create(session: &Path) -> Result<Self, SessionError> {
        let dir = session.join(NEW_DIR);
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| SessionError::io(&dir, e))?;
        }
        std::fs::create_dir_all(&dir).map_err(|e| SessionError::io(&dir, e))?;
        let open = |name: &str| -> Result<(PathBuf, CrcWriter<BufWriter<File>>), SessionError> {
            let p = dir.join(name);
            let f = File::create(&p).map_err(|e| SessionError::io(&p, e))?;
            Ok((p, CrcWriter { inner: BufWriter::with_capacity(1 << 20, f), hasher: crc32fast::Hasher::new() }))
        };
        Ok(FactorWriter { session: session.to_owned(), b: open(B_FILE)?, mean: open(MEAN_FILE)? })
    }

    /// The directory being written (`factors.new/`), for files written beside the factors.
    pub fn dir(&self) -> PathBuf {
        self.session.join(NEW_DIR)
    }

    /// Appends one band: its `B` values (in [`B_LAYOUT`]) and its mean image values.
    pub fn write_band(&mut self, b: &[i16], mean: &[f32]) -> Result<(), SessionError> {
        let bytes: Vec<u8> = b.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.b.1.write_all(&bytes).map_err(|e| SessionError::io(&self.b.0, e))?;
        let bytes: Vec<u8> = mean.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.mean.1.write_all(&bytes).map_err(|e| SessionError::io(&self.mean.0, e))
    }

    /// Makes the bands durable, writes the priors and `meta` (with the checksums and the layout
    /// filled in) and swaps the new factors in. Returns the meta as written.
    pub fn commit(self, priors: &[ChannelPrior], meta: FactorMeta) -> Result<FactorMeta, SessionError> {
        let finish = |(p, w): (PathBuf, CrcWriter<BufWriter<File>>)| -> Result<u32, SessionError> {
            let crc = w.hasher.finalize();
            let f = w.inner.into_inner().map_err(|e| SessionError::io(&p, e.into_error()))?;
            f.sync_all().map_err(|e| SessionError::io(&p, e))?;
            Ok(crc)
        };
        let (b_crc, mean_crc) = (finish(self.b)?, finish(self.mean)?);
        let dir = self.session.join(NEW_DIR);
        let prior_bytes = encode_priors(priors);
        let prior_path = dir.join(PRIOR);
        atomic::write_bytes(&prior_path, &prior_bytes).map_err(|e| SessionError::io(&prior_path, e))?;
        let meta = FactorMeta {
            prior_crc: crc32fast::hash(&prior_bytes),
            b_crc,
            mean_crc,
            b_layout: if meta.mosaic.is_some() { MOSAIC_B_LAYOUT } else { B_LAYOUT }.to_owned(),
            ..meta
        };
        save_meta(&dir, &meta)?;
        swap_in(&self.session)?;
        Ok(meta)
    }
}

/// A trained band that does not check out.
#[derive(Debug, Clone, PartialEq)]
pub struct Damaged {
    pub path: PathBuf,
    pub why: &'static str,
}

/// Streams a session's factors back, band by band in the order they were written.
pub struct FactorReader {
    b: (PathBuf, BufReader<File>, crc32fast::Hasher),
    mean: (PathBuf, BufReader<File>, crc32fast::Hasher),
    width: usize,
    k: usize,
    crcs: (u32, u32),
    bytes: Vec<u8>,
    /// Factors in [`LEGACY_B_LAYOUT`], rearranged as read.
    legacy: bool,
    /// Factors in [`MOSAIC_B_LAYOUT`]: `width` samples a row, one value each.
    mosaic: bool,
}

impl FactorReader {
    pub fn open(session: &Path, meta: &FactorMeta) -> Result<Self, SessionError> {
        let dir = session.join(DIR);
        let open = |name: &str| -> Result<(PathBuf, BufReader<File>, crc32fast::Hasher), SessionError> {
            let p = dir.join(name);
            let f = File::open(&p).map_err(|e| SessionError::io(&p, e))?;
            Ok((p, BufReader::with_capacity(1 << 20, f), crc32fast::Hasher::new()))
        };
        Ok(FactorReader {
            b: open(B_FILE)?,
            mean: open(MEAN_FILE)?,
            width: meta.mosaic.as_ref().map_or(meta.region.w, |m| m.plane.w) as usize,
            k: meta.k,
            crcs: (meta.b_crc, meta.mean_crc),
            bytes: Vec::new(),
            legacy: meta.b_layout == LEGACY_B_LAYOUT,
            mosaic: meta.mosaic.is_some(),
        })
    }

    /// The next band of `rows` rows into `b` and `mean` (resized to fit).
    pub fn read_band(&mut self, rows: usize, b: &mut Vec<i16>, mean: &mut Vec<f32>) -> Result<(), Damaged> {
        let short = |p: &Path| Damaged { path: p.to_owned(), why: "shorter than its header says" };
        let (width, k) = (self.width, self.k);
        let blocks = rows * blocks_per_row(width);
        let stored = if self.legacy {
            blocks * LANES * CHANNELS * k
        } else if self.mosaic {
            plane::b_len(rows, width, k)
        } else {
            b_len(rows, width, k)
        };
        if self.legacy {
            self.bytes.resize(stored * 2, 0);
            self.b.1.read_exact(&mut self.bytes).map_err(|_| short(&self.b.0))?;
            self.b.2.update(&self.bytes);
            let value = |i: usize| i16::from_le_bytes([self.bytes[2 * i], self.bytes[2 * i + 1]]);
            b.clear();
            b.resize(b_len(rows, width, k), 0);
            for block in 0..blocks {
                let (row, col) = (block / blocks_per_row(width), block % blocks_per_row(width) * LANES);
                for c in 0..CHANNELS {
                    for j in 0..k {
                        for lane in 0..LANES {
                            b[b_index(row, col + lane, width, c, j, k)] =
                                value(((block * CHANNELS + c) * k + j) * LANES + lane);
                        }
                    }
                }
            }
        } else {
            // Read straight into the values (little-endian on disk, as on every board), checked
            // as they are: no copy of the band's bytes.
            b.resize(stored, 0);
            let bytes = bytemuck::cast_slice_mut::<i16, u8>(b);
            self.b.1.read_exact(bytes).map_err(|_| short(&self.b.0))?;
            self.b.2.update(bytes);
            if cfg!(target_endian = "big") {
                b.iter_mut().for_each(|v| *v = i16::from_le(*v));
            }
        }
        let spp = if self.mosaic { 1 } else { CHANNELS };
        mean.resize(rows * self.width * spp, 0.0);
        let bytes = bytemuck::cast_slice_mut::<f32, u8>(mean);
        self.mean.1.read_exact(bytes).map_err(|_| short(&self.mean.0))?;
        self.mean.2.update(bytes);
        if cfg!(target_endian = "big") {
            mean.iter_mut().for_each(|v| *v = f32::from_bits(u32::from_le(v.to_bits())));
        }
        Ok(())
    }

    /// After the last band: whether what was read is what training wrote.
    pub fn finish(self) -> Result<(), Damaged> {
        if self.b.2.finalize() != self.crcs.0 {
            return Err(Damaged { path: self.b.0, why: "checksum mismatch" });
        }
        if self.mean.2.finalize() != self.crcs.1 {
            return Err(Damaged { path: self.mean.0, why: "checksum mismatch" });
        }
        Ok(())
    }
}

/// Swaps `factors.new/` in for `factors/`.
fn swap_in(session: &Path) -> Result<(), SessionError> {
    let (new, cur, old) = (session.join(NEW_DIR), session.join(DIR), session.join("factors.old"));
    let io = |p: &Path, e| SessionError::io(p, e);
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
    }
    if cur.exists() {
        std::fs::rename(&cur, &old).map_err(|e| io(&cur, e))?;
    }
    std::fs::rename(&new, &cur).map_err(|e| io(&new, e))?;
    atomic::sync_dir(session).map_err(|e| io(session, e))?;
    if old.exists() {
        std::fs::remove_dir_all(&old).map_err(|e| io(&old, e))?;
    }
    Ok(())
}

mod meta;

#[cfg(test)]
mod tests;
