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
//! (channel, clipping pattern) and computed on two threads; the predictions themselves are kept
//! for the loaded session's next relight at the same η ([`super::predictors`]).
//!
//! What the output means there: the estimate of the pixel's radiance under the new light, which
//! may lie above white (a 16-bit PNG clips it at white as the camera would; EXR keeps it). A pixel
//! that clipped in every capture has nothing to be relit from and keeps the factors' value.

use super::predictors::{EstimateCache, Estimates, Local, Pattern, ESTIMATE_BYTES};
use super::Trained;
use crate::session::clip_map::{ClipDamaged, ClipEntry, ClipMeta, ClipReader};
use crate::session::{Session, SessionError};
use crate::solver::clipped::Restriction;
use crate::solver::factors::CHANNELS;
use crate::solver::{ChannelPrior, MapSolution};
use std::sync::Arc;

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

/// Entries gathered before their missing predictors are computed together (on two threads).
const CHUNK: usize = 1024;

/// What the clip-aware pass did in one relight.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ClipStats {
    /// Pixels relit from a restricted solve.
    pub pixels: u64,
    /// Distinct restricted solves computed.
    pub solves: u64,
    /// Whether the predictions were an earlier relight's of the loaded session (no solve needed).
    pub reused: bool,
    /// Pixels that clipped in every capture (left as the factors relit them).
    pub none_left: u64,
    /// The η (relative to σ₁², of the first channel) the clipped values were predicted at.
    pub eta_relative: f64,
}

/// The clip-aware pass of one relight, fed band by band in row order.
pub struct ClipRelight {
    reader: ClipReader,
    patcher: Patcher,
}

/// Everything of the pass but the clip map's reader.
struct Patcher {
    n: usize,
    lambdas: Vec<Vec<f32>>,
    source: Source,
    cache: Arc<EstimateCache>,
    /// Keep each excluded capture's prediction at least its clipped value (it was at least white).
    censored: bool,
    /// Entries read whose pixels are not yet rewritten.
    stash: Vec<ClipEntry>,
    /// Scratch of [`Patcher::apply`]: the pattern looked up and its predictions.
    key: Pattern,
    est: Vec<f32>,
    stats: ClipStats,
}

/// Where the predictions of the excluded values come from.
enum Source {
    /// An earlier relight's at the same η, read in order from `at`.
    Kept { all: Arc<Estimates>, at: usize },
    /// Made here from the predictors; collected for the next relight when the cache can take them.
    Made { local: Local, etas: Vec<f64>, made: Option<Vec<f32>> },
}

impl ClipRelight {
    /// The pass for `solutions` (one per channel, of `trained`'s priors), reading the session's
    /// clip map; clipped values are predicted at `eta` (relative to σ₁², [`crate::pipeline::clip_eta`])
    /// or, for `None`, at each solution's own η, and the predictions kept in `trained`'s cache.
    pub fn new(
        session: &Session,
        trained: &Trained,
        meta: ClipMeta,
        solutions: &[MapSolution],
        mode: ClipMode,
        eta: Option<f64>,
    ) -> Result<Self, SessionError> {
        let dir = session.dir.join(crate::session::factors::DIR);
        Self::open(&dir, meta, &trained.priors, Arc::clone(&trained.estimates), solutions, mode, eta)
    }

    /// As [`ClipRelight::new`], reading the clip map in `dir`, with `cache` for the predictions.
    pub fn open(
        dir: &std::path::Path,
        meta: ClipMeta,
        priors: &[ChannelPrior],
        cache: Arc<EstimateCache>,
        solutions: &[MapSolution],
        mode: ClipMode,
        eta: Option<f64>,
    ) -> Result<Self, SessionError> {
        let n = priors[0].n;
        let reader = ClipReader::open(dir, meta, n)?;
        let etas: Vec<f64> =
            solutions.iter().zip(priors).map(|(s, p)| eta.map_or(s.eta, |rel| rel * p.sigma[0] * p.sigma[0])).collect();
        let source = match cache.get(&etas) {
            Some(all) => Source::Kept { all, at: 0 },
            None => {
                let restrictions = priors.iter().zip(&etas).map(|(p, &eta)| Restriction::new(p, eta)).collect();
                // At most every clipped capture in every channel.
                let most = meta.clipped_samples.saturating_mul(4 * CHANNELS as u64);
                let made = (most <= ESTIMATE_BYTES as u64).then(Vec::new);
                Source::Made { local: Local::new(restrictions), etas, made }
            }
        };
        let patcher = Patcher {
            n,
            lambdas: solutions
                .iter()
                .zip(priors)
                .map(|(s, p)| s.lambda(p).iter().map(|&x| x as f32).collect())
                .collect(),
            source,
            cache,
            censored: mode == ClipMode::Censored,
            stash: Vec::with_capacity(CHUNK),
            key: (0, Vec::new()),
            est: Vec::new(),
            stats: ClipStats {
                eta_relative: eta.or(solutions.first().map(|s| s.eta_relative)).unwrap_or(0.0),
                ..ClipStats::default()
            },
        };
        Ok(ClipRelight { reader, patcher })
    }

