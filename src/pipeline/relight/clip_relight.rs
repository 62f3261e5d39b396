//! Relighting the pixels that clipped in some captures from the others.
//!
//! The low-rank factors relight every pixel as `Σ λ_i I_i`. Where capture i clipped in channel c,
//! `I_ic` is "at least white", not the light. For each pixel of the clip map
//! ([`crate::session::clip_map`]) and each channel with captures `S` clipped there:
//!
//! * [`ClipMode::Restricted`]: `Σ λ'_i I_i` with `λ'` the MAP solve without `S`
//!   ([`crate::solver::clipped`], same prior). Equivalently, each `I_s` (s ∈ S) is
//!   replaced by its prediction `Î_s = P_sᵀ I` from the captures outside S and the pixel relit
//!   with λ: `Σ_{j∉S} λ_j I_j + Σ_{s∈S} λ_s Î_s`.
//! * [`ClipMode::Censored`] (the default): the same with `max(Î_s, I_s)`, since a clipped value
//!   is a lower bound of the light: a prediction below white is known to be wrong.
//!
//! The predictions are made at their own η, the one training chose for them by censored
//! leave-group-out ([`crate::pipeline::clip_eta`], [`crate::solver::censored`]), not λ's: λ's η is judged
//! over the whole target, these only where captures clipped. At λ's own η (`--clip-eta same`)
//! `restricted` is exactly the MAP without S.
//!
//! The predictions depend on the captures and η only, not on the novel probe, so they apply to
//! any λ: for a probe solved on the ball's cells alone (`--light`, `--envmap`), `restricted` is
//! the prediction form, not exactly the masked solve without S. Predictors are cached per
//! (channel, clipping pattern): neighbouring pixels of a highlight usually share one.
//!
//! What the output means there: the estimate of the pixel's radiance under the new light, which
//! may lie above white (a 16-bit PNG clips it at white as the camera would; EXR keeps it). A pixel
//! that clipped in every capture has nothing to be relit from and keeps the factors' value.

use crate::session::clip_map::{ClipDamaged, ClipEntry, ClipMeta, ClipReader};
use crate::session::{Session, SessionError};
use crate::solver::clipped::Restriction;
use crate::solver::factors::CHANNELS;
use crate::solver::{ChannelPrior, MapSolution};
use std::collections::HashMap;

/// How pixels that clipped in some captures are relit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ClipMode {
    /// Each excluded capture's value is replaced by its prediction from the others, kept at
    /// least the clipped value (the sensor said "at least white"), and the pixel relit with λ.
    /// Without the bound this is exactly [`ClipMode::Restricted`].
    #[default]
    Censored,
    /// `λ'`, the MAP solve without the captures that clipped there.
    Restricted,
    /// Every pixel through the factors, clipped values taken as they are (`--no-clip-aware`).
    Off,
}

impl std::str::FromStr for ClipMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "censored" => Ok(ClipMode::Censored),
            "restricted" => Ok(ClipMode::Restricted),
            "off" => Ok(ClipMode::Off),
            other => Err(format!("clip mode must be `censored`, `restricted` or `off`, got `{other}`")),
        }
    }
}

impl std::fmt::Display for ClipMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ClipMode::Censored => "censored",
            ClipMode::Restricted => "restricted",
            ClipMode::Off => "off",
        })
    }
}

/// Bytes of predictors the cache may hold before it is emptied (a pattern of q captures takes
/// `4nq`: 4.4 kB for q = 4 at n = 272).
const CACHE_BYTES: usize = 16 << 20;

/// What the clip-aware pass did in one relight.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ClipStats {
    /// Pixels relit from a restricted solve.
    pub pixels: u64,
    /// Distinct restricted solves computed.
    pub solves: u64,
    /// Pixels that clipped in every capture (left as the factors relit them).
    pub none_left: u64,
    /// The η (relative to σ₁², of the first channel) the clipped values were predicted at.
    pub eta_relative: f64,
}

/// The clip-aware pass of one relight, fed band by band in row order.
pub struct ClipRelight {
    reader: ClipReader,
    n: usize,
    lambdas: Vec<Vec<f64>>,
    restrictions: Vec<Restriction>,
    /// Per (channel, pattern): the predictors of the excluded captures, n × |S| f32.
    cache: HashMap<(usize, Vec<u16>), Option<Vec<f32>>>,
    cache_bytes: usize,
    /// Keep each excluded capture's prediction at least its clipped value (it was at least white).
    censored: bool,
    pub stats: ClipStats,
}

