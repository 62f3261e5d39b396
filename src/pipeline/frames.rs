//! The one pass over a session's stored frames: every capture's values, band by band, handed to
//! a [`Pass`] — the factor pass of `train`, `eval`'s Gram against the truth, the strided Gram
//! that chooses rank and η, the two-fold η's pixel samples.
//!
//! A pass reads either the whole relit region in contiguous bands ([`Bands::Contiguous`]: every
//! reader decodes the band once) or a square lattice of it, every `s`-th row and column
//! ([`Bands::Lattice`]: each picked row read on its own, so a reader holds one row, not a band,
//! and only the picked columns reach the pass). Within a band the captures come in order
//! `0..n`, each as `pixels × 3` values (row-major over the band's rows, then its columns) with
//! one clip byte per pixel (bit c: the sensor clipped channel c, [`crate::session::frame`]).

use crate::base::Rect;
use crate::session::{Session, SessionError};
use crate::solver::factors::CHANNELS;

/// What a pass does with the frames.
pub trait Pass {
    type Error: From<SessionError>;
    /// Capture `i`'s values over the band and their clip bits.
    fn capture(&mut self, i: usize, rgb: &[f32], clipped: &[u8]) -> Result<(), Self::Error>;
    /// A band begins: `first` is its first row, relative to the region, and it holds `pixels`.
    fn begin(&mut self, first: u32, pixels: usize) -> Result<(), Self::Error> {
        let _ = (first, pixels);
        Ok(())
    }
    /// Every capture of the band has been seen.
    fn end(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// How the region is cut into bands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bands {
    /// Every row, `rows` rows a band (the last may hold fewer).
    Contiguous { rows: u32 },
    /// Every `stride`-th row and column from the region's corner, `rows` picked rows a band.
    Lattice { stride: u32, rows: usize },
}

/// The lattice stride that picks at most about `max_pixels` pixels of `region`:
/// `⌈√(w·h / max_pixels)⌉`, at least 1.
pub fn stride_for(region: Rect, max_pixels: usize) -> u32 {
    let area = f64::from(region.w) * f64::from(region.h);
    (area / max_pixels.max(1) as f64).sqrt().ceil().max(1.0) as u32
}

/// The rows and columns a lattice of `stride` picks in `region` (relative to its corner).
pub fn lattice(region: Rect, stride: u32) -> (Vec<u32>, Vec<usize>) {
    let s = stride.max(1);
    ((0..region.h).step_by(s as usize).collect(), (0..region.w as usize).step_by(s as usize).collect())
}

/// Runs `pass` over the first `n` captures of `session`, over its relit region.
pub fn run<P: Pass>(session: &Session, n: usize, bands: Bands, pass: &mut P) -> Result<(), P::Error> {
    let region = session.manifest.region();
    let mut readers = (0..n).map(|i| session.frame_reader(i)).collect::<Result<Vec<_>, _>>()?;
    let w = region.w as usize;
    let read_err = |e| P::Error::from(SessionError::from(e));
    match bands {
        Bands::Contiguous { rows: band_rows } => {
            let band_rows = band_rows.clamp(1, region.h.max(1));
            let mut rgb = vec![0.0f32; band_rows as usize * w * CHANNELS];
            let mut bits = vec![0u8; band_rows as usize * w];
            let mut y = 0;
            while y < region.h {
                let rows = band_rows.min(region.h - y);
                let p = rows as usize * w;
                pass.begin(y, p)?;
                for (i, r) in readers.iter_mut().enumerate() {
                    let (band, flags) = (&mut rgb[..p * CHANNELS], &mut bits[..p]);
                    r.read_rows_clipped(region.y + y, region.y + y + rows, region.x, region.w, band, flags)
                        .map_err(read_err)?;
                    pass.capture(i, band, flags)?;
                }
                pass.end()?;
                y += rows;
            }
        }
        Bands::Lattice { stride, rows: per_band } => {
            let (rows, cols) = lattice(region, stride);
            let mut row = vec![0.0f32; w * CHANNELS];
            let mut row_bits = vec![0u8; w];
            let per_band = per_band.max(1);
            let mut rgb = vec![0.0f32; per_band * cols.len() * CHANNELS];
            let mut bits = vec![0u8; per_band * cols.len()];
            for band in rows.chunks(per_band) {
                let p = band.len() * cols.len();
                pass.begin(band[0], p)?;
                for (i, r) in readers.iter_mut().enumerate() {
                    for (a, &ry) in band.iter().enumerate() {
                        r.read_rows_clipped(
                            region.y + ry,
                            region.y + ry + 1,
                            region.x,
                            region.w,
                            &mut row,
                            &mut row_bits,
                        )
                        .map_err(read_err)?;
                        for (b, &cx) in cols.iter().enumerate() {
                            let at = a * cols.len() + b;
                            rgb[at * CHANNELS..(at + 1) * CHANNELS]
                                .copy_from_slice(&row[cx * CHANNELS..(cx + 1) * CHANNELS]);
                            bits[at] = row_bits[cx];
                        }
                    }
                    pass.capture(i, &rgb[..p * CHANNELS], &bits[..p])?;
                }
                pass.end()?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stride_picks_at_most_about_the_asked_pixels() {
        let region = Rect { x: 0, y: 0, w: 300, h: 200 };
        assert_eq!(stride_for(region, 60_000), 1);
        assert_eq!(stride_for(region, 15_000), 2);
        assert_eq!(stride_for(region, 14_999), 3);
        assert_eq!(stride_for(region, 0), 245);
        let (rows, cols) = lattice(region, 3);
        assert_eq!((rows.len(), cols.len()), (67, 100));
        assert_eq!((rows[1], cols[99]), (3, 297));
    }
}
