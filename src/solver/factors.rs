//! Low-rank target factors: `I = (1 − Σc̃) Ī + B d` per channel (DESIGN.md, eq. 18 rewritten).
//!
//! `Ī = (1/n) Σ I_i` and `B = [I_1 … I_n] V_k` (pixels × k). They are built band by band: for one
//! band of rows and one channel, `X = [I_1 … I_n]` (band pixels × n, one column per capture, exactly
//! as the frames are read) times `[V_k | 1/n]` gives the band of `B` and of `Ī` in one product.
//!
//! Storage is pixel-major, `(pixel, channel, j)`, so relighting reads each pixel's k values together.
//! `B` is kept as i16 with one scale per (channel, component): frames are relative to white, so
//! `I_i ∈ [0, 1]` and `B[p, j] ∈ [−Σ V⁻_ij, Σ V⁺_ij]`; `s_j = max(Σ V⁺, Σ V⁻) / 32767` can never
//! overflow, and no pre-pass over the frames is needed. Each stored value is off by at most `s_j/2`,
//! so a relit pixel is off by at most `Σ_j |d_j| s_j / 2` ([`Relighter::error_bound`]) beyond f32
//! rounding; `Ī` is kept in f32.

use super::{ChannelPrior, MapSolution};
use faer::{linalg::matmul::matmul, Accum, MatMut, MatRef, Par};

/// Colour channels of targets and probes.
pub const CHANNELS: usize = 3;

/// `[V_k | 1/n]` per channel in f32, padded with zero columns to a common rank, plus the i16 scales.
#[derive(Debug, Clone, PartialEq)]
pub struct FactorBasis {
    pub n: usize,
    pub k: usize,
    /// Per channel, column-major n × (k + 1).
    v_ext: Vec<Vec<f32>>,
    /// Per channel, k quantisation steps.
    pub scales: Vec<Vec<f32>>,
}

impl FactorBasis {
    /// The basis of three channel priors; `k` is the largest of their ranks.
    pub fn new(priors: &[ChannelPrior]) -> Self {
        assert_eq!(priors.len(), CHANNELS);
        let n = priors[0].n;
        let k = priors.iter().map(ChannelPrior::rank).max().unwrap_or(0);
        let mut v_ext = Vec::with_capacity(CHANNELS);
        let mut scales = Vec::with_capacity(CHANNELS);
        for prior in priors {
            assert_eq!(prior.n, n);
            let mut v = vec![0.0f32; n * (k + 1)];
            let mut s = vec![0.0f32; k];
            for j in 0..prior.rank() {
                let col = prior.v_col(j);
                let (pos, neg) = col.iter().fold((0.0, 0.0), |(p, q), &x| (p + x.max(0.0), q + (-x).max(0.0)));
                s[j] = (f64::max(pos, neg) / 32767.0) as f32;
                for (dst, &x) in v[j * n..(j + 1) * n].iter_mut().zip(col) {
                    *dst = x as f32;
                }
            }
            v[k * n..].iter_mut().for_each(|x| *x = 1.0 / n as f32);
            v_ext.push(v);
            scales.push(s);
        }
        FactorBasis { n, k, v_ext, scales }
    }

    /// Scratch for one band of `pixels` pixels.
    pub fn band_workspace(&self, pixels: usize) -> BandWorkspace {
        BandWorkspace { pixels, x: vec![0.0; pixels * self.n * CHANNELS], prod: vec![0.0; pixels * (self.k + 1)] }
    }

