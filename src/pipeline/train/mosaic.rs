//! Whether a session's factors are kept in its sensor's mosaic, and where.
//!
//! They are when every frame is a raw mosaic of one sensor (one profile; the white-balance
//! gains may differ per capture, they are applied per sample) whose colour matrix, if any, is
//! diagonal: a matrix that mixes channels would need each channel's weights at every sample,
//! three values a sample again, so such a session keeps RGB factors.

use crate::base::Rect;
use crate::sensor::profile::SensorProfile;
use crate::session::factors::MosaicFactors;
use crate::session::frame::FrameReader;
use crate::session::packed_frame::Layout;
use crate::session::{Session, SessionError};
use crate::solver::factors::CHANNELS;

/// The mosaic factors' plane for `session` and the range of its samples per channel (for the
/// i16 scales); `None`: RGB factors.
pub fn plan(session: &Session) -> Result<Option<MosaicFactors>, SessionError> {
    let region = session.manifest.region();
    let mut profile: Option<SensorProfile> = None;
    let mut gain_max = [1.0f64; CHANNELS];
    let mut stored: Option<Rect> = None;
    for i in 0..session.captures.len() {
        let FrameReader::Packed(r) = session.frame_reader(i)? else { return Ok(None) };
        let Layout::Bayer { profile: p, gains } = &r.header.layout else { return Ok(None) };
        if profile.as_ref().is_some_and(|q| q != p) || !diagonal(p.colour_matrix) {
            return Ok(None);
        }
        profile.get_or_insert_with(|| p.clone());
        gain_max[0] = gain_max[0].max(gains[0]);
        gain_max[2] = gain_max[2].max(gains[1]);
        if stored.is_none() {
            stored = r.header.regions.iter().map(|g| g.rect).find(|g| g.contains(&region));
        }
    }
    let (Some(p), Some(stored)) = (profile, stored) else { return Ok(None) };
    let plane = grown_within(region, stored);
    let span = p.white_level - p.black_level;
    let max_code = f64::from((1u32 << p.bits) - 1);
    let range = gain_max.map(|g| (-g * p.black_level / span, g * (max_code - p.black_level) / span));
    Ok(Some(MosaicFactors { plane, cfa: p.cfa, colour_matrix: p.colour_matrix, range }))
}

/// Whether a colour matrix leaves each channel its own (no matrix, or zeros off the diagonal).
fn diagonal(m: Option<[[f64; 3]; 3]>) -> bool {
    m.is_none_or(|m| (0..3).all(|r| (0..3).all(|c| r == c || m[r][c] == 0.0)))
}

/// `r` grown by one sample each side, inside `within` (which holds `r`).
fn grown_within(r: Rect, within: Rect) -> Rect {
    let (x0, y0) = (r.x.saturating_sub(1).max(within.x), r.y.saturating_sub(1).max(within.y));
    let (x1, y1) = ((r.x + r.w + 1).min(within.x + within.w), (r.y + r.h + 1).min(within.y + within.h));
    Rect { x: x0, y: y0, w: x1 - x0, h: y1 - y0 }
}

#[cfg(test)]
mod tests;
