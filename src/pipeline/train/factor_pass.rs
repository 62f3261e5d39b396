//! The factor pass: `B` and `Ī` band by band over the frames at the chosen rank, and the clip
//! map beside them, as one [`frames`] pass. Each band is cut in two halves built on two
//! threads ([`bands::on_two_threads`]); memory is the band's, whatever the frame count.

use crate::base::bands;
use crate::pipeline::frames::{self, Bands, Pass};
use crate::session::clip_map::{self, ClipMeta, ClipRecords, ClipWriter};
use crate::session::factors::FactorWriter;
use crate::session::{Session, SessionError};
use crate::solver::factors::{b_len, BandWorkspace, FactorBasis, CHANNELS};

/// Bytes a band row costs the pass (the captures' values as decoded and in the halves with
/// their clip bits, `B` and `Ī`, and the clip records where every pixel clips), for
/// [`band_rows`].
fn per_row(width: usize, n: usize, k: usize) -> usize {
    width * CHANNELS * 4 * (2 * n + k + 2) + width * CHANNELS * (2 * k + 8) + width * n * (1 + 2 * CHANNELS)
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
    /// Each half's clipped pixels, encoded on its thread.
    records: [ClipRecords; 2],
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
        let (width, k, basis, first) = (self.width, self.basis.k, self.basis, self.first);
        let [p0, p1] = self.pixels;
        let mut b_band = vec![0i16; b_len((p0 + p1) / width, width, k)];
        let mut mean_band = vec![0.0f32; (p0 + p1) * CHANNELS];
        {
            // Each half on its thread: its `B`, its `Ī` and its clipped pixels' records.
            let (b0, b1) = b_band.split_at_mut(b_len(p0 / width, width, k));
            let (m0, m1) = mean_band.split_at_mut(p0 * CHANNELS);
            let (l0, l1) = self.clipped_at.split_at_mut(p0);
            let [h0, h1] = &mut self.halves;
            let [r0, r1] = &mut self.records;
            let halves = ((h0, b0, m0, l0, r0, first), (h1, b1, m1, &mut l1[..p1], r1, first + p0));
            bands::on_two_threads(halves, |(h, b, m, lists, records, at)| {
                basis.build_band(h, width, b, m);
                records.clear();
                for (px, list) in lists.iter_mut().enumerate().filter(|(_, l)| !l.is_empty()) {
                    records.push((at + px) as u32, list, |i, c| h.value(c, i, px));
                    list.clear();
                }
            });
        }
        self.writer.write_band(&b_band, &mean_band)?;
        self.records.iter().try_for_each(|r| self.clip_writer.append(r))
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
        records: [ClipRecords::new(n), ClipRecords::new(n)],
    };
    frames::run(session, n, Bands::Contiguous { rows }, &mut pass)?;
    // The band buffers are let go before the η passes read again.
    let FactorPass { clip_writer, .. } = pass;
    clip_writer.finish()
}
