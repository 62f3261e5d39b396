//! Factors of a raw sensor's mosaic: one value a sample, `B` of P × k where the RGB factors
//! hold 3P × k.
//!
//! A sample of colour c is one channel of one pixel, so its factors are that channel's:
//! `B[s, j] = Σ_i M_i[s] V_c[i, j]` and `Ī[s] = (1/n) Σ_i M_i[s]`, with `M_i` capture i's
//! mosaic relative to white (the white balance applied per sample, nothing clamped). Relit with
//! channel c's weights, `R[s] = w_c Ī[s] + Σ_j B[s, j] e_cj = Σ_i λ_ci M_i[s]`, the relit mosaic;
//! the demosaic (a fixed linear filter of same-colour samples) then gives exactly the demosaic
//! of every capture relit, where no clamp bites.
//!
//! Storage: each row split by column parity into its two colour phases (even columns, then odd),
//! each phase in blocks of [`LANES`] samples, `(j / 2, lane, j % 2)` within a block as the RGB
//! layout has it for one channel: every block is one colour, and a block's lanes are neighbouring
//! samples of that colour. A phase's last block is padded with zeros.
//!
//! The i16 scales bound the values the mosaic can hold: with samples in `[lo, hi]` (`lo ≤ 0`:
//! codes below the black level; `hi`: the largest code times the largest gain), `B_j` lies in
//! `[−(hi ΣV⁻ + |lo| ΣV⁺), hi ΣV⁺ + |lo| ΣV⁻]` ([`FactorBasis::with_range`]).

use super::{round_i16, stored_rank, FactorBasis, Relighter, CHANNELS, LANES};
use crate::base::bands;
use faer::{linalg::matmul::matmul, Accum, MatMut, MatRef, Par};

/// The colour (0 R, 1 G, 2 B) of a sample by `[row & 1][col & 1]` from the plane's corner.
pub type Cell = [[usize; 2]; 2];

/// The cell of a plane whose corner is `rows` rows further down.
pub fn shifted(cell: Cell, rows: usize) -> Cell {
    if rows.is_multiple_of(2) {
        cell
    } else {
        [cell[1], cell[0]]
    }
}

/// Samples of a row of `width` in phase `phase` (0: even columns, 1: odd).
pub fn phase_len(width: usize, phase: usize) -> usize {
    (width + 1 - phase.min(1)) / 2
}

fn phase_blocks(width: usize, phase: usize) -> usize {
    phase_len(width, phase).div_ceil(LANES)
}

/// Blocks in a row of `width` samples.
pub fn blocks_per_row(width: usize) -> usize {
    phase_blocks(width, 0) + phase_blocks(width, 1)
}

/// i16 values of one block at rank `k`.
pub fn block_len(k: usize) -> usize {
    LANES * stored_rank(k)
}

/// i16 values of `B` for `rows` rows of `width` samples at rank `k`.
pub fn b_len(rows: usize, width: usize, k: usize) -> usize {
    rows * blocks_per_row(width) * block_len(k)
}

/// Position of `B[sample (row, col), j]` in a band.
#[inline]
pub fn b_index(row: usize, col: usize, width: usize, j: usize, k: usize) -> usize {
    let (phase, i) = (col & 1, col / 2);
    let block = row * blocks_per_row(width) + phase * phase_blocks(width, 0) + i / LANES;
    block * block_len(k) + ((j / 2) * LANES + i % LANES) * 2 + j % 2
}

/// One band of every capture's mosaic, gathered by colour: `x[c]` is column-major
/// (samples of colour c) × n.
pub struct PlaneWorkspace {
    width: usize,
    n: usize,
    cell: Cell,
    /// Per sample of the band (row-major), its index among its colour's samples.
    index: Vec<u32>,
    counts: [usize; CHANNELS],
    x: [Vec<f32>; CHANNELS],
    prod: Vec<f32>,
}

impl PlaneWorkspace {
    /// Scratch for `rows` rows of `width` samples whose first row has colours `cell`.
    pub fn new(basis: &FactorBasis, rows: usize, width: usize, cell: Cell) -> Self {
        let mut counts = [0usize; CHANNELS];
        let mut index = Vec::with_capacity(rows * width);
        for s in 0..rows * width {
            let c = cell[(s / width.max(1)) & 1][(s % width.max(1)) & 1];
            index.push(counts[c] as u32);
            counts[c] += 1;
        }
        let x = counts.map(|p| vec![0.0f32; p * basis.n]);
        let most = counts.iter().copied().max().unwrap_or(0);
        PlaneWorkspace { width, n: basis.n, cell, index, counts, x, prod: vec![0.0; most * (basis.k + 1)] }
    }

    /// Samples per capture this workspace holds.
    pub fn samples(&self) -> usize {
        self.index.len()
    }

    /// The colour of sample `s`.
    pub fn colour(&self, s: usize) -> usize {
        self.cell[(s / self.width) & 1][(s % self.width) & 1]
    }

    /// Capture i's value at sample `s`, as stored by [`PlaneWorkspace::set_capture`].
    pub fn value(&self, i: usize, s: usize) -> f32 {
        let c = self.colour(s);
        self.x[c][i * self.counts[c] + self.index[s] as usize]
    }

    /// Stores capture i's band: one value a sample, row-major. Each colour's samples come in
    /// scan order, so each goes to the next place of its colour's column.
    pub fn set_capture(&mut self, i: usize, values: &[f32]) {
        assert_eq!(values.len(), self.index.len());
        let mut at = [0usize; CHANNELS];
        for c in 0..CHANNELS {
            at[c] = i * self.counts[c];
        }
        for (r, row) in values.chunks_exact(self.width.max(1)).enumerate() {
            let colours = self.cell[r & 1];
            for chunk in row.chunks(2) {
                for (&v, &c) in chunk.iter().zip(&colours) {
                    self.x[c][at[c]] = v;
                    at[c] += 1;
                }
            }
        }
    }
}

