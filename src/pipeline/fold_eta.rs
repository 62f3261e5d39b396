//! λ's η for `relight --eta session`, chosen at train time by two-fold cross-validation along the
//! route `relight` takes ([`crate::solver::twofold`]), from pixels sampled evenly over the relit
//! region.

use crate::pipeline::frames::{self, Bands, Pass};
use crate::probe;
use crate::session::{Session, SessionError};
use crate::solver::factors::CHANNELS;
use crate::solver::twofold::{self, ChannelProbes, FoldPoint, PixelSamples, Route};
use crate::solver::SolverError;

/// Pixels the criterion samples at most. On the three synthetic scenes, 2450 and 5475 sampled
/// pixels chose the same η (a quarter decade apart at most on still-life, whose curve is flat
/// there: 34.882 and 34.884 dB).
pub const SAMPLE_PIXELS: usize = 4096;

/// The samples' bytes at most: the values (12 n bytes a pixel), the clip bits (n) and the two
/// folds' filled halves (2 × 3 × n/2 × 8 = 24 n), `BYTES_PER_PIXEL · n` in all; past about 165
/// captures fewer pixels are sampled (1400 at n = 480).
pub const SAMPLE_BYTES: usize = 24 << 20;

/// Bytes a sampled pixel takes per capture (see [`SAMPLE_BYTES`]).
const BYTES_PER_PIXEL: usize = 37;

/// The curve over `grid` and its choice, from the session's probes (what the prior was learnt
/// from), along `route` (the session's rank, the clip-aware pass's η, relight's sum rule).
/// `None` below [`twofold::MIN_CAPTURES`] captures.
pub fn choose(
    session: &Session,
    route: &Route,
    grid: &[f64],
) -> Result<Option<(FoldPoint, Vec<FoldPoint>)>, FoldEtaError> {
    let n = session.captures.len();
    if n < twofold::MIN_CAPTURES {
        return Ok(None);
    }
    let max_pixels = SAMPLE_PIXELS.min(SAMPLE_BYTES / (BYTES_PER_PIXEL * n)).max(64);
    let samples = sample_pixels(session, n, max_pixels)?;
    let mask = probe::mask_indices();
    let m = mask.len();
    // The probes' channel vectors at their size, read a capture at a time: collecting them
    // from every grid held at once took 2.5 times their 18 MB at 272 captures.
    let mut vectors: Vec<Vec<f64>> = (0..CHANNELS).map(|_| Vec::with_capacity(n * m)).collect();
    for i in 0..n {
        let g = session.probe(i)?;
        for (c, v) in vectors.iter_mut().enumerate() {
            v.extend(mask.iter().map(|&p| f64::from(g[p * 3 + c])));
        }
    }
    let channels = [
        ChannelProbes { m, probes: &vectors[0] },
        ChannelProbes { m, probes: &vectors[1] },
        ChannelProbes { m, probes: &vectors[2] },
    ];
    let curve = twofold::curve(&channels, &samples, route, grid)?;
    Ok(twofold::choose(&curve).map(|best| (best, curve)))
}

/// Why the two-fold choice failed.
#[derive(Debug, thiserror::Error)]
pub enum FoldEtaError {
    #[error(transparent)]
    Session(#[from] SessionError),
    /// A half's prior could not be learnt (its probes do not vary, say).
    #[error("choosing η by two-fold cross-validation: {0}")]
    Solver(#[from] SolverError),
}

/// The values of every capture at about `max_pixels` pixels of the relit region, on a square
/// lattice (every `s`-th row and column, [`frames::stride_for`]), with the sensor's clip bits.
pub fn sample_pixels(session: &Session, n: usize, max_pixels: usize) -> Result<PixelSamples, SessionError> {
    let region = session.manifest.region();
    let stride = frames::stride_for(region, max_pixels);
    let (rows, cols) = frames::lattice(region, stride);
    let mut pass = SamplePass { samples: PixelSamples::zeros(n, rows.len() * cols.len()), at: 0, pixels: 0 };
    frames::run(session, n, Bands::Lattice { stride, rows: 16 }, &mut pass)?;
    Ok(pass.samples)
}

/// Copies each band's lattice pixels into the samples (`values[(c·P + p)·n + i]`,
/// `clipped[p·n + i]`).
struct SamplePass {
    samples: PixelSamples,
    /// The band's first lattice pixel, and its count.
    at: usize,
    pixels: usize,
}

impl Pass for SamplePass {
    type Error = SessionError;
    fn begin(&mut self, _: u32, pixels: usize) -> Result<(), SessionError> {
        self.at += self.pixels;
        self.pixels = pixels;
        Ok(())
    }
    fn capture(&mut self, i: usize, rgb: &[f32], clipped: &[u8]) -> Result<(), SessionError> {
        let (n, total) = (self.samples.n, self.samples.pixels);
        for (b, (v, &bits)) in rgb.chunks_exact(CHANNELS).zip(clipped).enumerate() {
            let p = self.at + b;
            for (c, &x) in v.iter().enumerate() {
                self.samples.values[(c * total + p) * n + i] = x;
            }
            self.samples.clipped[p * n + i] = bits;
        }
        Ok(())
    }
}
