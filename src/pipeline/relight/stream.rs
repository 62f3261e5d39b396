//! The relit region streamed from the factors band by band: `Ī + B·c` per pixel
//! ([`crate::solver::factors::Relighter`]), the pixels that clipped in some captures patched by
//! the clip-aware pass ([`super::clip_relight`]); factors kept in the mosaic relit per sample
//! and demosaiced once ([`super::mosaic`]).

use super::mosaic::{rgb_bound, Demosaic};
use super::{ClipMode, ClipRelight, ClipStats, RelightError, RelightOptions, Trained};
use crate::base::LinearImage;
use crate::session::clip_map::ClipDamaged;
use crate::session::factors;
use crate::session::{Session, SessionError};
use crate::solver::factors::{plane, Relighter, CHANNELS};
use crate::solver::MapSolution;

/// What a streamed relight did besides its pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Streamed {
    /// The i16 error bound of the factors' pixels, per channel.
    pub error_bound: [f64; CHANNELS],
    /// The clip-aware pass ([`crate::pipeline::relight::clip_relight`]), when it ran.
    pub clip: Option<ClipStats>,
}

/// Streams the relit region, band by band, to `sink(first_row, rows_rgb)`. Pixels that clipped
/// in some captures are relit without those captures when the session has a clip map and
/// [`RelightOptions::clip_mode`] is not [`ClipMode::Off`].
pub fn relight_stream(
    session: &Session,
    trained: &Trained,
    opts: &RelightOptions,
    solutions: &[MapSolution],
    band_rows: u32,
    mut sink: impl FnMut(u32, &[f32]) -> Result<(), RelightError>,
) -> Result<Streamed, RelightError> {
    let meta = &trained.meta;
    let basis = meta.basis(&trained.priors);
    let relighter = Relighter::new(&basis, solutions);
    let mut reader = factors::FactorReader::open(&session.dir, meta)?;
    let mut clip = match meta.clip.filter(|_| opts.clip_mode != ClipMode::Off) {
        Some(cm) => {
            let clip_eta = opts.clip_eta_for(meta);
            Some(ClipRelight::new(session, trained, cm, solutions, opts.clip_mode, clip_eta)?)
        }
        None => None,
    };
    let clip_damaged = |d: ClipDamaged| RelightError::Session(SessionError::ClipMap(d));
    let damaged = |d: factors::Damaged| RelightError::Factors { path: d.path, why: d.why };
    // Factors kept in the mosaic are a plane of samples, relit and patched per sample, then
    // demosaiced to the region's rows; RGB factors are the region's rows.
    let mosaic = meta.mosaic.as_ref();
    let (w, h) = mosaic.map_or((meta.region.w, meta.region.h), |m| (m.plane.w, m.plane.h));
    let (w, spp) = (w as usize, if mosaic.is_some() { 1 } else { CHANNELS });
    let mut demosaic = mosaic.map(|m| (Demosaic::new(m, meta.region), m.cell()));
    let (mut b, mut mean, mut out) = (Vec::new(), Vec::new(), Vec::new());
    let mut y = 0;
    while y < h {
        let rows = band_rows.max(1).min(h - y) as usize;
        reader.read_band(rows, &mut b, &mut mean).map_err(damaged)?;
        out.resize(rows * w * spp, 0.0);
        match demosaic.as_mut() {
            Some((d, cell)) => {
                relighter.relight_plane_par(&b, &mean, &mut out, w, plane::shifted(*cell, y as usize));
                if let Some(c) = clip.as_mut() {
                    c.patch_samples(y * w as u32, &mut out).map_err(clip_damaged)?;
                }
                d.push(&out, &mut sink)?;
            }
            None => {
                relighter.relight_band_par(&b, &mean, &mut out, w);
                if let Some(c) = clip.as_mut() {
                    c.patch(y * w as u32, &mut out).map_err(clip_damaged)?;
                }
                sink(y, &out)?;
            }
        }
        y += rows as u32;
    }
    reader.finish().map_err(damaged)?;
    let clip = clip.map(ClipRelight::finish).transpose().map_err(clip_damaged)?;
    let error_bound = mosaic.map_or(relighter.error_bound(), |m| rgb_bound(m, relighter.error_bound()));
    Ok(Streamed { error_bound, clip })
}

/// The whole relit region in memory (for encoders that take an image, and the dome).
pub fn relight_image(
    session: &Session,
    trained: &Trained,
    opts: &RelightOptions,
    solutions: &[MapSolution],
) -> Result<LinearImage, RelightError> {
    let region = trained.meta.region;
    let mut img = LinearImage::new(region.w, region.h);
    let row = region.w as usize * CHANNELS;
    relight_stream(session, trained, opts, solutions, 32, |y, rows| {
        let start = y as usize * row;
        img.data[start..start + rows.len()].copy_from_slice(rows);
        Ok(())
    })?;
    Ok(img)
}