    /// Turns one band into factors. `ws` must hold every capture's band, put there with
    /// [`BandWorkspace::set_capture`]. Writes `b` (pixels × 3 × k, pixel-major i16) and `mean`
    /// (pixels × 3, f32).
    pub fn build_band(&self, ws: &mut BandWorkspace, b: &mut [i16], mean: &mut [f32]) {
        let (p, n, k) = (ws.pixels, self.n, self.k);
        assert_eq!(b.len(), p * CHANNELS * k);
        assert_eq!(mean.len(), p * CHANNELS);
        for c in 0..CHANNELS {
            let x = MatRef::from_column_major_slice(&ws.x[c * p * n..(c + 1) * p * n], p, n);
            let v = MatRef::from_column_major_slice(&self.v_ext[c], n, k + 1);
            let dst = MatMut::from_column_major_slice_mut(&mut ws.prod, p, k + 1);
            matmul(dst, Accum::Replace, x, v, 1.0f32, Par::Seq);
            for j in 0..k {
                let inv = if self.scales[c][j] > 0.0 { 1.0 / self.scales[c][j] } else { 0.0 };
                for (px, &val) in ws.prod[j * p..(j + 1) * p].iter().enumerate() {
                    b[(px * CHANNELS + c) * k + j] = (val * inv).round().clamp(-32767.0, 32767.0) as i16;
                }
            }
            for (px, &val) in ws.prod[k * p..(k + 1) * p].iter().enumerate() {
                mean[px * CHANNELS + c] = val;
            }
        }
    }
}

/// The band of every capture, planar per channel: `x[c][capture][pixel]`.
pub struct BandWorkspace {
    pixels: usize,
    x: Vec<f32>,
    prod: Vec<f32>,
}

impl BandWorkspace {
    /// Pixels per capture this workspace holds.
    pub fn pixels(&self) -> usize {
        self.pixels
    }

    /// Stores capture i's band, given interleaved RGB (pixels × 3) relative to white.
    pub fn set_capture(&mut self, i: usize, rgb: &[f32]) {
        let p = self.pixels;
        assert_eq!(rgb.len(), p * CHANNELS);
        let n = self.x.len() / (p * CHANNELS);
        for c in 0..CHANNELS {
            let dst = &mut self.x[(c * n + i) * p..(c * n + i + 1) * p];
            for (d, px) in dst.iter_mut().zip(rgb.chunks_exact(CHANNELS)) {
                *d = px[c];
            }
        }
    }
}

/// Per-channel weights for one relight: `e_cj = s_cj d_cj` and the weight of `Ī`.
#[derive(Debug, Clone, PartialEq)]
pub struct Relighter {
    pub k: usize,
    e: Vec<f32>,
    mean_weight: [f32; CHANNELS],
    bound: [f64; CHANNELS],
}

impl Relighter {
    pub fn new(basis: &FactorBasis, solutions: &[MapSolution]) -> Self {
        assert_eq!(solutions.len(), CHANNELS);
        let k = basis.k;
        let mut e = vec![0.0f32; CHANNELS * k];
        let mut mean_weight = [0.0f32; CHANNELS];
        let mut bound = [0.0f64; CHANNELS];
        for (c, sol) in solutions.iter().enumerate() {
            for (j, &dj) in sol.d.iter().enumerate() {
                let s = f64::from(basis.scales[c][j]);
                e[c * k + j] = (s * dj) as f32;
                bound[c] += 0.5 * s * dj.abs();
            }
            mean_weight[c] = sol.mean_weight as f32;
        }
        Relighter { k, e, mean_weight, bound }
    }

    /// Largest error that i16 storage of `B` can add to a relit value, per channel.
    pub fn error_bound(&self) -> [f64; CHANNELS] {
        self.bound
    }

    /// Relights one band: `out[p, c] = w_c Ī[p, c] + Σ_j B[p, c, j] e_cj`.
    pub fn relight_band(&self, b: &[i16], mean: &[f32], out: &mut [f32]) {
        let k = self.k;
        assert_eq!(b.len(), out.len() * k);
        assert_eq!(mean.len(), out.len());
        assert_eq!(out.len() % CHANNELS, 0);
        let pixels = out.chunks_exact_mut(CHANNELS).zip(mean.chunks_exact(CHANNELS)).zip(b.chunks_exact(CHANNELS * k));
        for ((o, mu), row) in pixels {
            let dots = dot3_i16(row, &self.e, k);
            for c in 0..CHANNELS {
                o[c] = self.mean_weight[c] * mu[c] + dots[c];
            }
        }
    }
}

