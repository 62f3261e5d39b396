//! A Bayer frame's pixels as a read gives them: demosaiced from the window of codes around
//! them, with their clip flags; from a stored frame's codes or from the mosaic in memory.

use crate::base::Rect;
use crate::sensor::mosaic::demosaic_window;
use crate::sensor::profile::SensorProfile;
use crate::sensor::RawMosaic;

/// The pixels `want` demosaiced from the codes of the window `win` around them, and their clip
/// flags: what a read of a Bayer frame gives.
pub(super) fn bayer_rows(
    window: &[u16],
    win: Rect,
    want: Rect,
    (profile, gains): (&SensorProfile, [f64; 2]),
    out: &mut [f32],
    clipped: Option<&mut [u8]>,
) {
    demosaic_window(window, win, want, profile, gains, out);
    if let Some(clipped) = clipped {
        mark_clipped_sites(window, win, want, profile.white_level, clipped);
    }
}

/// What [`super::PackedReader::read_rows_clipped`] gives of the pixels `want` of a frame written from
/// `raw` storing `rects` ([`super::write`]), from the mosaic in memory: the same window of the
/// same codes (clamped to the sensor's depth as stored), the same demosaic. `None` where no
/// stored rectangle holds `want`.
pub fn read_rows_of_mosaic(
    raw: &RawMosaic,
    rects: &[Rect],
    want: Rect,
    out: &mut [f32],
    clipped: &mut [u8],
) -> Option<()> {
    let rect = *rects.iter().find(|r| r.contains(&want))?;
    let ya = want.y.saturating_sub(1).max(rect.y);
    let yb = (want.y + want.h + 1).min(rect.y + rect.h);
    let max = ((1u32 << raw.profile.bits) - 1) as u16;
    let width = raw.width as usize;
    let mut window = Vec::with_capacity(rect.w as usize * (yb - ya) as usize);
    for y in ya..yb {
        let start = y as usize * width + rect.x as usize;
        window.extend(raw.codes[start..start + rect.w as usize].iter().map(|&c| c.min(max)));
    }
    let win = Rect { x: rect.x, y: ya, w: rect.w, h: yb - ya };
    bayer_rows(&window, win, want, (&raw.profile, raw.gains), out, Some(clipped));
    Some(())
}

/// `clipped[p]` for each pixel of `want`: all three channels (0b111) when some code of its 3 × 3
/// neighbourhood inside `win` (the sites its demosaic reads) is at or above `white`, else 0.
fn mark_clipped_sites(codes: &[u16], win: Rect, want: Rect, white: f64, clipped: &mut [u8]) {
    // Most windows hold no code at white: one scan for the largest code settles them.
    if codes.iter().copied().max().is_none_or(|m| f64::from(m) < white) {
        clipped.iter_mut().for_each(|c| *c = 0);
        return;
    }
    let stride = win.w as usize;
    let at_white: Vec<bool> = codes.iter().map(|&c| f64::from(c) >= white).collect();
    for (row, y) in (want.y..want.y + want.h).enumerate() {
        let (ya, yb) = (y.saturating_sub(1).max(win.y), (y + 2).min(win.y + win.h));
        for (col, x) in (want.x..want.x + want.w).enumerate() {
            let (xa, xb) = (x.saturating_sub(1).max(win.x), (x + 2).min(win.x + win.w));
            let any = (ya..yb).any(|sy| {
                let base = (sy - win.y) as usize * stride;
                (xa..xb).any(|sx| at_white[base + (sx - win.x) as usize])
            });
            clipped[row * want.w as usize + col] = if any { 0b111 } else { 0 };
        }
    }
}
