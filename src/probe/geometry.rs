//! Where the ball is and how the camera sees it.
//!
//! * [`Circle`]: the ball's outline in frame pixels, sub-pixel (pixel centres at `x + 0.5`).
//!   [`super::outline`] fits it (and the [`Cone`] of the sphere) from the captures.
//! * [`BallView`]: for each cell of the 64 × 64 probe grid, `SUB × SUB` sample points with their
//!   surface normal `n` and the unit vector `v` towards the camera, in camera space (+X right,
//!   +Y up, +Z towards the camera). With a known focal length `f` (pixels, principal point at the
//!   frame centre) each sample's ray `d ∝ (x − W/2, H/2 − y, −f)` is intersected with the sphere
//!   of the fitted cone (axis `c`, angular radius `α`), or without one the sphere that subtends
//!   the fitted circle: `c` the bisector of the rays to the outline's two radial extremes (an
//!   off-axis sphere images as an ellipse whose centre lies outwards of the sphere's), `α` the
//!   mean of the radial and tangential half-angles. Its distance is `1/sin α` for a unit radius,
//!   so `n = t d − C`, `v = −d`. Without a focal length the view is orthographic along −Z:
//!   `n = (u, w, √(1 − u² − w²))`, `v = +Z`. Samples whose ray misses the ball carry no normal.

use crate::base::Rect;
use crate::base::Vec3;
use crate::base::PROBE_RES;

/// Sample points per grid cell along each axis (the probe grid is an area average).
pub const SUB: usize = 2;

/// The ball's outline in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Circle {
    pub cx: f64,
    pub cy: f64,
    pub r: f64,
}

impl Circle {
    /// The circle inscribed in a box.
    pub fn inscribed(b: Rect) -> Self {
        let side = f64::from(b.w.min(b.h));
        Circle { cx: f64::from(b.x) + f64::from(b.w) / 2.0, cy: f64::from(b.y) + f64::from(b.h) / 2.0, r: side / 2.0 }
    }

    /// The integer box that holds the circle (rounded outwards), clipped to the frame.
    #[cfg(test)]
    pub fn bounding_box(&self, width: u32, height: u32) -> Rect {
        let x0 = (self.cx - self.r).floor().max(0.0) as u32;
        let y0 = (self.cy - self.r).floor().max(0.0) as u32;
        let x1 = ((self.cx + self.r).ceil() as u32).min(width);
        let y1 = ((self.cy + self.r).ceil() as u32).min(height);
        Rect { x: x0, y: y0, w: x1.saturating_sub(x0).max(1), h: y1.saturating_sub(y0).max(1) }
    }

    /// The square of whole pixels nearest the circle's (side `⌈2r⌉`, centred), if it lies in a
    /// `width × height` frame.
    pub fn square_box(&self, width: u32, height: u32) -> Option<Rect> {
        let side = (2.0 * self.r).ceil();
        let (x, y) = ((self.cx - side / 2.0).round(), (self.cy - side / 2.0).round());
        let fits = x >= 0.0 && y >= 0.0 && x + side <= f64::from(width) && y + side <= f64::from(height);
        (self.r > 0.0 && fits).then_some(Rect { x: x as u32, y: y as u32, w: side as u32, h: side as u32 })
    }

    /// Whether the circle's square lies inside a `width × height` frame.
    pub fn inside(&self, width: u32, height: u32) -> bool {
        self.r > 0.0
            && self.cx - self.r >= 0.0
            && self.cy - self.r >= 0.0
            && self.cx + self.r <= f64::from(width)
            && self.cy + self.r <= f64::from(height)
    }

    /// Intersection over union of the two circles' squares.
    #[cfg(test)]
    pub fn iou(&self, other: &Circle) -> f64 {
        let span =
            |a: &Circle, b: &Circle, ca: f64, cb: f64| ((ca + a.r).min(cb + b.r) - (ca - a.r).max(cb - b.r)).max(0.0);
        let inter = span(self, other, self.cx, other.cx) * span(self, other, self.cy, other.cy);
        inter / (4.0 * self.r * self.r + 4.0 * other.r * other.r - inter)
    }
}

/// The camera model behind a frame: its size and, if known, the focal length in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    pub focal_px: Option<f64>,
}

impl CameraModel {
    /// The unit ray through frame point (x, y) (continuous pixel coordinates).
    pub(crate) fn ray(&self, f: f64, x: f64, y: f64) -> Vec3 {
        Vec3::new(x - f64::from(self.width) / 2.0, f64::from(self.height) / 2.0 - y, -f).normalize()
    }
}

/// One sample point on the ball: normal and direction to the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub n: Vec3,
    pub v: Vec3,
}

