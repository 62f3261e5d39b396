//! Low-rank target factors: `I = (1 − Σc̃) Ī + B d` per channel (docs/method.md, eq. 18 rewritten).
//!
//! `Ī = (1/n) Σ I_i` and `B = [I_1 … I_n] V_k` (pixels × k). They are built band by band: for one
//! band of rows and one channel, `X = [I_1 … I_n]` (band pixels × n, one column per capture, exactly
//! as the frames are read) times `[V_k | 1/n]` gives the band of `B` and of `Ī` in one product.
//!
//! Storage is pixel-major in blocks of [`LANES`] neighbouring pixels of a row: block by block,
//! `(channel, j / 2, lane, j % 2)`, so relighting reads a block's k values together, its vector
//! lanes are pixels (no horizontal reduction, which made the plain `(pixel, channel, j)` dot
//! latency-bound), and each lane holds two components side by side: the pair `(B_j, B_{j+1})` of
//! a pixel is what an integer multiply-add of pairs (x86 `pmaddwd`, `super::avx2`) takes in one
//! step. The rank is stored padded to an even `k` ([`stored_rank`]) and a row's last block to 8
//! lanes, both with zeros.
//! `B` is kept as i16 with one scale per (channel, component): frames are relative to white, so
//! `I_i ∈ [0, 1]` and `B[p, j] ∈ [−Σ V⁻_ij, Σ V⁺_ij]`; `s_j = max(Σ V⁺, Σ V⁻) / 32767` can never
//! overflow, and no pre-pass over the frames is needed. Each stored value is off by at most `s_j/2`,
//! so a relit pixel is off by at most `Σ_j |d_j| s_j / 2` beyond f32 rounding, plus the integer
//! weights' rounding on x86 ([`Relighter`]; [`Relighter::error_bound`] is the sum); `Ī` is kept
//! in f32.

use super::{ChannelPrior, MapSolution};
use crate::base::bands;
use faer::{linalg::matmul::matmul, Accum, MatMut, MatRef, Par};

/// Colour channels of targets and probes.
pub const CHANNELS: usize = 3;
/// Pixels in a storage block of `B`.
pub const LANES: usize = 8;

/// `v` to the nearest i16 in ±32767, halves away from zero: exactly
/// `v.round().clamp(-32767.0, 32767.0) as i16` (NaN to 0), without the library call `round`
/// is on baseline x86-64 (no SSE4.1), where it took a tenth of the factor pass. `|v| − ⌊|v|⌋`
/// is exact in f32 below 2²³, so the half is told exactly.
#[inline]
pub fn round_i16(v: f32) -> i16 {
    let a = v.abs();
    let q = if a < 32767.0 {
        let t = a as i32;
        t + i32::from(a - t as f32 >= 0.5)
    } else if a >= 32767.0 {
        32767
    } else {
        0
    };
    (if v < 0.0 { -q } else { q }) as i16
}

/// Blocks in a row of `width` pixels.
pub fn blocks_per_row(width: usize) -> usize {
    width.div_ceil(LANES)
}

/// The rank as stored: `k` rounded up to even, so that components go in pairs.
pub fn stored_rank(k: usize) -> usize {
    k + (k & 1)
}

/// i16 values of one block of [`LANES`] pixels at rank `k`.
pub fn block_len(k: usize) -> usize {
    LANES * CHANNELS * stored_rank(k)
}

/// i16 values of `B` for `rows` rows of `width` pixels at rank `k`.
pub fn b_len(rows: usize, width: usize, k: usize) -> usize {
    rows * blocks_per_row(width) * block_len(k)
}

