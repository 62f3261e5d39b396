//! The factor pass: `B` and `Ī` band by band over the frames at the chosen rank, and the clip
//! map beside them, as one [`frames`] pass. Each band is cut in two halves built on two
//! threads ([`bands::on_two_threads`]); memory is the band's, whatever the frame count.
//!
//! A raw session's factors are built in its mosaic ([`frames::run_mosaic`], one value a sample,
//! [`crate::solver::factors::plane`]): nothing is demosaiced, and the clip map records samples,
//! each with its own colour's values. Other sessions' are built from RGB, three values a pixel.

use crate::base::{bands, Rect};
use crate::pipeline::frames::{self, Bands, Pass};
use crate::pipeline::train::TrainOptions;
use crate::session::clip_map::{self, ClipMeta, ClipRecords, ClipWriter};
use crate::session::factors::{FactorWriter, MosaicFactors};
use crate::session::{Session, SessionError};
use crate::solver::factors::plane::{self, Cell, PlaneWorkspace};
use crate::solver::factors::{b_len, BandWorkspace, FactorBasis, CHANNELS};
use crate::solver::ChannelPrior;

/// Bytes a band row costs the pass (the captures' values as decoded and in the halves with
/// their clip bits, `B` and `Ī`, and the clip records where every pixel clips), for
/// [`band_rows`]; `spp` values a pixel.
fn per_row(width: usize, n: usize, k: usize, spp: usize) -> usize {
    width * spp * 4 * (2 * n + k + 2) + width * spp * (2 * k + 8) + width * n * (1 + 2 * CHANNELS)
}

/// Rows a band of the pass holds within `budget` bytes: even (two halves), at least 2; `spp`
/// values a pixel (3 for RGB, 1 for a mosaic).
pub fn band_rows(width: u32, height: u32, n: usize, k: usize, spp: usize, budget: usize) -> u32 {
    ((budget / per_row(width as usize, n, k, spp).max(1)) as u32).clamp(2, height.max(2)) & !1
}

/// A half band's workspace: every capture's values over its rows.
trait Half: Send + Sized {
    /// Values a pixel.
    const SPP: usize;
    /// Scratch for `rows` rows of `width` whose first is row `first` of the pass.
    fn make(basis: &FactorBasis, rows: usize, width: usize, first: usize, cell: Cell) -> Self;
    /// Whether it holds `rows` rows starting at row `first` as [`Half::make`] would make them.
    fn fits(&self, rows: usize, width: usize, first: usize, cell: Cell) -> bool;
    fn set_capture(&mut self, i: usize, values: &[f32]);
    /// Capture i's value at pixel `px`, channel c (0 where a mosaic's sample is another colour).
    fn value(&self, c: usize, i: usize, px: usize) -> f32;
    fn build(&mut self, basis: &FactorBasis, width: usize, b: &mut [i16], mean: &mut [f32]);
    fn b_len(rows: usize, width: usize, k: usize) -> usize;
}

impl Half for BandWorkspace {
    const SPP: usize = CHANNELS;
    fn make(basis: &FactorBasis, rows: usize, width: usize, _: usize, _: Cell) -> Self {
        basis.band_workspace(rows * width)
    }
    fn fits(&self, rows: usize, width: usize, _: usize, _: Cell) -> bool {
        self.pixels() == rows * width
    }
    fn set_capture(&mut self, i: usize, values: &[f32]) {
        BandWorkspace::set_capture(self, i, values)
    }
    fn value(&self, c: usize, i: usize, px: usize) -> f32 {
        BandWorkspace::value(self, c, i, px)
    }
    fn build(&mut self, basis: &FactorBasis, width: usize, b: &mut [i16], mean: &mut [f32]) {
        basis.build_band(self, width, b, mean)
    }
    fn b_len(rows: usize, width: usize, k: usize) -> usize {
        b_len(rows, width, k)
    }
}

impl Half for (PlaneWorkspace, Cell) {
    const SPP: usize = 1;
    fn make(basis: &FactorBasis, rows: usize, width: usize, first: usize, cell: Cell) -> Self {
        let cell = plane::shifted(cell, first);
        (PlaneWorkspace::new(basis, rows, width, cell), cell)
    }
    fn fits(&self, rows: usize, width: usize, first: usize, cell: Cell) -> bool {
        self.0.samples() == rows * width && self.1 == plane::shifted(cell, first)
    }
    fn set_capture(&mut self, i: usize, values: &[f32]) {
        self.0.set_capture(i, values)
    }
    fn value(&self, c: usize, i: usize, px: usize) -> f32 {
        if self.0.colour(px) == c {
            self.0.value(i, px)
        } else {
            0.0
        }
    }
    fn build(&mut self, basis: &FactorBasis, _: usize, b: &mut [i16], mean: &mut [f32]) {
        basis.build_plane_band(&mut self.0, b, mean)
    }
    fn b_len(rows: usize, width: usize, k: usize) -> usize {
        plane::b_len(rows, width, k)
    }
}

struct FactorPass<'a, H> {
    basis: &'a FactorBasis,
    width: usize,
    /// The mosaic's colours at the pass's first row (unused for RGB).
    cell: Cell,
    halves: [Option<H>; 2],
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