/// Sample points and how each grid cell averages them.
///
/// A view of a frame samples the ball at the centres of the frame pixels under the crop and gives
/// each cell the same area weights as the probe crop ([`super::extract`] of the square the circle is inscribed in), so a rendered
/// probe is sampled exactly as a captured one (a sharp highlight falls on the same pixels). The
/// view of a probe picture ([`BallView::orthographic`]) samples each cell `SUB × SUB` times.
#[derive(Debug, Clone, PartialEq)]
pub struct BallView {
    /// `None` where the ray misses the ball.
    pub samples: Vec<Option<Sample>>,
    /// Per grid cell (row-major), the samples it averages and their weights (summing to 1).
    pub cells: Vec<Vec<(u32, f32)>>,
    /// The direction from the ball towards the camera at its centre (+Z when orthographic).
    pub axis: Vec3,
}

impl BallView {
    /// The view of a ball whose outline is `circle`; with a focal length, the sphere is derived
    /// from the circle (see [`BallView::with_cone`] for the exact one).
    #[cfg(test)]
    pub fn new(circle: &Circle, camera: &CameraModel) -> Self {
        Self::with_outline(circle, camera, circle, None)
    }

    /// The view of the sphere `cone` (fitted to the outline's edge rays), cropped by `circle`.
    #[cfg(test)]
    pub fn with_cone(circle: &Circle, camera: &CameraModel, cone: &Cone) -> Self {
        Self::with_outline(circle, camera, circle, Some(cone))
    }

    /// The ball whose outline is `outline` (and, with a focal length, whose sphere is `cone`
    /// when given), sampled through the probe crop `crop` (which may hold some background).
    pub fn with_outline(crop: &Circle, camera: &CameraModel, outline: &Circle, cone: Option<&Cone>) -> Self {
        Self::build(crop, camera, cone, outline)
    }

    fn build(crop: &Circle, camera: &CameraModel, cone: Option<&Cone>, circle: &Circle) -> Self {
        let cells = PROBE_RES * PROBE_RES;
        let sphere = camera.focal_px.filter(|f| f.is_finite() && *f > 0.0).map(|f| {
            if let Some(cone) = cone {
                let dist = 1.0 / cone.alpha.sin().max(1e-9);
                let c = cone.axis;
                return (f, c * dist, dist);
            }
            // An off-axis sphere images as an ellipse elongated along the radial direction, with
            // its centre pushed outwards: the sphere's centre is on the bisector of the rays to
            // the two radial extremes, and its angular radius the mean of the radial and the
            // tangential half-angles.
            let (ox, oy) = (circle.cx - f64::from(camera.width) / 2.0, circle.cy - f64::from(camera.height) / 2.0);
            let len = ox.hypot(oy);
            let (rx, ry) = if len > 1e-9 { (ox / len, oy / len) } else { (1.0, 0.0) };
            let at =
                |t: f64, ux: f64, uy: f64| camera.ray(f, circle.cx + t * circle.r * ux, circle.cy + t * circle.r * uy);
            let (d1, d2) = (at(-1.0, rx, ry), at(1.0, rx, ry));
            let (d3, d4) = (at(-1.0, -ry, rx), at(1.0, -ry, rx));
            let c = (d1 + d2).normalize();
            let half = |a: Vec3, b: Vec3| a.dot(&b).clamp(-1.0, 1.0).acos() / 2.0;
            let alpha = (half(d1, d2) + half(d3, d4)) / 2.0;
            let dist = 1.0 / alpha.sin().max(1e-9);
            (f, c * dist, dist)
        });
        let sample = |x: f64, y: f64| match sphere {
            Some((f, centre, dist)) => {
                let d = camera.ray(f, x, y);
                let b = d.dot(&centre);
                let disc = b * b - (dist * dist - 1.0);
                (disc >= 0.0).then(|| {
                    let t = b - disc.sqrt();
                    let n = (t * d - centre).normalize();
                    Sample { n, v: -d }
                })
            }
            None => {
                let u = (x - circle.cx) / circle.r;
                let w = (circle.cy - y) / circle.r;
                let z2 = 1.0 - u * u - w * w;
                (z2 >= 0.0).then(|| Sample { n: Vec3::new(u, w, z2.sqrt()), v: Vec3::new(0.0, 0.0, 1.0) })
            }
        };
        let axis = sphere.map_or(Vec3::z(), |(_, c, _)| -c.normalize());
        let (x0, y0, side) = (crop.cx - crop.r, crop.cy - crop.r, 2.0 * crop.r);
        let cols = super::area_weights(x0, side, camera.width);
        let rows = super::area_weights(y0, side, camera.height);
        let px0 = cols.iter().flatten().map(|w| w.0).min().unwrap_or(0);
        let py0 = rows.iter().flatten().map(|w| w.0).min().unwrap_or(0);
        let pw = cols.iter().flatten().map(|w| w.0).max().map_or(0, |m| m + 1 - px0);
        let ph = rows.iter().flatten().map(|w| w.0).max().map_or(0, |m| m + 1 - py0);
        let samples: Vec<Option<Sample>> =
            (0..pw * ph).map(|i| sample(f64::from(px0 + i % pw) + 0.5, f64::from(py0 + i / pw) + 0.5)).collect();
        let mut cell_weights = Vec::with_capacity(cells);
        for row in &rows {
            for col in &cols {
                let mut c = Vec::with_capacity(row.len() * col.len());
                for &(sy, wy) in row {
                    for &(sx, wx) in col {
                        c.push(((sy - py0) * pw + (sx - px0), (wy * wx) as f32));
                    }
                }
                cell_weights.push(c);
            }
        }
        BallView { samples, cells: cell_weights, axis }
    }

