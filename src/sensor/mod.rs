//! The sensor's own floor, below the session store and the cameras: its profile (colour filter
//! pattern, black and white levels, colour matrix, [`profile`]), a raw frame as it gives one
//! ([`RawMosaic`]) and the demosaic to linear RGB ([`mosaic`]).

pub mod mosaic;
pub mod profile;

use crate::base::LinearImage;

/// A raw sensor frame as the sensor gave it: one code a pixel in the profile's colour filter
/// pattern, with the white-balance gains (red, blue) it was taken with.
#[derive(Debug, Clone, PartialEq)]
pub struct RawMosaic {
    pub width: u32,
    pub height: u32,
    pub codes: Vec<u16>,
    pub profile: profile::SensorProfile,
    pub gains: [f64; 2],
}

impl RawMosaic {
    pub fn demosaic(&self) -> LinearImage {
        mosaic::demosaic(&self.codes, self.width, self.height, &self.profile, self.gains)
    }

    /// The frame-sized image whose pixels in `rect` (clipped to the frame) are the demosaic's,
    /// value for value, and black elsewhere.
    pub fn demosaic_within(&self, rect: crate::base::Rect) -> LinearImage {
        use crate::base::Rect;
        let mut out = LinearImage::new(self.width, self.height);
        let (x1, y1) = ((rect.x + rect.w).min(self.width), (rect.y + rect.h).min(self.height));
        let want = Rect { x: rect.x.min(x1), y: rect.y.min(y1), w: x1 - rect.x.min(x1), h: y1 - rect.y.min(y1) };
        if want.w == 0 || want.h == 0 {
            return out;
        }
        // The window holds every neighbour the frame has of `want`.
        let (wx0, wy0) = (want.x.saturating_sub(1), want.y.saturating_sub(1));
        let (wx1, wy1) = ((x1 + 1).min(self.width), (y1 + 1).min(self.height));
        let win = Rect { x: wx0, y: wy0, w: wx1 - wx0, h: wy1 - wy0 };
        let codes: Vec<u16> = (win.y..win.y + win.h)
            .flat_map(|y| {
                let start = (y * self.width + win.x) as usize;
                self.codes[start..start + win.w as usize].iter().copied()
            })
            .collect();
        let mut px = vec![0.0f32; want.w as usize * want.h as usize * 3];
        mosaic::demosaic_window(&codes, win, want, &self.profile, self.gains, &mut px);
        for (row, src) in px.chunks_exact(want.w as usize * 3).enumerate() {
            let start = ((want.y as usize + row) * self.width as usize + want.x as usize) * 3;
            out.data[start..start + src.len()].copy_from_slice(src);
        }
        out
    }
}
