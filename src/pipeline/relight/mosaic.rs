//! Relighting from factors kept in the mosaic: the relit mosaic, band by band, demosaiced once.
//!
//! For any λ the demosaic `D` (the mean of same-colour neighbours, a fixed linear filter) gives
//! `D(Σ_i λ_i M_i) = Σ_i λ_i D(M_i)`: the RGB relight of the demosaiced captures, from a third of
//! the factor bytes. Two steps of the camera's decode are not linear, and here they apply once,
//! to the relit mosaic, not to each capture: a code outside black..white is kept as it is (the
//! decode clamps each capture's value to [0, 1]), and the colour matrix's clip at 0 bites on the
//! result. Where neither bites the two routes agree up to the factors' rounding
//! (`tests/mosaic.rs` measures it).

use super::RelightError;
use crate::base::{bands, Rect};
use crate::sensor::mosaic::demosaic_values;
use crate::session::factors::MosaicFactors;
use crate::solver::factors::CHANNELS;

/// Takes relit mosaic rows in order and hands on the region's RGB rows as soon as every
/// sample their demosaic reads is in.
pub struct Demosaic<'a> {
    mosaic: &'a MosaicFactors,
    region: Rect,
    /// Relit plane rows `lo..hi` (relative to the plane), row-major.
    held: Vec<f32>,
    lo: u32,
    hi: u32,
    /// The next region row to hand on.
    next: u32,
    out: Vec<f32>,
}

impl<'a> Demosaic<'a> {
    pub fn new(mosaic: &'a MosaicFactors, region: Rect) -> Self {
        Demosaic { mosaic, region, held: Vec::new(), lo: 0, hi: 0, next: 0, out: Vec::new() }
    }

    /// The next relit rows of the plane; hands the region rows now complete to
    /// `sink(first_row, rows_rgb)`.
    pub fn push(
        &mut self,
        rows: &[f32],
        sink: &mut impl FnMut(u32, &[f32]) -> Result<(), RelightError>,
    ) -> Result<(), RelightError> {
        let (plane, region) = (self.mosaic.plane, self.region);
        let pw = plane.w as usize;
        self.held.extend_from_slice(rows);
        self.hi += (rows.len() / pw.max(1)) as u32;
        let oy = region.y - plane.y;
        // A region row is complete once the plane row below it is in (or the plane ends).
        let ready = if self.hi >= plane.h { region.h } else { self.hi.saturating_sub(1 + oy).min(region.h) };
        if ready <= self.next {
            return Ok(());
        }
        let want = Rect { x: region.x, y: region.y + self.next, w: region.w, h: ready - self.next };
        let win = Rect { x: plane.x, y: plane.y + self.lo, w: plane.w, h: self.hi - self.lo };
        let row_len = region.w as usize * CHANNELS;
        self.out.resize(want.h as usize * row_len, 0.0);
        // Two threads, each the demosaic of its half of the rows from the same window.
        let first = bands::first_half(want.h as usize) as u32;
        let halves = [Rect { h: first, ..want }, Rect { y: want.y + first, h: want.h - first, ..want }];
        let (o0, o1) = self.out.split_at_mut(first as usize * row_len);
        let (held, m) = (&self.held, self.mosaic);
        bands::on_two_threads(((halves[0], o0), (halves[1], o1)), |(r, o)| {
            if r.h > 0 {
                demosaic_values(held, win, r, m.cfa, m.colour_matrix, [1.0; 3], o);
            }
        });
        sink(self.next, &self.out)?;
        self.next = ready;
        // The rows the next region row's demosaic still reads: from the one above it.
        let keep = (self.next + oy).saturating_sub(1).max(self.lo).min(self.hi);
        self.held.drain(..(keep - self.lo) as usize * pw);
        self.lo = keep;
        Ok(())
    }
}

/// The i16 bound of a relit RGB value from the mosaic's per-channel bound: the demosaic's means
/// keep it, the diagonal colour matrix scales it.
pub fn rgb_bound(mosaic: &MosaicFactors, bound: [f64; CHANNELS]) -> [f64; CHANNELS] {
    let mut out = bound;
    if let Some(m) = mosaic.colour_matrix {
        for (c, b) in out.iter_mut().enumerate() {
            *b *= m[c][c].abs();
        }
    }
    out
}
