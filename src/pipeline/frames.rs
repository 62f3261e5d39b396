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
//! The captures of a band are decoded first, on two threads (decoding is most of a pass's
//! time), so a pass holds every capture's band once more as decoded values.

use crate::base::{bands, Rect};
use crate::session::frame::FrameReader;
use crate::session::lattice::{self, LatticeFile};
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

pub use crate::session::lattice::{lattice, stride_for};

/// Runs `pass` over the first `n` captures of `session`, over its relit region. Each band's
/// captures are decoded on two threads (the readers split in halves), then
/// handed to the pass in order.
pub fn run<P: Pass>(session: &Session, n: usize, bands: Bands, pass: &mut P) -> Result<(), P::Error> {
    let region = session.manifest.region();
    let w = region.w as usize;
    let read_err = |e| P::Error::from(SessionError::from(e));
    let (mut rgb, mut bits) = (Vec::new(), Vec::new());
    let feed = |pass: &mut P, p: usize, rgb: &[f32], bits: &[u8]| feed(pass, n, p, CHANNELS, rgb, bits);
    match bands {
        Bands::Contiguous { rows: band_rows } => {
            let mut readers = (0..n).map(|i| session.frame_reader(i)).collect::<Result<Vec<_>, _>>()?;
            let band_rows = band_rows.clamp(1, region.h.max(1));
            let mut y = 0;
            while y < region.h {
                let rows = band_rows.min(region.h - y);
                let p = rows as usize * w;
                pass.begin(y, p)?;
                let (y0, y1) = (region.y + y, region.y + y + rows);
                decode_band(&mut readers, p, CHANNELS, &mut rgb, &mut bits, |r, band, flags, _| {
                    r.read_rows_clipped(y0, y1, region.x, region.w, band, flags)
                })
                .map_err(read_err)?;
                feed(pass, p, &rgb, &bits)?;
                y += rows;
            }
        }
        Bands::Lattice { stride, rows: per_band } => {
            let (rows, cols) = lattice(region, stride);
            let mut sources = (0..n).map(|i| LatticeSource::open(session, i, stride)).collect::<Result<Vec<_>, _>>()?;
            let per_band = per_band.max(1);
            for (b, band) in rows.chunks(per_band).enumerate() {
                let p = band.len() * cols.len();
                pass.begin(band[0], p)?;
                let first = b * per_band;
                decode_band(&mut sources, p, CHANNELS, &mut rgb, &mut bits, |src, out, flags, scratch| {
                    src.read(session, region, (first, band), &cols, out, flags, scratch)
                })?;
                feed(pass, p, &rgb, &bits)?;
            }
        }
    }
    Ok(())
}

/// Where a lattice pass reads a capture's values: its lattice file ([`lattice`]), or its frame
/// where the file is missing, made for another lattice or frame, or damaged (the same values).
enum LatticeSource {
    File { file: LatticeFile, capture: usize, stride: u32 },
    Frame(Box<FrameReader>),
}

impl LatticeSource {
    fn open(session: &Session, i: usize, stride: u32) -> Result<Self, SessionError> {
        let rec = &session.captures[i];
        let region = session.manifest.region();
        if let [frame_crc] = rec.frame_crcs[..] {
            let key = lattice::Key { stride, region, frame_crc };
            match LatticeFile::open(&lattice::path(&session.dir, rec.seq), key) {
                Ok(Some(file)) => return Ok(LatticeSource::File { file, capture: i, stride }),
                Ok(None) => {}
                Err(e) => tracing::warn!(capture = rec.seq, "its lattice file does not read ({e}); its frame is read"),
            }
        }
        Ok(LatticeSource::Frame(Box::new(session.frame_reader(i)?)))
    }