impl ClipRelight {
    /// The pass for `solutions` (one per channel, of `priors`), reading the session's clip map;
    /// clipped values are predicted at `eta` (relative to σ₁², [`crate::pipeline::clip_eta`]) or, for
    /// `None`, at each solution's own η.
    pub fn new(
        session: &Session,
        meta: ClipMeta,
        priors: &[ChannelPrior],
        solutions: &[MapSolution],
        mode: ClipMode,
        eta: Option<f64>,
    ) -> Result<Self, SessionError> {
        Self::open(&session.dir.join(crate::session::factors::DIR), meta, priors, solutions, mode, eta)
    }

    /// As [`ClipRelight::new`], reading the clip map in `dir`.
    pub fn open(
        dir: &std::path::Path,
        meta: ClipMeta,
        priors: &[ChannelPrior],
        solutions: &[MapSolution],
        mode: ClipMode,
        eta: Option<f64>,
    ) -> Result<Self, SessionError> {
        let n = priors[0].n;
        let reader = ClipReader::open(dir, meta, n)?;
        Ok(ClipRelight {
            reader,
            n,
            lambdas: solutions.iter().zip(priors).map(|(s, p)| s.lambda(p)).collect(),
            restrictions: solutions
                .iter()
                .zip(priors)
                .map(|(s, p)| Restriction::new(p, eta.map_or(s.eta, |rel| rel * p.sigma[0] * p.sigma[0])))
                .collect(),
            cache: HashMap::new(),
            cache_bytes: 0,
            censored: mode == ClipMode::Censored,
            stats: ClipStats {
                eta_relative: eta.or(solutions.first().map(|s| s.eta_relative)).unwrap_or(0.0),
                ..ClipStats::default()
            },
        })
    }

    /// Rewrites the clipped pixels of the band that starts at region pixel `first` (`out`:
    /// interleaved RGB of whole rows, as the factors relit them).
    pub fn patch(&mut self, first: u32, out: &mut [f32]) -> Result<(), ClipDamaged> {
        let end = first + (out.len() / CHANNELS) as u32;
        let (n, restrictions, censored) = (self.n, &self.restrictions, self.censored);
        let lambdas32: Vec<Vec<f32>> = self.lambdas.iter().map(|l| l.iter().map(|&x| x as f32).collect()).collect();
        let (cache, cache_bytes, stats) = (&mut self.cache, &mut self.cache_bytes, &mut self.stats);
        let mut pattern: Vec<u16> = Vec::new();
        let mut scratch: Vec<f64> = Vec::new();
        self.reader.until(end, |e: &ClipEntry| {
            let at = (e.pixel - first) as usize * CHANNELS;
            let mut relit = false;
            for c in 0..CHANNELS {
                pattern.clear();
                pattern.extend(e.clipped_in(c));
                if pattern.is_empty() {
                    continue;
                }
                let key = (c, std::mem::take(&mut pattern));
                if !cache.contains_key(&key) {
                    let bytes = 4 * n * key.1.len() + 2 * key.1.len() + 64;
                    if *cache_bytes + bytes > CACHE_BYTES {
                        cache.clear();
                        *cache_bytes = 0;
                    }
                    *cache_bytes += bytes;
                    scratch.resize(n * key.1.len(), 0.0);
                    let p = restrictions[c].predictors(&key.1, &mut scratch).ok();
                    stats.solves += 1;
                    cache.insert(key.clone(), p.map(|_| scratch.iter().map(|&x| x as f32).collect()));
                }
                let Some(Some(pred)) = cache.get(&key) else {
                    pattern = key.1;
                    stats.none_left += 1;
                    continue;
                };
                let lam = &lambdas32[c];
                let vals = &e.values[c * n..(c + 1) * n];
                let mut v = dot32(lam, vals);
                for (a, &s) in key.1.iter().enumerate() {
                    let s = usize::from(s);
                    let mut est = dot32(&pred[a * n..(a + 1) * n], vals);
                    if censored {
                        est = est.max(vals[s]);
                    }
                    v += lam[s] * (est - vals[s]);
                }
                out[at + c] = v;
                relit = true;
                pattern = key.1;
            }
            stats.pixels += u64::from(relit);
        })
    }

    /// After the last band: checks the clip map's checksum; returns what the pass did.
    pub fn finish(self) -> Result<ClipStats, ClipDamaged> {
        self.reader.finish()?;
        Ok(self.stats)
    }
}

/// `Σ a_i b_i` in f32 with eight accumulators, so the loop vectorises.
fn dot32(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}
