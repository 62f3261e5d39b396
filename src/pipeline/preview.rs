//! A trained session's factors box-averaged to a preview size and held in memory, so that a
//! relight is one pass over RAM (the web page's drag-the-light view) instead of a stream from
//! the card.
//!
//! Relighting is linear in the factors: `R[p, c] = w_c Ī[p, c] + Σ_j B[p, c, j] e_cj`. The mean
//! of `R` over an `f × f` block of pixels `P` is therefore the same formula over the block means
//! `B̄[P, c, j] = (1/|P|) Σ_{p∈P} B[p, c, j]` and `Ī[P, c]`: averaging the factors once gives
//! exactly the box-downsampled relight, for every λ. `B̄` is stored as i16 in the factors'
//! block layout (rounding adds at most the half unit that storing `B` already costs, so the
//! relighter's error bound doubles at most), and relit by [`Relighter::relight_band_par`].

use crate::base::LinearImage;
use crate::pipeline::relight::{RelightError, Trained};
use crate::session::factors::FactorReader;
use crate::session::factors::MosaicFactors;
use crate::session::Session;
use crate::solver::factors::{b_index, b_len, plane, round_i16, FactorBasis, Relighter, CHANNELS};
use crate::solver::MapSolution;

/// Factors averaged over `factor × factor` pixel blocks.
pub struct Preview {
    pub width: u32,
    pub height: u32,
    /// Side of the pixel blocks averaged (1: full resolution).
    pub factor: u32,
    basis: FactorBasis,
    k: usize,
    b: Vec<i16>,
    mean: Vec<f32>,
}

/// The block side that brings `width × height` within `max_side` on both sides.
pub fn factor_for(width: u32, height: u32, max_side: u32) -> u32 {
    let longest = width.max(height).max(1);
    longest.div_ceil(max_side.max(1)).max(1)
}

impl Preview {
    /// Reads the session's factors once (checksums checked) and averages them over blocks of
    /// `factor` pixels a side; a partial last block averages the pixels it has.
    pub fn load(session: &Session, trained: &Trained, factor: u32) -> Result<Self, RelightError> {
        let meta = &trained.meta;
        if let Some(m) = &meta.mosaic {
            return Self::load_mosaic(session, trained, m, factor.max(2));
        }
        let f = factor.max(1) as usize;
        let (w, h) = (meta.region.w as usize, meta.region.h as usize);
        let (pw, ph) = (w.div_ceil(f), h.div_ceil(f));
        let k = meta.k;
        let damaged = |d: crate::session::factors::Damaged| RelightError::Factors { path: d.path, why: d.why };
        let mut reader = FactorReader::open(&session.dir, meta)?;
        let mut out_b = vec![0i16; b_len(ph, pw, k)];
        let mut out_mean = vec![0f32; ph * pw * CHANNELS];
        let (mut b, mut mean) = (Vec::new(), Vec::new());
        // Sums over one preview row's blocks: (preview pixel, c, j) and (preview pixel, c).
        let mut sum_b = vec![0f32; pw * CHANNELS * k];
        let mut sum_m = vec![0f32; pw * CHANNELS];
        for py in 0..ph {
            let rows = f.min(h - py * f);
            reader.read_band(rows, &mut b, &mut mean).map_err(damaged)?;
            sum_b.iter_mut().for_each(|x| *x = 0.0);
            sum_m.iter_mut().for_each(|x| *x = 0.0);
            for r in 0..rows {
                for x in 0..w {
                    let px = x / f;
                    for c in 0..CHANNELS {
                        sum_m[px * CHANNELS + c] += mean[(r * w + x) * CHANNELS + c];
                        for j in 0..k {
                            sum_b[(px * CHANNELS + c) * k + j] += f32::from(b[b_index(r, x, w, c, j, k)]);
                        }
                    }
                }
            }
            for px in 0..pw {
                let count = (rows * f.min(w - px * f)) as f32;
                for c in 0..CHANNELS {
                    out_mean[(py * pw + px) * CHANNELS + c] = sum_m[px * CHANNELS + c] / count;
                    for j in 0..k {
                        let v = (sum_b[(px * CHANNELS + c) * k + j] / count).round();
                        out_b[b_index(py, px, pw, c, j, k)] = v.clamp(-32768.0, 32767.0) as i16;
                    }
                }
            }
        }
        reader.finish().map_err(damaged)?;
        Ok(Preview {
            width: pw as u32,
            height: ph as u32,
            factor: f as u32,
            basis: FactorBasis::new(&trained.priors),
            k,
            b: out_b,
            mean: out_mean,
        })
    }