    /// The orthographic view of a ball filling the grid (what a probe picture shows), each cell
    /// sampled `SUB × SUB` times.
    pub fn orthographic() -> Self {
        let c = PROBE_RES as f64 / 2.0;
        let step = 1.0;
        let mut samples = Vec::with_capacity(PROBE_RES * PROBE_RES * SUB * SUB);
        let mut cells = Vec::with_capacity(PROBE_RES * PROBE_RES);
        for gy in 0..PROBE_RES {
            for gx in 0..PROBE_RES {
                let mut cell = Vec::with_capacity(SUB * SUB);
                for sy in 0..SUB {
                    for sx in 0..SUB {
                        let u = ((gx as f64 + (sx as f64 + 0.5) / SUB as f64) * step - c) / c;
                        let w = (c - (gy as f64 + (sy as f64 + 0.5) / SUB as f64) * step) / c;
                        let z2 = 1.0 - u * u - w * w;
                        cell.push((samples.len() as u32, 1.0 / (SUB * SUB) as f32));
                        samples.push(
                            (z2 >= 0.0).then(|| Sample { n: Vec3::new(u, w, z2.sqrt()), v: Vec3::new(0.0, 0.0, 1.0) }),
                        );
                    }
                }
                cells.push(cell);
            }
        }
        BallView { samples, cells, axis: Vec3::new(0.0, 0.0, 1.0) }
    }

    /// The samples of grid cell `cell` (y · 64 + x) and their weights.
    pub fn cell(&self, cell: usize) -> impl Iterator<Item = (Option<&Sample>, f64)> + '_ {
        self.cells[cell].iter().map(|&(i, w)| (self.samples[i as usize].as_ref(), f64::from(w)))
    }
}

/// The sphere as a cone of rays from the camera: `axis` towards its centre, `alpha` its angular
/// radius. Exact under perspective, where the outline is an ellipse and no circle fits it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Cone {
    pub axis: Vec3,
    pub alpha: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perspective_views_agree_with_orthographic_on_axis_and_tilt_off_axis() {
        let cam = CameraModel { width: 1000, height: 800, focal_px: Some(1e6) };
        let far = BallView::new(&Circle { cx: 500.0, cy: 400.0, r: 30.0 }, &cam);
        let ortho = BallView::new(&Circle { cx: 500.0, cy: 400.0, r: 30.0 }, &CameraModel { focal_px: None, ..cam });
        for (a, b) in far.samples.iter().zip(&ortho.samples) {
            if let (Some(a), Some(b)) = (a, b) {
                assert!(a.n.dot(&b.n) > 0.999, "{a:?} {b:?}");
            }
        }
        // Every cell's weights sum to one, as the crop's do.
        for c in 0..PROBE_RES * PROBE_RES {
            let total: f64 = far.cell(c).map(|(_, w)| w).sum();
            assert!((total - 1.0).abs() < 1e-5, "cell {c}: {total}");
        }
        // Off axis the ball is seen from the side: its centre normal points at the camera.
        let cam = CameraModel { focal_px: Some(800.0), ..cam };
        let side = BallView::new(&Circle { cx: 900.0, cy: 400.0, r: 30.0 }, &cam);
        assert!(side.axis[0] < -0.4, "{:?}", side.axis);
        let centre = *side.cell(32 * PROBE_RES + 32).next().unwrap().0.unwrap();
        assert!(centre.n.dot(&centre.v) > 0.99);
        for s in side.samples.iter().flatten() {
            assert!((s.n.dot(&s.n) - 1.0).abs() < 1e-9 && s.n.dot(&s.v) >= -1e-9);
        }
    }
}