    /// The lattice rows `rows` (the band's, the first of them the lattice's row `first`).
    #[allow(clippy::too_many_arguments)]
    fn read(
        &mut self,
        session: &Session,
        region: Rect,
        (first, rows): (usize, &[u32]),
        cols: &[usize],
        out: &mut [f32],
        flags: &mut [u8],
        scratch: &mut Scratch,
    ) -> Result<(), SessionError> {
        if let LatticeSource::File { file, capture, stride } = self {
            match file.read_rows(first, first + rows.len(), out, flags) {
                Ok(()) => return Ok(()),
                Err(e) => {
                    let seq = session.captures[*capture].seq;
                    tracing::warn!(
                        capture = seq,
                        stride = *stride,
                        "its lattice file does not read ({e}); its frame is read"
                    );
                    *self = LatticeSource::Frame(Box::new(session.frame_reader(*capture)?));
                }
            }
        }
        match self {
            LatticeSource::Frame(r) => Ok(lattice::read_frame_lattice(r, region, rows, cols, out, flags, scratch)?),
            LatticeSource::File { .. } => unreachable!("replaced by its frame above"),
        }
    }
}

/// Runs `pass` over the raw mosaics of the first `n` captures, over `plane` (frame coordinates,
/// inside the stored regions), `rows` rows a band: each capture's band as one value a sample
/// ([`FrameReader::read_mosaic`]: relative to white, white-balanced, unclamped) with its clip
/// bits, decoded on two threads as [`run`] does. Nothing is demosaiced.
pub fn run_mosaic<P: Pass>(session: &Session, n: usize, plane: Rect, rows: u32, pass: &mut P) -> Result<(), P::Error> {
    let mut readers = (0..n).map(|i| session.frame_reader(i)).collect::<Result<Vec<_>, _>>()?;
    let read_err = |e| P::Error::from(SessionError::from(e));
    let (mut values, mut bits) = (Vec::new(), Vec::new());
    let band_rows = rows.clamp(1, plane.h.max(1));
    let mut y = 0;
    while y < plane.h {
        let rows = band_rows.min(plane.h - y);
        let p = rows as usize * plane.w as usize;
        pass.begin(y, p)?;
        let (y0, y1) = (plane.y + y, plane.y + y + rows);
        decode_band(&mut readers, p, 1, &mut values, &mut bits, |r, band, flags, _| {
            r.read_mosaic(y0, y1, plane.x, plane.w, band, flags)
        })
        .map_err(read_err)?;
        feed(pass, n, p, 1, &values, &bits)?;
        y += rows;
    }
    Ok(())
}

/// Hands every capture's band (`p` pixels of `spp` values) to the pass in order, then ends it.
fn feed<P: Pass>(pass: &mut P, n: usize, p: usize, spp: usize, values: &[f32], bits: &[u8]) -> Result<(), P::Error> {
    for i in 0..n {
        pass.capture(i, &values[i * p * spp..(i + 1) * p * spp], &bits[i * p..(i + 1) * p])?;
    }
    pass.end()
}

/// A thread's scratch for [`decode_band`]'s reads: a row of values and its clip bits.
type Scratch = (Vec<f32>, Vec<u8>);

/// Every reader's band of `p` pixels of `spp` values, read by `read` on two threads (the first
/// half of the readers on this one): capture i's values at `rgb[i·spp·p..]`, its clip bits at
/// `bits[i·p..]`. The error of the earliest capture that failed, if any.
fn decode_band<R: Send, E: Send>(
    readers: &mut [R],
    p: usize,
    spp: usize,
    rgb: &mut Vec<f32>,
    bits: &mut Vec<u8>,
    read: impl Fn(&mut R, &mut [f32], &mut [u8], &mut Scratch) -> Result<(), E> + Sync,
) -> Result<(), E> {
    let n = readers.len();
    rgb.resize(n * p * spp, 0.0);
    bits.resize(n * p, 0);
    if p == 0 {
        return Ok(());
    }
    let split = bands::first_half(n);
    let (ra, rb) = readers.split_at_mut(split);
    let (ga, gb) = rgb.split_at_mut(split * p * spp);
    let (ba, bb) = bits.split_at_mut(split * p);
    let read = &read;
    let half = move |(rs, g, b): (&mut [R], &mut [f32], &mut [u8])| -> Result<(), E> {
        let mut scratch = (Vec::new(), Vec::new());
        for ((r, g), b) in rs.iter_mut().zip(g.chunks_exact_mut(p * spp)).zip(b.chunks_exact_mut(p)) {
            read(r, g, b, &mut scratch)?;
        }
        Ok(())
    };
    let (first, second) = std::thread::scope(|s| {
        let second = s.spawn(move || half((rb, gb, bb)));
        (half((ra, ga, ba)), second.join())
    });
    first.and(second.unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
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
