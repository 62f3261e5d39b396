//! The target Grams of a session, each one [`frames`] pass: `R_c = TᵀT` per channel (n × n over
//! the relit region, `T` the captures' values as columns), on every pixel or on a lattice, and
//! beside it `b_{c,l} = Tᵀ I_l` for the ground-truth images `I_l` of a synthetic session.

use crate::base::LinearImage;
use crate::pipeline::frames::{self, Bands, Pass};
use crate::session::{Session, SessionError};
use crate::solver::factors::CHANNELS;
use crate::solver::gram::GramAccumulator;

/// Per channel the uncentred Gram (n × n, row-major), and per channel and truth image `b`.
pub type GramAndRhs = (Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>);

/// Accumulates `R` and, for each image of `truths` (the relit region's size), `b`.
struct GramPass<'a> {
    gram: GramAccumulator,
    truths: &'a [LinearImage],
    rhs: Vec<Vec<Vec<f64>>>,
    /// The region's width, for the truth's pixel at a band's.
    width: usize,
    /// The band's first pixel in the region (row-major), for the truth's values.
    start: usize,
    pixels: usize,
}

impl Pass for GramPass<'_> {
    type Error = SessionError;
    fn begin(&mut self, first: u32, pixels: usize) -> Result<(), SessionError> {
        self.gram.begin_band(pixels);
        self.start = first as usize * self.width;
        self.pixels = pixels;
        Ok(())
    }
    fn capture(&mut self, i: usize, rgb: &[f32], _: &[u8]) -> Result<(), SessionError> {
        for (px, v) in rgb.chunks_exact(CHANNELS).enumerate() {
            self.gram.set(px, i, v);
        }
        Ok(())
    }
    fn end(&mut self) -> Result<(), SessionError> {
        self.gram.end_band();
        let n = self.rhs.first().and_then(|c| c.first()).map_or(0, Vec::len);
        for c in 0..CHANNELS {
            for (l, t) in self.truths.iter().enumerate() {
                for i in 0..n {
                    self.rhs[c][l][i] += (0..self.pixels)
                        .map(|px| self.gram.sample(c, px, i) * f64::from(t.data[(self.start + px) * CHANNELS + c]))
                        .sum::<f64>();
                }
            }
        }
        Ok(())
    }
}

/// `R` on every pixel of the relit region and `b` for each of `truths`, in bands of at most
/// 8 MB of samples.
pub fn gram_and_rhs(session: &Session, n: usize, truths: &[LinearImage]) -> Result<GramAndRhs, SessionError> {
    let region = session.manifest.region();
    let rows = (((8usize << 20) / (region.w as usize * n * 8).max(1)) as u32).clamp(1, region.h.max(1));
    let mut pass = GramPass {
        gram: GramAccumulator::new(n),
        truths,
        rhs: vec![vec![vec![0.0f64; n]; truths.len()]; CHANNELS],
        width: region.w as usize,
        start: 0,
        pixels: 0,
    };
    frames::run(session, n, Bands::Contiguous { rows }, &mut pass)?;
    Ok((pass.gram.into_rows(), pass.rhs))
}

/// The uncentred target Gram `TᵀT` per channel (n × n, row-major) over every `stride`-th row
/// and column of the relit region.
pub fn target_gram(session: &Session, n: usize, stride: u32) -> Result<Vec<Vec<f64>>, SessionError> {
    let region = session.manifest.region();
    let (_, cols) = frames::lattice(region, stride);
    // Up to sixteen picked rows a band, the band's samples (pixels × n × 3 f64) at most 12.6 MB.
    let rows = ((1usize << 19) / (cols.len() * n).max(1)).clamp(1, 16);
    let mut pass = GramPass {
        gram: GramAccumulator::new(n),
        truths: &[],
        rhs: Vec::new(),
        width: region.w as usize,
        start: 0,
        pixels: 0,
    };
    frames::run(session, n, Bands::Lattice { stride, rows }, &mut pass)?;
    Ok(pass.gram.into_rows())
}

/// The strided target Gram of at most about `max_pixels` pixels (see [`target_gram`]).
pub fn strided_gram(session: &Session, n: usize, max_pixels: usize) -> Result<Vec<Vec<f64>>, SessionError> {
    target_gram(session, n, frames::stride_for(session.manifest.region(), max_pixels))
}
