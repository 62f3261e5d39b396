//! Probe images: from a frame or a picture to the solver's probe vectors, and synthetic probes.
//!
//! A probe is the ball's bounding box resampled by area averaging to a 64 × 64 grid
//! ([`crate::base::PROBE_RES`]) and masked to the inscribed disc (pixel centres within
//! [`MASK_RADIUS`] grid units of the centre; the outermost ring mixes ball and background and is
//! dropped). Values are linear radiance relative to sensor white.
//!
//! Synthetic probes ([`ball`]) render the probe material ([`brdf::Material::SNOOKER_BALL`]) under
//! distant radiance sampled on a [`directions::DirectionSet`], from a light lobe or an environment
//! map ([`envmap`]). Directions are in camera space: +X right, +Y up, +Z towards the camera.

pub mod ball;
mod ball_preset;
pub mod bracket;
pub mod brdf;
pub mod calibrate;
mod calibration;
pub mod directions;
pub mod envmap;
pub mod geometry;
pub mod learnt;
pub mod light_estimate;
pub mod locate;
pub mod model;
mod nnls;
pub mod outline;

use crate::base::{BadRect, LinearImage, Rect};
use crate::base::{PROBE_LEN, PROBE_RES};

/// Radius of the probe mask in grid units (the grid is 64 wide, so the full disc is 32).
pub const MASK_RADIUS: f64 = 31.0;
/// Smallest probe box side in source pixels: below it the 64 × 64 grid would be mostly upsampled.
pub const MIN_BOX_SIDE: u32 = 16;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProbeError {
    #[error("probe box {bx} lies outside the {width}x{height} frame; give X,Y,SIZE inside it")]
    OutsideFrame { bx: Rect, width: u32, height: u32 },
    #[error("probe box {bx} is smaller than {MIN_BOX_SIDE}x{MIN_BOX_SIDE} pixels; frame the ball larger")]
    TooSmall { bx: Rect },
    #[error(transparent)]
    BadBox(#[from] BadRect),
    #[error("target box {bx} lies outside the {width}x{height} frame or is empty; give X,Y,SIZE inside it")]
    TargetOutside { bx: Rect, width: u32, height: u32 },
}

/// Checks that `bx`, as the probe box, lies in a `width × height` frame and is large enough.
pub fn check_probe_box(bx: Rect, width: u32, height: u32) -> Result<(), ProbeError> {
    if !bx.inside(width, height) {
        return Err(ProbeError::OutsideFrame { bx, width, height });
    }
    if bx.w < MIN_BOX_SIDE || bx.h < MIN_BOX_SIDE {
        return Err(ProbeError::TooSmall { bx });
    }
    Ok(())
}

/// Checks that `bx`, as the relit region, lies in a `width × height` frame and is not empty.
pub fn check_target_box(bx: Rect, width: u32, height: u32) -> Result<(), ProbeError> {
    if !bx.inside(width, height) || bx.w == 0 || bx.h == 0 {
        return Err(ProbeError::TargetOutside { bx, width, height });
    }
    Ok(())
}

/// Whether grid pixel (x, y) lies in the probe mask.
pub fn in_mask(x: usize, y: usize) -> bool {
    let c = PROBE_RES as f64 / 2.0;
    let (dx, dy) = (x as f64 + 0.5 - c, y as f64 + 0.5 - c);
    dx * dx + dy * dy <= MASK_RADIUS * MASK_RADIUS
}

/// Grid indices (y · 64 + x) inside the mask, in raster order.
pub fn mask_indices() -> Vec<usize> {
    (0..PROBE_RES * PROBE_RES).filter(|&i| in_mask(i % PROBE_RES, i / PROBE_RES)).collect()
}

/// Area-resamples the box of `frame` to the 64 × 64 × 3 grid and zeroes what lies outside the mask.
pub fn extract(frame: &LinearImage, bx: Rect) -> Result<Vec<f32>, ProbeError> {
    check_probe_box(bx, frame.width, frame.height)?;
    Ok(resample(
        frame,
        &area_weights(f64::from(bx.x), f64::from(bx.w), frame.width),
        &area_weights(f64::from(bx.y), f64::from(bx.h), frame.height),
    ))
}

/// Area-resamples the square around a sub-pixel circle (the ball's fitted outline) to the grid.
#[cfg(test)]
pub fn extract_circle(frame: &LinearImage, circle: &geometry::Circle) -> Result<Vec<f32>, ProbeError> {
    let bx = circle.bounding_box(frame.width, frame.height);
    if !circle.inside(frame.width, frame.height) {
        return Err(ProbeError::OutsideFrame { bx, width: frame.width, height: frame.height });
    }
    if 2.0 * circle.r < f64::from(MIN_BOX_SIDE) {
        return Err(ProbeError::TooSmall { bx });
    }
    let (x0, y0, side) = (circle.cx - circle.r, circle.cy - circle.r, 2.0 * circle.r);
    Ok(resample(frame, &area_weights(x0, side, frame.width), &area_weights(y0, side, frame.height)))
}

fn resample(frame: &LinearImage, cols: &[Vec<(u32, f64)>], rows: &[Vec<(u32, f64)>]) -> Vec<f32> {
    let mut grid = vec![0.0f32; PROBE_LEN];
    for (gy, row_w) in rows.iter().enumerate() {
        for (gx, col_w) in cols.iter().enumerate() {
            if !in_mask(gx, gy) {
                continue;
            }
            let mut acc = [0.0f64; 3];
            for &(sy, wy) in row_w {
                for &(sx, wx) in col_w {
                    let p = frame.pixel(sx, sy);
                    for c in 0..3 {
                        acc[c] += wy * wx * f64::from(p[c]);
                    }
                }
            }
            let i = (gy * PROBE_RES + gx) * 3;
            for c in 0..3 {
                grid[i + c] = acc[c] as f32;
            }
        }
    }
    grid
}

/// Extracts a probe from an image of the probe alone: its whole extent is the ball's bounding box.
pub fn extract_whole(img: &LinearImage) -> Result<Vec<f32>, ProbeError> {
    extract(img, Rect { x: 0, y: 0, w: img.width, h: img.height })
}

/// For each of the 64 output cells of the span `[start, start + len)` (continuous pixel
/// coordinates, inside `[0, limit]`), the source pixels it covers and their weights (summing to 1).
pub(crate) fn area_weights(start: f64, len: f64, limit: u32) -> Vec<Vec<(u32, f64)>> {
    let scale = len / PROBE_RES as f64;
    (0..PROBE_RES)
        .map(|g| {
            let (a, b) = (start + g as f64 * scale, start + (g + 1) as f64 * scale);
            let mut w = Vec::new();
            let mut s = a.floor().max(0.0) as u32;
            while f64::from(s) < b && s < limit {
                let cover = (f64::from(s + 1)).min(b) - f64::from(s).max(a);
                if cover > 0.0 {
                    w.push((s, cover / scale));
                }
                s += 1;
            }
            w
        })
        .collect()
}

/// The masked values of channel `c` of a grid, as the solver's probe vector (m values).
pub fn channel_vector(grid: &[f32], mask: &[usize], c: usize) -> Vec<f64> {
    mask.iter().map(|&i| f64::from(grid[i * 3 + c])).collect()
}

/// Writes a grid as an image (for looking at probes).
pub fn grid_image(grid: &[f32]) -> LinearImage {
    LinearImage { width: PROBE_RES as u32, height: PROBE_RES as u32, data: grid.to_vec() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_resampling_preserves_the_mean_and_constants() {
        // A 100 × 100 constant frame stays constant inside the mask; a ramp keeps its mean.
        let mut frame = LinearImage::new(130, 110);
        for y in 0..110 {
            for x in 0..130 {
                frame.set(x, y, [0.25, x as f32 / 130.0, 0.5]);
            }
        }
        let bx = Rect { x: 10, y: 5, w: 100, h: 100 };
        let grid = extract(&frame, bx).unwrap();
        let mask = mask_indices();
        for &i in &mask {
            assert!((grid[i * 3] - 0.25).abs() < 1e-6);
        }
        // Full-grid mean of the ramp (mask off) equals the box mean: check on one row.
        let row: f64 = (0..PROBE_RES)
            .map(|gx| area_weights(10.0, 100.0, 130)[gx].iter().map(|&(s, w)| w * f64::from(s)).sum::<f64>())
            .sum::<f64>()
            / 64.0;
        let want: f64 = (10..110).map(f64::from).sum::<f64>() / 100.0;
        assert!((row - want).abs() < 1e-9);
        // Outside the mask everything is zero.
        assert_eq!(grid[0], 0.0);
        assert!(mask.len() > 2900 && mask.len() < 3217, "{}", mask.len());
    }

    #[test]
    fn boxes_are_validated_and_parsed() {
        let frame = LinearImage::new(100, 80);
        let out = Rect { x: 90, y: 0, w: 20, h: 20 };
        assert_eq!(extract(&frame, out), Err(ProbeError::OutsideFrame { bx: out, width: 100, height: 80 }));
        let small = Rect { x: 0, y: 0, w: 8, h: 8 };
        assert_eq!(extract(&frame, small), Err(ProbeError::TooSmall { bx: small }));
        assert_eq!("1,2,30,40".parse::<Rect>(), Ok(Rect { x: 1, y: 2, w: 30, h: 40 }));
        assert!("1,2,30".parse::<Rect>().is_err());
        assert!("1,2,0,4".parse::<Rect>().is_err());
        assert!("a,b,c,d".parse::<Rect>().is_err());
    }

    #[test]
    fn a_circle_on_whole_pixels_crops_like_its_box() {
        let mut frame = LinearImage::new(90, 70);
        frame.data.iter_mut().enumerate().for_each(|(i, x)| *x = ((i * 37) % 101) as f32 / 100.0);
        let bx = Rect { x: 7, y: 3, w: 64, h: 64 };
        let a = extract(&frame, bx).unwrap();
        let b = extract_circle(&frame, &geometry::Circle::inscribed(bx)).unwrap();
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6));
        let off = geometry::Circle { cx: 80.0, cy: 30.0, r: 20.0 };
        assert!(matches!(extract_circle(&frame, &off), Err(ProbeError::OutsideFrame { .. })));
    }
}