/// The three channel dots of one pixel, `Σ_j b[c k + j] e[c k + j]`, accumulated together: three
/// independent chains of eight lanes over fixed-size chunks, which LLVM vectorises (i16 → f32
/// conversion included) and the core overlaps. Measured 3.4× faster than one dot at a time.
#[inline]
fn dot3_i16(b: &[i16], e: &[f32], k: usize) -> [f32; CHANNELS] {
    let mut acc = [[0.0f32; 8]; CHANNELS];
    let mut tail = [0.0f32; CHANNELS];
    for c in 0..CHANNELS {
        let (bc, rb) = b[c * k..(c + 1) * k].as_chunks::<8>();
        let (ec, re) = e[c * k..(c + 1) * k].as_chunks::<8>();
        for (x, y) in bc.iter().zip(ec) {
            for l in 0..8 {
                acc[c][l] += f32::from(x[l]) * y[l];
            }
        }
        for (x, y) in rb.iter().zip(re) {
            tail[c] += f32::from(*x) * y;
        }
    }
    let mut out = [0.0f32; CHANNELS];
    for c in 0..CHANNELS {
        let a = &acc[c];
        out[c] = ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7])) + tail[c];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::map::{solve, MapOptions, MapWorkspace};
    use crate::solver::testutil::{random_probes, Lcg};
    use crate::solver::{Eta, PriorParams, PriorWorkspace};

    #[test]
    fn low_rank_relight_equals_the_sum_of_weighted_captures() {
        let (m, n, pixels) = (80, 24, 37);
        let mut rng = Lcg::new(31);
        let mut priors = Vec::new();
        let mut probes = Vec::new();
        for c in 0..CHANNELS {
            let s = random_probes(m, n, 6 + c, &mut rng);
            let params = PriorParams { max_rank: 10 + c, ..PriorParams::default() };
            priors.push(ChannelPrior::train(&s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap());
            probes.push((0..m).map(|_| rng.uniform()).collect::<Vec<_>>());
        }
        // Frames in [0, 1], interleaved RGB.
        let frames: Vec<Vec<f32>> =
            (0..n).map(|_| (0..pixels * CHANNELS).map(|_| rng.uniform() as f32).collect()).collect();
        let basis = FactorBasis::new(&priors);
        let mut ws = basis.band_workspace(pixels);
        for (i, f) in frames.iter().enumerate() {
            ws.set_capture(i, f);
        }
        let mut b = vec![0i16; pixels * CHANNELS * basis.k];
        let mut mean = vec![0.0f32; pixels * CHANNELS];
        basis.build_band(&mut ws, &mut b, &mut mean);

        let opts = MapOptions { eta: Eta::Relative(1e-3), second_pass: None };
        let sols: Vec<MapSolution> = (0..CHANNELS)
            .map(|c| solve(&priors[c], &probes[c], &opts, &mut MapWorkspace::new(&priors[c])).unwrap())
            .collect();
        let relighter = Relighter::new(&basis, &sols);
        let mut out = vec![0.0f32; pixels * CHANNELS];
        relighter.relight_band(&b, &mean, &mut out);

        let bound = relighter.error_bound();
        for c in 0..CHANNELS {
            let lambda = sols[c].lambda(&priors[c]);
            for p in 0..pixels {
                let direct: f64 = (0..n).map(|i| lambda[i] * f64::from(frames[i][p * CHANNELS + c])).sum();
                let got = f64::from(out[p * CHANNELS + c]);
                // Quantisation bound plus f32 rounding of n-term sums.
                let tol = bound[c] + 1e-5 * (1.0 + direct.abs());
                assert!((got - direct).abs() <= tol, "c{c} p{p}: {got} vs {direct} (tol {tol})");
            }
            assert!(bound[c] < 1e-3, "bound {}", bound[c]);
        }
    }

    #[test]
    fn i16_dots_match_scalar_for_ranks_with_and_without_a_tail() {
        for k in [5usize, 8, 67] {
            let b: Vec<i16> = (0..3 * k as i32).map(|i| (i * 977 % 65535 - 32767) as i16).collect();
            let e: Vec<f32> = (0..3 * k).map(|i| (i as f32 * 0.37).sin()).collect();
            let got = dot3_i16(&b, &e, k);
            for c in 0..CHANNELS {
                let want: f64 = (c * k..(c + 1) * k).map(|j| f64::from(b[j]) * f64::from(e[j])).sum();
                assert!((f64::from(got[c]) - want).abs() < 1e-3 * want.abs().max(1.0), "k {k} c {c}");
            }
        }
    }
}