    /// Rewrites the clipped pixels of the band that starts at region pixel `first` (`out`:
    /// interleaved RGB of whole rows, as the factors relit them).
    pub fn patch(&mut self, first: u32, out: &mut [f32]) -> Result<(), ClipDamaged> {
        self.patch_strided(first, out, CHANNELS)
    }

    /// As [`ClipRelight::patch`] for mosaic factors: `out` one value a sample (the sample's
    /// colour is the one channel its entry clipped in), `first` the band's first sample.
    pub fn patch_samples(&mut self, first: u32, out: &mut [f32]) -> Result<(), ClipDamaged> {
        self.patch_strided(first, out, 1)
    }

    fn patch_strided(&mut self, first: u32, out: &mut [f32], stride: usize) -> Result<(), ClipDamaged> {
        let end = first + (out.len() / stride) as u32;
        let patcher = &mut self.patcher;
        let mut band = Band { first, out, stride };
        self.reader.until(end, |e: &ClipEntry| {
            if matches!(patcher.source, Source::Kept { .. }) {
                // Nothing to compute: each pixel is rewritten as it is read.
                patcher.apply(e, &mut band);
                return;
            }
            patcher.stash.push(e.clone());
            if patcher.stash.len() >= CHUNK {
                patcher.flush(&mut band);
            }
        })?;
        patcher.flush(&mut band);
        Ok(())
    }

    /// After the last band: checks the clip map's checksum, keeps the predictions made for the
    /// next relight; returns what the pass did.
    pub fn finish(self) -> Result<ClipStats, ClipDamaged> {
        self.reader.finish()?;
        let Patcher { source, cache, mut stats, .. } = self.patcher;
        match source {
            Source::Kept { .. } => stats.reused = true,
            Source::Made { local, etas, made } => {
                stats.solves = local.computed;
                if let Some(values) = made {
                    cache.put(Estimates { etas, values });
                }
            }
        }
        Ok(stats)
    }
}

/// The band being patched: its first pixel (or sample), its values and how many a pixel.
struct Band<'a> {
    first: u32,
    out: &'a mut [f32],
    stride: usize,
}

impl Band<'_> {
    /// Where entry `e`'s channel c is: a pixel's c-th value, or a sample's one.
    fn at(&self, e: &ClipEntry, c: usize) -> usize {
        (e.pixel - self.first) as usize * self.stride + if self.stride == 1 { 0 } else { c }
    }
}

impl Patcher {
    /// Rewrites the stashed entries' pixels of `band`, their missing predictors computed
    /// together first.
    fn flush(&mut self, band: &mut Band<'_>) {
        if let Source::Made { local, .. } = &mut self.source {
            let needed = self
                .stash
                .iter()
                .flat_map(|e| (0..CHANNELS).map(move |c| (c, e.clipped_in(c).collect::<Vec<u16>>())))
                .filter(|p| !p.1.is_empty());
            local.prepare(needed);
        }
        let stash = std::mem::take(&mut self.stash);
        for e in &stash {
            self.apply(e, band);
        }
        self.stash = stash;
        self.stash.clear();
    }

    /// Rewrites entry `e`'s pixel in `band`, its predictors prepared (or its predictions kept).
    fn apply(&mut self, e: &ClipEntry, band: &mut Band<'_>) {
        let n = self.n;
        let (key, est) = (&mut self.key, &mut self.est);
        let mut relit = false;
        for c in 0..CHANNELS {
            key.0 = c;
            key.1.clear();
            key.1.extend(e.clipped_in(c));
            if key.1.is_empty() {
                continue;
            }
            let vals = &e.values[c * n..(c + 1) * n];
            est.clear();
            match &mut self.source {
                Source::Kept { all, at } => {
                    let q = key.1.len();
                    est.extend((*at..*at + q).map(|i| all.values.get(i).copied().unwrap_or(f32::NAN)));
                    *at += q;
                }
                Source::Made { local, made, .. } => {
                    match local.get(key) {
                        Some(pred) => est.extend((0..key.1.len()).map(|a| dot32(&pred[a * n..(a + 1) * n], vals))),
                        None => est.resize(key.1.len(), f32::NAN),
                    }
                    if let Some(m) = made {
                        m.extend_from_slice(est);
                    }
                }
            }
            if est[0].is_nan() {
                self.stats.none_left += 1;
                continue;
            }
            let lam = &self.lambdas[c];
            let mut v = dot32(lam, vals);
            for (&s, &e) in key.1.iter().zip(est.iter()) {
                let s = usize::from(s);
                let e = if self.censored { e.max(vals[s]) } else { e };
                v += lam[s] * (e - vals[s]);
            }
            let at = band.at(e, c);
            band.out[at] = v;
            relit = true;
        }
        self.stats.pixels += u64::from(relit);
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