/// Position of `B[pixel (row, col), c, j]` in a band.
#[inline]
pub fn b_index(row: usize, col: usize, width: usize, c: usize, j: usize, k: usize) -> usize {
    let block = row * blocks_per_row(width) + col / LANES;
    block * block_len(k) + ((c * stored_rank(k) / 2 + j / 2) * LANES + col % LANES) * 2 + j % 2
}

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
    /// The basis of three channel priors for values in [0, 1]; `k` is the largest of their ranks.
    pub fn new(priors: &[ChannelPrior]) -> Self {
        Self::with_range(priors, [(0.0, 1.0); CHANNELS])
    }

    /// As [`FactorBasis::new`] for values of channel c in `range[c] = (lo, hi)`, `lo ≤ 0 ≤ hi`:
    /// the scales `s_j = max(hi ΣV⁺ + |lo| ΣV⁻, hi ΣV⁻ + |lo| ΣV⁺) / 32767`, which no such value
    /// overflows (for [0, 1], `max(ΣV⁺, ΣV⁻) / 32767`).
    pub fn with_range(priors: &[ChannelPrior], range: [(f64, f64); CHANNELS]) -> Self {
        assert_eq!(priors.len(), CHANNELS);
        let n = priors[0].n;
        let k = priors.iter().map(ChannelPrior::rank).max().unwrap_or(0);
        let mut v_ext = Vec::with_capacity(CHANNELS);
        let mut scales = Vec::with_capacity(CHANNELS);
        for (prior, &(lo, hi)) in priors.iter().zip(&range) {
            assert_eq!(prior.n, n);
            let lo = -lo.min(0.0);
            let mut v = vec![0.0f32; n * (k + 1)];
            let mut s = vec![0.0f32; k];
            for j in 0..prior.rank() {
                let col = prior.v_col(j);
                let (pos, neg) = col.iter().fold((0.0, 0.0), |(p, q), &x| (p + x.max(0.0), q + (-x).max(0.0)));
                s[j] = (f64::max(hi * pos + lo * neg, hi * neg + lo * pos) / 32767.0) as f32;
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
        BandWorkspace {
            pixels,
            n: self.n,
            x: vec![0.0; pixels * self.n * CHANNELS],
            prod: vec![0.0; pixels * (self.k + 1)],
        }
    }

    /// Turns one band of rows `width` pixels wide into factors. `ws` must hold every capture's
    /// band, put there with [`BandWorkspace::set_capture`]. Writes `b` (blocked i16, length
    /// [`b_len`]) and `mean` (pixels × 3, f32).
    pub fn build_band(&self, ws: &mut BandWorkspace, width: usize, b: &mut [i16], mean: &mut [f32]) {
        let (p, n, k) = (ws.pixels, self.n, self.k);
        assert!(width > 0 && p.is_multiple_of(width), "a band is whole rows");
        assert_eq!(b.len(), b_len(p / width, width, k));
        assert_eq!(mean.len(), p * CHANNELS);
        b.iter_mut().for_each(|v| *v = 0);
        for c in 0..CHANNELS {
            let x = MatRef::from_column_major_slice(&ws.x[c * p * n..(c + 1) * p * n], p, n);
            let v = MatRef::from_column_major_slice(&self.v_ext[c], n, k + 1);
            let dst = MatMut::from_column_major_slice_mut(&mut ws.prod, p, k + 1);
            matmul(dst, Accum::Replace, x, v, 1.0f32, Par::Seq);
            for j in 0..k {
                let inv = if self.scales[c][j] > 0.0 { 1.0 / self.scales[c][j] } else { 0.0 };
                // Row by row, so the index needs no division by the width.
                for (row, vals) in ws.prod[j * p..(j + 1) * p].chunks_exact(width).enumerate() {
                    let row_base = b_index(row, 0, width, c, j, k);
                    for (col, &val) in vals.iter().enumerate() {
                        let at = row_base + (col / LANES) * block_len(k) + (col % LANES) * 2;
                        b[at] = round_i16(val * inv);
                    }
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
    /// Captures.
    n: usize,
    x: Vec<f32>,
    prod: Vec<f32>,
}

impl BandWorkspace {
    /// Pixels per capture this workspace holds.
    pub fn pixels(&self) -> usize {
        self.pixels
    }

    /// Capture i's value at pixel `px`, channel c, as stored by [`BandWorkspace::set_capture`].
    pub fn value(&self, c: usize, i: usize, px: usize) -> f32 {
        self.x[(c * self.n + i) * self.pixels + px]
    }

    /// Stores capture i's band, given interleaved RGB (pixels × 3) relative to white.
    pub fn set_capture(&mut self, i: usize, rgb: &[f32]) {
        let p = self.pixels;
        assert_eq!(rgb.len(), p * CHANNELS);
        let n = self.n;
        for c in 0..CHANNELS {
            let dst = &mut self.x[(c * n + i) * p..(c * n + i + 1) * p];
            for (d, px) in dst.iter_mut().zip(rgb.chunks_exact(CHANNELS)) {
                *d = px[c];
            }
        }
    }
}

/// Per-channel weights for one relight: `e_cj = s_cj d_cj` and the weight of `Ī`.
///
/// The weights are also kept as integers for the x86 loop (`super::avx2`): `e_cj ≈ t_c q_cj`
/// with `q_cj` an i16 and `t_c = max_j |e_cj| / 32767`, so that `Σ_j B_j q_j` is summed two
/// components at a time in i32 (a pair sums to at most `2 · 32767²`, below `2³¹`) and converted
/// once per pair. That rounding moves a relit value by at most `32767 Σ_j |e_cj − t_c q_cj|`, which
/// [`Relighter::error_bound`] includes whichever loop runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Relighter {
    pub k: usize,
    /// Per channel, [`stored_rank`] weights (the padding's is zero).
    e: Vec<f32>,
    /// Per channel, the pairs `(q_j, q_{j+1})` packed as i16s into an i32 (`q_j` low).
    pub(super) q_pairs: Vec<i32>,
    pub(super) q_step: [f32; CHANNELS],
    pub(super) mean_weight: [f32; CHANNELS],
    bound: [f64; CHANNELS],
}

impl Relighter {
    pub fn new(basis: &FactorBasis, solutions: &[MapSolution]) -> Self {
        assert_eq!(solutions.len(), CHANNELS);
        let (k, kp) = (basis.k, stored_rank(basis.k));
        let mut e = vec![0.0f32; CHANNELS * kp];
        let mut mean_weight = [0.0f32; CHANNELS];
        let mut bound = [0.0f64; CHANNELS];
        for (c, sol) in solutions.iter().enumerate() {
            for (j, &dj) in sol.d.iter().enumerate() {
                let s = f64::from(basis.scales[c][j]);
                e[c * kp + j] = (s * dj) as f32;
                bound[c] += 0.5 * s * dj.abs();
            }
            mean_weight[c] = sol.mean_weight as f32;
        }
        Self::from_weights(k, e, mean_weight, bound)
    }

    /// From the weights themselves: `e` per channel at [`stored_rank`]`(k)` (the padding zero),
    /// and the bound of the factors' own rounding, to which the integer weights' is added.
    pub(super) fn from_weights(
        k: usize,
        e: Vec<f32>,
        mean_weight: [f32; CHANNELS],
        mut bound: [f64; CHANNELS],
    ) -> Self {
        let kp = stored_rank(k);
        assert_eq!(e.len(), CHANNELS * kp);
        let mut q_pairs = vec![0i32; CHANNELS * kp / 2];
        let mut q_step = [0.0f32; CHANNELS];
        for c in 0..CHANNELS {
            let ec = &e[c * kp..(c + 1) * kp];
            let t = ec.iter().fold(0.0f32, |m, x| m.max(x.abs())) / 32767.0;
            let q: Vec<i16> = ec.iter().map(|&x| if t > 0.0 { round_i16(x / t) } else { 0 }).collect();
            for (dst, pair) in q_pairs[c * kp / 2..(c + 1) * kp / 2].iter_mut().zip(q.chunks_exact(2)) {
                *dst = i32::from(pair[0] as u16) | (i32::from(pair[1]) << 16);
            }
            let t64 = f64::from(t);
            bound[c] +=
                32767.0 * ec.iter().zip(&q).map(|(&x, &qj)| (f64::from(x) - t64 * f64::from(qj)).abs()).sum::<f64>();
            q_step[c] = t;
        }
        Relighter { k, e, q_pairs, q_step, mean_weight, bound }
    }

    /// Largest error that i16 storage of `B` (and the integer weights of the x86 loop) can add to
    /// a relit value, per channel.
    pub fn error_bound(&self) -> [f64; CHANNELS] {
        self.bound
    }

    /// Relights one band of rows `width` pixels wide:
    /// `out[p, c] = w_c Ī[p, c] + Σ_j B[p, c, j] e_cj`.
    pub fn relight_band(&self, b: &[i16], mean: &[f32], out: &mut [f32], width: usize) {
        assert!(width > 0 && out.len().is_multiple_of(width * CHANNELS), "a band is whole rows");
        assert_eq!(b.len(), b_len(out.len() / (width * CHANNELS), width, self.k));
        assert_eq!(mean.len(), out.len());
        #[cfg(target_arch = "x86_64")]
        if super::avx2::relight_rows(self, b, mean, out, width) {
            return;
        }
        relight_rows(self, b, mean, out, width);
    }

    /// [`Self::relight_band`] on two threads ([`bands::on_two_threads`]): the band's first
    /// `⌈rows / 2⌉` rows here, the rest on a second thread (the rows are independent).
    pub fn relight_band_par(&self, b: &[i16], mean: &[f32], out: &mut [f32], width: usize) {
        let rows = out.len() / (width * CHANNELS).max(1);
        let first = bands::first_half(rows);
        let (o0, o1) = out.split_at_mut(first * width * CHANNELS);
        let (b0, b1) = b.split_at(b_len(first, width, self.k));
        let (m0, m1) = mean.split_at(first * width * CHANNELS);
        bands::on_two_threads(((b0, m0, o0), (b1, m1, o1)), |(b, m, o)| self.relight_band(b, m, o, width));
    }
}

/// Runs `dots` on every block of whole rows and writes `w_c Ī + dots` for the row's pixels (a
/// row's padded lanes are dropped). `dots(block)` gives `Σ_j B[lane, c, j] e_cj` per channel and
/// lane. `inline(always)`, so that each loop's entry point compiles it with its own features.
#[inline(always)]
pub(super) fn for_each_block(
    r: &Relighter,
    b: &[i16],
    mean: &[f32],
    out: &mut [f32],
    width: usize,
    mut dots: impl FnMut(&[i16], usize) -> [[f32; LANES]; CHANNELS],
) {
    let bpr = blocks_per_row(width);
    let len = block_len(r.k);
    for (row, (o_row, m_row)) in
        out.chunks_exact_mut(width * CHANNELS).zip(mean.chunks_exact(width * CHANNELS)).enumerate()
    {
        for blk in 0..bpr {
            let start = (row * bpr + blk) * len;
            let d = dots(&b[start..start + len], start);
            let first = blk * LANES;
            for lane in 0..LANES.min(width - first) {
                let p = (first + lane) * CHANNELS;
                for c in 0..CHANNELS {
                    o_row[p + c] = r.mean_weight[c] * m_row[p + c] + d[c][lane];
                }
            }
        }
    }
}

/// The portable relight loop, in f32 (NEON's baseline on aarch64 vectorises it).
#[inline(always)]
pub(super) fn relight_rows(r: &Relighter, b: &[i16], mean: &[f32], out: &mut [f32], width: usize) {
    for_each_block(r, b, mean, out, width, |block, _| block_dots(block, &r.e, stored_rank(r.k)));
}

/// `Σ_j B[lane, c, j] e_cj` for the 8 pixels of one block (stored rank `kp`), all lanes at once.
#[inline(always)]
fn block_dots(b: &[i16], e: &[f32], kp: usize) -> [[f32; LANES]; CHANNELS] {
    let mut acc = [[0.0f32; LANES]; CHANNELS];
    for c in 0..CHANNELS {
        let (rows, _) = b[c * kp * LANES..(c + 1) * kp * LANES].as_chunks::<{ 2 * LANES }>();
        let (pairs, _) = e[c * kp..(c + 1) * kp].as_chunks::<2>();
        for (row, ej) in rows.iter().zip(pairs) {
            for l in 0..LANES {
                acc[c][l] += f32::from(row[2 * l]) * ej[0] + f32::from(row[2 * l + 1]) * ej[1];
            }
        }
    }
    acc
}

pub mod plane;

#[cfg(test)]
mod tests;