    /// [`Preview::load`] of factors kept in the mosaic: each preview pixel's channel c the mean
    /// of the colour-c samples of its block (whole CFA tiles where the block is 2 or more a
    /// side, so `factor` is at least 2). A colour a block lacks (a last block one sample wide or
    /// tall) is taken from the block to its left, else the one above. Relit by the RGB
    /// relighter at the mosaic's scales: a sample's `B` is its colour's channel.
    fn load_mosaic(session: &Session, trained: &Trained, m: &MosaicFactors, f: u32) -> Result<Self, RelightError> {
        let meta = &trained.meta;
        let (f, k) = (f as usize, meta.k);
        let (region, plane) = (meta.region, m.plane);
        let (w, h, pwid) = (region.w as usize, region.h as usize, plane.w as usize);
        let (ox, oy) = ((region.x - plane.x) as usize, (region.y - plane.y) as usize);
        let (pw, ph) = (w.div_ceil(f), h.div_ceil(f));
        let damaged = |d: crate::session::factors::Damaged| RelightError::Factors { path: d.path, why: d.why };
        let mut reader = FactorReader::open(&session.dir, meta)?;
        let mut out_b = vec![0i16; b_len(ph, pw, k)];
        let mut out_mean = vec![0f32; ph * pw * CHANNELS];
        let (mut b, mut mean) = (Vec::new(), Vec::new());
        // The plane's rows above the region are read and dropped.
        reader.read_band(oy, &mut b, &mut mean).map_err(damaged)?;
        let cell = m.cell();
        let mut sum_b = vec![0f32; pw * CHANNELS * k];
        let mut sum_m = vec![0f32; pw * CHANNELS];
        let mut count = vec![0u32; pw * CHANNELS];
        for py in 0..ph {
            let rows = f.min(h - py * f);
            reader.read_band(rows, &mut b, &mut mean).map_err(damaged)?;
            sum_b.iter_mut().for_each(|x| *x = 0.0);
            sum_m.iter_mut().for_each(|x| *x = 0.0);
            count.iter_mut().for_each(|x| *x = 0);
            for r in 0..rows {
                let prow = oy + py * f + r;
                for x in 0..w {
                    let (px, col) = (x / f, ox + x);
                    let c = cell[prow & 1][col & 1];
                    let at = px * CHANNELS + c;
                    sum_m[at] += mean[r * pwid + col];
                    count[at] += 1;
                    for j in 0..k {
                        sum_b[at * k + j] += f32::from(b[plane::b_index(r, col, pwid, j, k)]);
                    }
                }
            }
            for px in 0..pw {
                for c in 0..CHANNELS {
                    let at = px * CHANNELS + c;
                    let from = match count[at] {
                        0 if px > 0 => Some((py, px - 1)),
                        0 if py > 0 => Some((py - 1, px)),
                        _ => None,
                    };
                    if let Some((qy, qx)) = from {
                        out_mean[(py * pw + px) * CHANNELS + c] = out_mean[(qy * pw + qx) * CHANNELS + c];
                        for j in 0..k {
                            out_b[b_index(py, px, pw, c, j, k)] = out_b[b_index(qy, qx, pw, c, j, k)];
                        }
                        continue;
                    }
                    let n = count[at].max(1) as f32;
                    out_mean[(py * pw + px) * CHANNELS + c] = sum_m[at] / n;
                    for j in 0..k {
                        out_b[b_index(py, px, pw, c, j, k)] = round_i16(sum_b[at * k + j] / n);
                    }
                }
            }
        }
        // The rows below the region, so that the checksums cover the whole file.
        reader.read_band(plane.h as usize - oy - h, &mut b, &mut mean).map_err(damaged)?;
        reader.finish().map_err(damaged)?;
        Ok(Preview {
            width: pw as u32,
            height: ph as u32,
            factor: f as u32,
            basis: meta.basis(&trained.priors),
            k,
            b: out_b,
            mean: out_mean,
        })
    }

    /// Bytes held (the averaged `B̄` and `Ī`).
    pub fn bytes(&self) -> usize {
        self.b.len() * 2 + self.mean.len() * 4
    }

    /// The relit preview for MAP solutions of the session's probes, one per channel.
    pub fn relight(&self, solutions: &[MapSolution]) -> LinearImage {
        debug_assert_eq!(self.basis.k, self.k);
        let relighter = Relighter::new(&self.basis, solutions);
        let mut img = LinearImage::new(self.width, self.height);
        relighter.relight_band_par(&self.b, &self.mean, &mut img.data, self.width as usize);
        img
    }

    /// The relighter's bound on what i16 storage adds to a preview value, per channel: the
    /// stored `B`'s half unit plus the averaged `B̄`'s.
    pub fn error_bound(&self, solutions: &[MapSolution]) -> [f64; CHANNELS] {
        Relighter::new(&self.basis, solutions).error_bound().map(|e| 2.0 * e)
    }
}