impl FactorBasis {
    /// Turns one band of a mosaic into factors: `b` (length [`b_len`]) and `mean` (a value a
    /// sample), each colour's samples projected on its channel's `[V_k | 1/n]` in one product.
    pub fn build_plane_band(&self, ws: &mut PlaneWorkspace, b: &mut [i16], mean: &mut [f32]) {
        let (n, k, width) = (self.n, self.k, ws.width);
        let rows = ws.samples() / width.max(1);
        assert_eq!(ws.n, n);
        assert_eq!(b.len(), b_len(rows, width, k));
        assert_eq!(mean.len(), ws.samples());
        b.iter_mut().for_each(|v| *v = 0);
        // Colour by colour: its samples' product, then each sample's row of it in place.
        for c in 0..CHANNELS {
            let p = ws.counts[c];
            if p == 0 {
                continue;
            }
            let x = MatRef::from_column_major_slice(&ws.x[c], p, n);
            let v = MatRef::from_column_major_slice(&self.v_ext[c], n, k + 1);
            let dst = MatMut::from_column_major_slice_mut(&mut ws.prod[..p * (k + 1)], p, k + 1);
            matmul(dst, Accum::Replace, x, v, 1.0f32, Par::Seq);
            let inv: Vec<f32> = self.scales[c].iter().map(|&s| if s > 0.0 { 1.0 / s } else { 0.0 }).collect();
            for s in 0..ws.samples() {
                let (row, col) = (s / width, s % width);
                if ws.cell[row & 1][col & 1] != c {
                    continue;
                }
                let at = ws.index[s] as usize;
                for (j, &inv_j) in inv.iter().enumerate() {
                    b[b_index(row, col, width, j, k)] = round_i16(ws.prod[j * p + at] * inv_j);
                }
                mean[s] = ws.prod[k * p + at];
            }
        }
    }
}

impl Relighter {
    /// Relights one band of a mosaic, rows `width` samples wide whose first row has colours
    /// `cell`: `out[s] = w_c Ī[s] + Σ_j B[s, j] e_cj`, c the sample's colour.
    pub fn relight_plane(&self, b: &[i16], mean: &[f32], out: &mut [f32], width: usize, cell: Cell) {
        assert!(width > 0 && out.len().is_multiple_of(width), "a band is whole rows");
        assert_eq!(b.len(), b_len(out.len() / width, width, self.k));
        assert_eq!(mean.len(), out.len());
        #[cfg(target_arch = "x86_64")]
        if super::super::avx2::relight_plane_rows(self, b, mean, out, width, cell) {
            return;
        }
        let kp = stored_rank(self.k);
        for_each_plane_block(self, b, mean, out, width, cell, |block, _, c| {
            block_dot(block, &self.e[c * kp..(c + 1) * kp])
        });
    }

    /// [`Self::relight_plane`] on two threads, the band's first `⌈rows / 2⌉` rows here.
    pub fn relight_plane_par(&self, b: &[i16], mean: &[f32], out: &mut [f32], width: usize, cell: Cell) {
        let rows = out.len() / width.max(1);
        let first = bands::first_half(rows);
        let (o0, o1) = out.split_at_mut(first * width);
        let (b0, b1) = b.split_at(b_len(first, width, self.k));
        let (m0, m1) = mean.split_at(first * width);
        let cells = (cell, shifted(cell, first));
        bands::on_two_threads(((b0, m0, o0, cells.0), (b1, m1, o1, cells.1)), |(b, m, o, cell)| {
            if !o.is_empty() {
                self.relight_plane(b, m, o, width, cell)
            }
        });
    }
}

/// Runs `dots(block, start, c)` on every block of whole rows (`c` the block's colour) and writes
/// `w_c Ī + dots` for its samples (a phase's padded lanes are dropped).
#[inline(always)]
pub(in crate::solver) fn for_each_plane_block(
    r: &Relighter,
    b: &[i16],
    mean: &[f32],
    out: &mut [f32],
    width: usize,
    cell: Cell,
    mut dots: impl FnMut(&[i16], usize, usize) -> [f32; LANES],
) {
    let (bpr, len) = (blocks_per_row(width), block_len(r.k));
    for (row, (o_row, m_row)) in out.chunks_exact_mut(width).zip(mean.chunks_exact(width)).enumerate() {
        let mut blk = row * bpr;
        for phase in 0..2 {
            let c = cell[row & 1][phase];
            let samples = phase_len(width, phase);
            for first in (0..samples).step_by(LANES) {
                let start = blk * len;
                let d = dots(&b[start..start + len], start, c);
                for (lane, &dl) in d.iter().enumerate().take(samples - first) {
                    let col = phase + 2 * (first + lane);
                    o_row[col] = r.mean_weight[c] * m_row[col] + dl;
                }
                blk += 1;
            }
        }
    }
}

/// `Σ_j B[lane, j] e_j` for the 8 samples of one block, all lanes at once.
#[inline(always)]
fn block_dot(b: &[i16], e: &[f32]) -> [f32; LANES] {
    let mut acc = [0.0f32; LANES];
    let (rows, _) = b.as_chunks::<{ 2 * LANES }>();
    let (pairs, _) = e.as_chunks::<2>();
    for (row, ej) in rows.iter().zip(pairs) {
        for l in 0..LANES {
            acc[l] += f32::from(row[2 * l]) * ej[0] + f32::from(row[2 * l + 1]) * ej[1];
        }
    }
    acc
}

#[cfg(test)]
mod tests;
