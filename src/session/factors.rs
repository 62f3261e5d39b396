//! Trained factors on disk, `factors/`:
//!
//! * `meta.json`: sizes, ranks, checksums, the η chosen for the session (if any);
//! * `prior.bin`: per channel `S̄`, `σ`, `U_k`, `V_k` as little-endian f64 (magic `PLPRIOR1`);
//! * `b.i16`: `B` pixel-major `(pixel, channel, j)`, little-endian i16, scales from `V_k`
//!   (see [`crate::solver::factors`]);
//! * `mean.f32`: `Ī` pixel-major `(pixel, channel)`, little-endian f32.
//!
//! Training writes a complete `factors.new/` and then swaps it in with renames, so a crash leaves
//! the old factors or the new ones, never a mix.

use super::{atomic, SessionError};
use crate::probe::ProbeBox;
use crate::solver::ChannelPrior;
use serde::{Deserialize, Serialize};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

pub const DIR: &str = "factors";
/// The layout of `b.i16` this build writes: blocks of 8 pixels of a row, `(channel, j, lane)`.
pub const B_LAYOUT: &str = "blocks8-c-j-lane";
const MAGIC: &[u8; 8] = b"PLPRIOR1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FactorMeta {
    /// Captures the factors were trained on.
    pub n: usize,
    /// Common rank of `B`.
    pub k: usize,
    pub ranks: Vec<usize>,
    /// Probe length per channel (masked pixels).
    pub m: usize,
    /// The relit region of the frame.
    pub region: ProbeBox,
    pub prior_crc: u32,
    pub b_crc: u32,
    pub mean_crc: u32,
    /// σ_1 per channel, for reports.
    pub sigma1: Vec<f64>,
    /// Share of probe variance the kept components hold, per channel.
    pub energy: Vec<f64>,
    /// How `b.i16` is laid out ([`B_LAYOUT`]); factors of another layout must be retrained.
    #[serde(default)]
    pub b_layout: String,
    /// η (relative to σ_1²) picked for the session by `eval`, used by `--eta session`.
    #[serde(default)]
    pub session_eta: Option<f64>,
}

pub fn meta_path(session: &Path) -> PathBuf {
    session.join(DIR).join("meta.json")
}

pub fn load_meta(session: &Path) -> Result<FactorMeta, SessionError> {
    let path = meta_path(session);
    if !path.exists() {
        return Err(SessionError::NotTrained { path: session.to_owned() });
    }
    let bytes = std::fs::read(&path).map_err(|e| SessionError::io(&path, e))?;
    let meta: FactorMeta = serde_json::from_slice(&bytes)
        .map_err(|e| SessionError::BadManifest { path: path.clone(), why: e.to_string() })?;
    if meta.b_layout != B_LAYOUT {
        return Err(SessionError::BadManifest {
            path,
            why: format!(
                "factors laid out as `{}`, this build reads `{B_LAYOUT}`: run `probelight train` again",
                meta.b_layout
            ),
        });
    }
    Ok(meta)
}

pub fn save_meta(dir: &Path, meta: &FactorMeta) -> Result<(), SessionError> {
    let path = dir.join("meta.json");
    let bytes = serde_json::to_vec_pretty(meta).expect("meta serialises");
    atomic::write_bytes(&path, &bytes).map_err(|e| SessionError::io(&path, e))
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
    let bad = |why: &str| SessionError::BadManifest { path: path.to_owned(), why: why.to_owned() };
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
    let path = session.join(DIR).join("prior.bin");
    let bytes = std::fs::read(&path).map_err(|e| SessionError::io(&path, e))?;
    if crc32fast::hash(&bytes) != meta.prior_crc {
        return Err(SessionError::BadManifest { path, why: "checksum mismatch: retrain the session".into() });
    }
    decode_priors(&bytes, &path)
}

/// A file written through a CRC as it goes.
pub struct CrcWriter<W: Write> {
    pub inner: W,
    pub hasher: crc32fast::Hasher,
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

/// Swaps `factors.new/` in for `factors/`.
pub fn commit(session: &Path) -> Result<(), SessionError> {
    let (new, cur, old) = (session.join("factors.new"), session.join(DIR), session.join("factors.old"));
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
