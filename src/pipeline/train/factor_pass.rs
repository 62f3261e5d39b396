//! The factor pass: `B` and `Ī` band by band over the frames at the chosen rank, and the clip
//! map beside them, as one [`frames`] pass. Each band is cut in two halves built on two
//! threads ([`bands::on_two_threads`]); memory is the band's, whatever the frame count.

use crate::base::bands;
use crate::pipeline::frames::{self, Bands, Pass};
use crate::session::clip_map::{self, ClipMeta, ClipWriter};
use crate::session::factors::FactorWriter;
use crate::session::{Session, SessionError};
use crate::solver::factors::{b_len, BandWorkspace, FactorBasis, CHANNELS};

/// Bytes a band row costs the pass (the captures' values in the halves, `B` and `Ī`), for
/// [`band_rows`].
fn per_row(width: usize, n: usize, k: usize) -> usize {
    width * CHANNELS * 4 * (n + k + 2) + width * CHANNELS * (2 * k + 8)
}

/// Rows a band of the pass holds within `budget` bytes: even (two halves), at least 2.
pub fn band_rows(width: u32, height: u32, n: usize, k: usize, budget: usize) -> u32 {
    ((budget / per_row(width as usize, n, k).max(1)) as u32).clamp(2, height.max(2)) & !1
}

struct FactorPass<'a> {
    basis: &'a FactorBasis,
    width: usize,
    halves: [BandWorkspace; 2],
    /// Pixels of the band's two halves.
    pixels: [usize; 2],
    /// The band's first pixel in the region.
    first: usize,
    writer: &'a mut FactorWriter,
    clip_writer: ClipWriter,
    /// Per pixel of the band, the captures that clipped there and in which channels (most stay
    /// empty).
    clipped_at: Vec<Vec<(u16, u8)>>,
}

impl Pass for FactorPass<'_> {
    type Error = SessionError;

    fn begin(&mut self, first: u32, pixels: usize) -> Result<(), SessionError> {
        let rows = pixels / self.width.max(1);
        let split = bands::first_half(rows) * self.width;
        self.pixels = [split, pixels - split];
        for (h, p) in self.halves.iter_mut().zip(self.pixels) {
            if h.pixels() != p {
                *h = self.basis.band_workspace(p);
            }
        }
        self.first = first as usize * self.width;
        Ok(())
    }

    fn capture(&mut self, i: usize, rgb: &[f32], clipped: &[u8]) -> Result<(), SessionError> {
        for (list, &f) in self.clipped_at.iter_mut().zip(clipped).filter(|(_, &f)| f != 0) {
            list.push((i as u16, f));
        }
        let (a, b) = rgb.split_at(self.pixels[0] * CHANNELS);
        self.halves[0].set_capture(i, a);
        self.halves[1].set_capture(i, b);
        Ok(())
    }

    fn end(&mut self) -> Result<(), SessionError> {
        let (width, k, basis) = (self.width, self.basis.k, self.basis);
        let [p0, p1] = self.pixels;
        let mut b_band = vec![0i16; b_len((p0 + p1) / width, width, k)];
        let mut mean_band = vec![0.0f32; (p0 + p1) * CHANNELS];
        {
            let (b0, b1) = b_band.split_at_mut(b_len(p0 / width, width, k));
            let (m0, m1) = mean_band.split_at_mut(p0 * CHANNELS);
            let [h0, h1] = &mut self.halves;
            bands::on_two_threads(((h0, b0, m0), (h1, b1, m1)), |(h, b, m)| basis.build_band(h, width, b, m));
        }
        self.writer.write_band(&b_band, &mean_band)?;
        for (px, list) in self.clipped_at.iter_mut().enumerate().take(p0 + p1) {
            if list.is_empty() {
                continue;
            }
            let (half, at) = if px < p0 { (&self.halves[0], px) } else { (&self.halves[1], px - p0) };
            self.clip_writer.push((self.first + px) as u32, list, |i, c| half.value(c, i, at))?;
            list.clear();
        }
        Ok(())
    }
}

/// Writes `B` and `Ī` of `basis` over the session's relit region into `writer`, `rows` rows a
/// band, and the clip map beside them; returns the clip map's summary.
pub fn run(
    session: &Session,
    basis: &FactorBasis,
    writer: &mut FactorWriter,
    rows: u32,
) -> Result<ClipMeta, SessionError> {
    let n = session.captures.len();
    let region = session.manifest.region();
    let width = region.w as usize;
    let half = (rows / 2) as usize * width;
    let region_pixels = u64::from(region.w) * u64::from(region.h);
    let clip_writer = ClipWriter::create(&writer.dir().join(clip_map::FILE), n, region_pixels)?;
    let mut pass = FactorPass {
        basis,
        width,
        halves: [basis.band_workspace(half), basis.band_workspace(half)],
        pixels: [0, 0],
        first: 0,
        writer,
        clip_writer,
        clipped_at: vec![Vec::new(); rows as usize * width],
    };
    frames::run(session, n, Bands::Contiguous { rows }, &mut pass)?;
    // The band buffers are let go before the η passes read again.
    let FactorPass { clip_writer, .. } = pass;
    clip_writer.finish()
}
