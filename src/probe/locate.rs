//! Finding the probe ball in the first frames of a sweep.
//!
//! The ball is black and glossy: far darker on average than anything around it (4 % Fresnel
//! reflectance, 2 % diffuse), it flickers as highlights pass, and it is round. Over the frames,
//! the mean luminance `μ` is taken and downsampled to at most 192 pixels across; then every
//! centre and radius `r` is scored by contrast, with an integral image so each costs O(1): the
//! mean of a frame around the ball (between squares of half-side 1.15 r and 1.5 r) minus the mean
//! inside its inscribed square (half-side 0.7 r), relative to the median. A shadow under the ball
//! darkens only one side of the frame, so the ball itself still scores best. The best candidate
//! must be dark inside (below a quarter of the median), flicker (peak ≥ 1.5 × its mean), and
//! stand out (contrast ≥ 0.3); otherwise the answer is `None`, never a guess.

use crate::base::LinearImage;
use crate::base::Rect;

/// Summed-area table of a w × h image, (w + 1) × (h + 1).
struct Integral {
    w: usize,
    sums: Vec<f64>,
}

impl Integral {
    fn new(v: &[f32], w: usize, h: usize) -> Self {
        let mut sums = vec![0.0; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0.0;
            for x in 0..w {
                row += f64::from(v[y * w + x]);
                sums[(y + 1) * (w + 1) + x + 1] = sums[y * (w + 1) + x + 1] + row;
            }
        }
        Integral { w, sums }
    }

    /// Sum over [x0, x1) × [y0, y1).
    fn sum(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> f64 {
        let s = |x: usize, y: usize| self.sums[y * (self.w + 1) + x];
        s(x1, y1) - s(x0, y1) - s(x1, y0) + s(x0, y0)
    }
}

pub fn locate(frames: &[LinearImage]) -> Option<Rect> {
    let first = frames.first()?;
    let (w, h) = (first.width as usize, first.height as usize);
    if frames.len() < 3 || frames.iter().any(|f| (f.width as usize, f.height as usize) != (w, h)) {
        return None;
    }
    let f = w.div_ceil(192).max(1);
    let (sw, sh) = (w / f, h / f);
    if sw < 16 || sh < 16 {
        return None;
    }
    let mut mean = vec![0.0f32; sw * sh];
    let mut peak = vec![0.0f32; sw * sh];
    for frame in frames {
        let mut small = vec![0.0f32; sw * sh];
        for y in 0..sh * f {
            for x in 0..sw * f {
                let p = &frame.data[(y * w + x) * 3..(y * w + x) * 3 + 3];
                small[(y / f) * sw + x / f] += (p[0] + p[1] + p[2]) / (3 * f * f) as f32;
            }
        }
        for i in 0..sw * sh {
            mean[i] += small[i] / frames.len() as f32;
            peak[i] = peak[i].max(small[i]);
        }
    }
    let mut sorted = mean.clone();
    sorted.sort_by(f32::total_cmp);
    let median = f64::from(sorted[sorted.len() / 2]).max(1e-6);
    let mean_i = Integral::new(&mean, sw, sh);
    let peak_i = Integral::new(&peak, sw, sh);
    let box_mean = |ii: &Integral, x0: usize, y0: usize, x1: usize, y1: usize| {
        ii.sum(x0, y0, x1, y1) / ((x1 - x0) * (y1 - y0)) as f64
    };
    let mut best: Option<(f64, usize, usize, usize)> = None;
    for r in 4..=(sw.min(sh) / 3) {
        let (inner, near, far) = ((r * 7).div_ceil(10), (r * 115).div_ceil(100), (r * 3).div_ceil(2));
        for cy in far..sh.saturating_sub(far) {
            for cx in far..sw.saturating_sub(far) {
                let inside = box_mean(&mean_i, cx - inner, cy - inner, cx + inner, cy + inner);
                if inside > 0.25 * median {
                    continue;
                }
                let outer_sum = mean_i.sum(cx - far, cy - far, cx + far, cy + far)
                    - mean_i.sum(cx - near, cy - near, cx + near, cy + near);
                let outer = outer_sum / ((2 * far) * (2 * far) - (2 * near) * (2 * near)) as f64;
                let score = (outer - inside) / median;
                if best.is_none_or(|(s, ..)| score > s) {
                    best = Some((score, cx, cy, r));
                }
            }
        }
    }
    let (score, cx, cy, r) = best?;
    let inner = (r * 7).div_ceil(10);
    let inside = box_mean(&mean_i, cx - inner, cy - inner, cx + inner, cy + inner);
    let flicker = box_mean(&peak_i, cx - inner, cy - inner, cx + inner, cy + inner) / inside.max(1e-9);
    if score < 0.3 || flicker < 1.5 {
        return None;
    }
    let (x, y, side) = ((cx - r) * f, (cy - r) * f, (2 * r) * f);
    Some(Rect { x: x as u32, y: y as u32, w: side.min(w - x) as u32, h: side.min(h - y) as u32 })
}

/// Intersection over union of two boxes.
pub fn iou(a: Rect, b: Rect) -> f64 {
    let ix = (a.x + a.w).min(b.x + b.w).saturating_sub(a.x.max(b.x));
    let iy = (a.y + a.h).min(b.y + b.h).saturating_sub(a.y.max(b.y));
    let inter = f64::from(ix) * f64::from(iy);
    inter / (f64::from(a.w) * f64::from(a.h) + f64::from(b.w) * f64::from(b.h) - inter)
}