impl<H: Half> Pass for FactorPass<'_, H> {
    type Error = SessionError;

    fn begin(&mut self, first: u32, pixels: usize) -> Result<(), SessionError> {
        let (width, cell) = (self.width.max(1), self.cell);
        let rows = pixels / width;
        let split = bands::first_half(rows);
        self.pixels = [split * width, pixels - split * width];
        for (h, (r, at)) in self.halves.iter_mut().zip([(split, 0), (rows - split, split)]) {
            let first = first as usize + at;
            if h.as_ref().is_none_or(|h| !h.fits(r, width, first, cell)) {
                *h = Some(H::make(self.basis, r, width, first, cell));
            }
        }
        self.first = first as usize * self.width;
        Ok(())
    }

    fn capture(&mut self, i: usize, values: &[f32], clipped: &[u8]) -> Result<(), SessionError> {
        for (list, &f) in self.clipped_at.iter_mut().zip(clipped).filter(|(_, &f)| f != 0) {
            list.push((i as u16, f));
        }
        let (a, b) = values.split_at(self.pixels[0] * H::SPP);
        let [h0, h1] = &mut self.halves;
        h0.as_mut().expect("begun").set_capture(i, a);
        h1.as_mut().expect("begun").set_capture(i, b);
        Ok(())
    }

    fn end(&mut self) -> Result<(), SessionError> {
        let (width, k, basis, first) = (self.width, self.basis.k, self.basis, self.first);
        let [p0, p1] = self.pixels;
        let mut b_band = vec![0i16; H::b_len((p0 + p1) / width, width, k)];
        let mut mean_band = vec![0.0f32; (p0 + p1) * H::SPP];
        {
            // Each half on its thread: its `B`, its `Ī` and its clipped pixels' records.
            let (b0, b1) = b_band.split_at_mut(H::b_len(p0 / width, width, k));
            let (m0, m1) = mean_band.split_at_mut(p0 * H::SPP);
            let (l0, l1) = self.clipped_at.split_at_mut(p0);
            let [h0, h1] = &mut self.halves;
            let [r0, r1] = &mut self.records;
            let halves = ((h0, b0, m0, l0, r0, first), (h1, b1, m1, &mut l1[..p1], r1, first + p0));
            bands::on_two_threads(halves, |(h, b, m, lists, records, at)| {
                records.clear();
                let Some(h) = h.as_mut() else { return };
                if m.is_empty() {
                    return;
                }
                h.build(basis, width, b, m);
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

/// The factor pass of a training at `priors`' rank: the basis (at the scales of a raw session's
/// samples where its factors are kept in the mosaic, [`super::mosaic::plan`]), the rows a band,
/// the clip map's summary and the mosaic's record.
pub fn write(
    session: &Session,
    priors: &[ChannelPrior],
    opts: &TrainOptions,
    writer: &mut FactorWriter,
) -> Result<(FactorBasis, u32, ClipMeta, Option<MosaicFactors>), SessionError> {
    let mosaic = if opts.mosaic { super::mosaic::plan(session)? } else { None };
    let basis = match &mosaic {
        Some(m) => FactorBasis::with_range(priors, m.range),
        None => FactorBasis::new(priors),
    };
    let (area, spp) = mosaic.as_ref().map_or((session.manifest.region(), CHANNELS), |m| (m.plane, 1));
    let n = session.captures.len();
    let rows = band_rows(area.w, area.h, n, basis.k, spp, opts.band_budget);
    let clip = run(session, &basis, writer, rows, mosaic.as_ref().map(|m| (m.plane, m.cell())))?;
    Ok((basis, rows, clip, mosaic))
}

/// Writes `B` and `Ī` of `basis` over the session's relit region into `writer`, `rows` rows a
/// band, and the clip map beside them; returns the clip map's summary. With `mosaic` (the
/// plane of samples and its colours at the plane's corner) the factors are the raw mosaic's.
pub fn run(
    session: &Session,
    basis: &FactorBasis,
    writer: &mut FactorWriter,
    rows: u32,
    mosaic: Option<(Rect, Cell)>,
) -> Result<ClipMeta, SessionError> {
    match mosaic {
        None => run_pass::<BandWorkspace>(session, basis, writer, rows, session.manifest.region(), [[0; 2]; 2]),
        Some((plane, cell)) => run_pass::<(PlaneWorkspace, Cell)>(session, basis, writer, rows, plane, cell),
    }
}

fn run_pass<H: Half>(
    session: &Session,
    basis: &FactorBasis,
    writer: &mut FactorWriter,
    rows: u32,
    area: Rect,
    cell: Cell,
) -> Result<ClipMeta, SessionError> {
    let n = session.captures.len();
    let width = area.w as usize;
    let area_pixels = u64::from(area.w) * u64::from(area.h);
    let clip_writer = ClipWriter::create(&writer.dir().join(clip_map::FILE), n, area_pixels)?;
    let mut pass = FactorPass::<H> {
        basis,
        width,
        cell,
        halves: [None, None],
        pixels: [0, 0],
        first: 0,
        writer,
        clip_writer,
        clipped_at: vec![Vec::new(); rows as usize * width],
        records: [ClipRecords::new(n), ClipRecords::new(n)],
    };
    if H::SPP == 1 {
        frames::run_mosaic(session, n, area, rows, &mut pass)?;
    } else {
        frames::run(session, n, Bands::Contiguous { rows }, &mut pass)?;
    }
    // The band buffers are let go before the η passes read again.
    let FactorPass { clip_writer, .. } = pass;
    clip_writer.finish()
}
