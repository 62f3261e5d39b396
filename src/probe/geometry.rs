//! Where the ball is and how the camera sees it.
//!
//! * [`Circle`]: the ball's outline in frame pixels, sub-pixel (pixel centres at `x + 0.5`).
//! * [`fit_outline`]: refines a rough box to that circle from all captures, as RTI tools fit the
//!   sphere outline: the mean (and the spread) of the frames around the ball, edge points along
//!   180 rays from the centre (the largest radial derivative, refined by a parabola), then an
//!   algebraic circle fit `x² + y² + Dx + Ey + F = 0` with points beyond 2.5 median deviations
//!   dropped until none are.
//! * [`BallView`]: for each cell of the 64 × 64 probe grid, `SUB × SUB` sample points with their
//!   surface normal `n` and the unit vector `v` towards the camera, in camera space (+X right,
//!   +Y up, +Z towards the camera). With a known focal length `f` (pixels, principal point at the
//!   frame centre) each sample's ray `d ∝ (x − W/2, H/2 − y, −f)` is intersected with the sphere
//!   that subtends the fitted circle: centre direction `c` the bisector of the rays to the
//!   outline's two radial extremes (an off-axis sphere images as an ellipse whose centre lies
//!   outwards of the sphere's), angular radius `α` the mean of the radial and tangential
//!   half-angles, distance `1/sin α` for a unit radius, so `n = t d − C`, `v = −d`. Without one the view is orthographic along −Z:
//!   `n = (u, w, √(1 − u² − w²))`, `v = +Z`. Samples whose ray misses the ball carry no normal.

use super::brdf::{dot, normalize, Vec3};
use super::ProbeBox;
use crate::image_io::LinearImage;
use crate::solver::fixed::PROBE_RES;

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
    pub fn inscribed(b: ProbeBox) -> Self {
        let side = f64::from(b.w.min(b.h));
        Circle { cx: f64::from(b.x) + f64::from(b.w) / 2.0, cy: f64::from(b.y) + f64::from(b.h) / 2.0, r: side / 2.0 }
    }

    /// The integer box that holds the circle (rounded outwards), clipped to the frame.
    pub fn bounding_box(&self, width: u32, height: u32) -> ProbeBox {
        let x0 = (self.cx - self.r).floor().max(0.0) as u32;
        let y0 = (self.cy - self.r).floor().max(0.0) as u32;
        let x1 = ((self.cx + self.r).ceil() as u32).min(width);
        let y1 = ((self.cy + self.r).ceil() as u32).min(height);
        ProbeBox { x: x0, y: y0, w: x1.saturating_sub(x0).max(1), h: y1.saturating_sub(y0).max(1) }
    }

    /// The square of whole pixels nearest the circle's (side `⌈2r⌉`, centred), if it lies in a
    /// `width × height` frame.
    pub fn square_box(&self, width: u32, height: u32) -> Option<ProbeBox> {
        let side = (2.0 * self.r).ceil();
        let (x, y) = ((self.cx - side / 2.0).round(), (self.cy - side / 2.0).round());
        let fits = x >= 0.0 && y >= 0.0 && x + side <= f64::from(width) && y + side <= f64::from(height);
        (self.r > 0.0 && fits).then_some(ProbeBox { x: x as u32, y: y as u32, w: side as u32, h: side as u32 })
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
    fn ray(&self, f: f64, x: f64, y: f64) -> Vec3 {
        normalize([x - f64::from(self.width) / 2.0, f64::from(self.height) / 2.0 - y, -f])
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
/// each cell the same area weights as the probe crop ([`super::extract_circle`]), so a rendered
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
    pub fn new(circle: &Circle, camera: &CameraModel) -> Self {
        Self::with_outline(circle, camera, circle, None)
    }

    /// The view of the sphere `cone` (fitted to the outline's edge rays), cropped by `circle`.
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
                return (f, [c[0] * dist, c[1] * dist, c[2] * dist], dist);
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
            let c = normalize([d1[0] + d2[0], d1[1] + d2[1], d1[2] + d2[2]]);
            let half = |a: Vec3, b: Vec3| dot(a, b).clamp(-1.0, 1.0).acos() / 2.0;
            let alpha = (half(d1, d2) + half(d3, d4)) / 2.0;
            let dist = 1.0 / alpha.sin().max(1e-9);
            (f, [c[0] * dist, c[1] * dist, c[2] * dist], dist)
        });
        let sample = |x: f64, y: f64| match sphere {
            Some((f, centre, dist)) => {
                let d = camera.ray(f, x, y);
                let b = dot(d, centre);
                let disc = b * b - (dist * dist - 1.0);
                (disc >= 0.0).then(|| {
                    let t = b - disc.sqrt();
                    let n = normalize([t * d[0] - centre[0], t * d[1] - centre[1], t * d[2] - centre[2]]);
                    Sample { n, v: [-d[0], -d[1], -d[2]] }
                })
            }
            None => {
                let u = (x - circle.cx) / circle.r;
                let w = (circle.cy - y) / circle.r;
                let z2 = 1.0 - u * u - w * w;
                (z2 >= 0.0).then(|| Sample { n: [u, w, z2.sqrt()], v: [0.0, 0.0, 1.0] })
            }
        };
        let axis = sphere.map_or([0.0, 0.0, 1.0], |(_, c, _)| normalize([-c[0], -c[1], -c[2]]));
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
                        samples.push((z2 >= 0.0).then(|| Sample { n: [u, w, z2.sqrt()], v: [0.0, 0.0, 1.0] }));
                    }
                }
                cells.push(cell);
            }
        }
        BallView { samples, cells, axis: [0.0, 0.0, 1.0] }
    }

    /// The samples of grid cell `cell` (y · 64 + x) and their weights.
    pub fn cell(&self, cell: usize) -> impl Iterator<Item = (Option<&Sample>, f64)> + '_ {
        self.cells[cell].iter().map(|&(i, w)| (self.samples[i as usize].as_ref(), f64::from(w)))
    }
}
/// Bilinear luminance look-up in a w × h buffer, clamped at the border.
fn bilinear(v: &[f32], w: usize, h: usize, x: f64, y: f64) -> f64 {
    let x = (x - 0.5).clamp(0.0, (w - 1) as f64);
    let y = (y - 0.5).clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize| f64::from(v[yy * w + xx]);
    (1.0 - fy) * ((1.0 - fx) * at(x0, y0) + fx * at(x1, y0)) + fy * ((1.0 - fx) * at(x0, y1) + fx * at(x1, y1))
}

/// Algebraic circle fit through points; `None` when they are degenerate.
fn kasa(points: &[(f64, f64)]) -> Option<Circle> {
    if points.len() < 3 {
        return None;
    }
    // Least squares on D x + E y + F = −(x² + y²), in coordinates centred on the points' mean.
    let (mx, my) = (
        points.iter().map(|p| p.0).sum::<f64>() / points.len() as f64,
        points.iter().map(|p| p.1).sum::<f64>() / points.len() as f64,
    );
    let mut a = [[0.0f64; 3]; 3];
    let mut b = [0.0f64; 3];
    for &(x, y) in points {
        let (x, y) = (x - mx, y - my);
        let row = [x, y, 1.0];
        let rhs = -(x * x + y * y);
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] += row[i] * row[j];
            }
            b[i] += row[i] * rhs;
        }
    }
    let s = solve3(a, b)?;
    let (cx, cy) = (-s[0] / 2.0, -s[1] / 2.0);
    let r2 = cx * cx + cy * cy - s[2];
    (r2 > 0.0).then(|| Circle { cx: cx + mx, cy: cy + my, r: r2.sqrt() })
}

/// Solves a 3 × 3 system by Cramer's rule; `None` when singular.
fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    let scale = a.iter().flatten().map(|x| x.abs()).fold(0.0, f64::max).powi(3);
    if d.abs() <= 1e-14 * scale || !d.is_finite() {
        return None;
    }
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let mut m = a;
        for i in 0..3 {
            m[i][k] = b[i];
        }
        *o = det(m) / d;
    }
    Some(out)
}

/// Edge points of a statistic image around `c`: along each ray, the sub-pixel radius of the
/// first strong derivative of the dominant sign between 0.7 r and 1.3 r.
fn edge_points(v: &[f32], w: usize, h: usize, c: &Circle) -> Vec<(f64, f64)> {
    const RAYS: usize = 180;
    let steps = ((0.6 * c.r) / 0.25).ceil().max(8.0) as usize;
    let profiles: Vec<(f64, f64, Vec<f64>)> = (0..RAYS)
        .map(|i| {
            let a = i as f64 / RAYS as f64 * std::f64::consts::TAU;
            let (dx, dy) = (a.cos(), a.sin());
            let prof: Vec<f64> = (0..=steps)
                .map(|s| {
                    let rr = c.r * (0.7 + 0.6 * s as f64 / steps as f64);
                    bilinear(v, w, h, c.cx + rr * dx, c.cy + rr * dy)
                })
                .collect();
            (dx, dy, prof.windows(2).map(|p| p[1] - p[0]).collect())
        })
        .collect();
    // The ball is darker or brighter than its surroundings all round: the sign that carries the
    // larger summed extreme derivative is the outline's.
    let (mut pos, mut neg) = (0.0, 0.0);
    for (_, _, d) in &profiles {
        pos += d.iter().cloned().fold(0.0, f64::max);
        neg += d.iter().cloned().fold(0.0, f64::min).abs();
    }
    let sign = if pos >= neg { 1.0 } else { -1.0 };
    let dr = 0.6 * c.r / steps as f64;
    profiles
        .iter()
        .filter_map(|(dx, dy, d)| {
            let (_, peak) = d.iter().enumerate().map(|(k, &x)| (k, sign * x)).max_by(|a, b| a.1.total_cmp(&b.1))?;
            if peak <= 0.0 {
                return None;
            }
            // The first local maximum from the inside that reaches 40 % of the ray's largest: the
            // ball's own edge, not a stronger one further out (its contact shadow's on the table).
            let at = |k: usize| sign * d[k];
            let k = (0..d.len()).find(|&k| {
                at(k) >= 0.4 * peak && (k == 0 || at(k) >= at(k - 1)) && (k + 1 == d.len() || at(k) >= at(k + 1))
            })?;
            let best = at(k);
            let (l, r) =
                (if k > 0 { sign * d[k - 1] } else { best }, if k + 1 < d.len() { sign * d[k + 1] } else { best });
            let den = l - 2.0 * best + r;
            let off = if den < 0.0 { (0.5 * (l - r) / den).clamp(-0.5, 0.5) } else { 0.0 };
            // Derivative k sits between samples k and k + 1.
            let rr = c.r * 0.7 + (k as f64 + 0.5 + off) * dr;
            Some((c.cx + rr * dx, c.cy + rr * dy))
        })
        .collect()
}

/// Robust circle through edge points: fit, drop points beyond 2.5 median deviations (at least
/// 0.3 px), refit, until nothing more is dropped. Returns the circle, the RMS distance of the
/// points kept, and those points.
fn robust_circle(points: &[(f64, f64)]) -> Option<Outline> {
    let mut kept = points.to_vec();
    let mut circle = kasa(&kept)?;
    for _ in 0..8 {
        let dev: Vec<f64> =
            kept.iter().map(|&(x, y)| ((x - circle.cx).hypot(y - circle.cy) - circle.r).abs()).collect();
        let mut sorted = dev.clone();
        sorted.sort_by(f64::total_cmp);
        let limit = (2.5 * sorted[sorted.len() / 2]).max(0.3);
        let next: Vec<(f64, f64)> = kept.iter().zip(&dev).filter(|(_, &d)| d <= limit).map(|(p, _)| *p).collect();
        if next.len() < 60 || next.len() == kept.len() {
            break;
        }
        kept = next;
        circle = kasa(&kept)?;
    }
    let rms = (kept.iter().map(|&(x, y)| ((x - circle.cx).hypot(y - circle.cy) - circle.r).powi(2)).sum::<f64>()
        / kept.len() as f64)
        .sqrt();
    Some(Outline { circle, rms, points: kept })
}

/// A fitted outline: the circle, the RMS scatter of its edge points (pixels), the points.
#[derive(Debug, Clone, PartialEq)]
pub struct Outline {
    pub circle: Circle,
    pub rms: f64,
    pub points: Vec<(f64, f64)>,
}

/// The sphere as a cone of rays from the camera: `axis` towards its centre, `alpha` its angular
/// radius. Exact under perspective, where the outline is an ellipse and no circle fits it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Cone {
    pub axis: Vec3,
    pub alpha: f64,
}

/// The cone through the outline's edge points: each edge ray `d_p` is tangent to the sphere, so
/// `d_p · axis = cos α`; with `w = axis / cos α` that is linear, `d_p · w = 1`, solved by least
/// squares (`axis = w/|w|`, `cos α = 1/|w|`).
pub fn fit_cone(points: &[(f64, f64)], camera: &CameraModel) -> Option<Cone> {
    let f = camera.focal_px.filter(|f| f.is_finite() && *f > 0.0)?;
    if points.len() < 12 {
        return None;
    }
    let mut a = [[0.0f64; 3]; 3];
    let mut b = [0.0f64; 3];
    for &(x, y) in points {
        let d = camera.ray(f, x, y);
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] += d[i] * d[j];
            }
            b[i] += d[i];
        }
    }
    let w = solve3(a, b)?;
    let len = dot(w, w).sqrt();
    (len > 1.0).then(|| Cone { axis: normalize(w), alpha: (1.0 / len).acos() })
}

/// Statistics of the frames in a window: per-pixel mean and standard deviation of luminance.
pub struct Window {
    pub x0: u32,
    pub y0: u32,
    pub w: usize,
    pub h: usize,
    mean: Vec<f32>,
    sq: Vec<f32>,
    count: usize,
}

impl Window {
    /// A window around `rough` grown by half its size on each side, clipped to the frame.
    pub fn around(rough: &Circle, width: u32, height: u32) -> Self {
        let grow = 1.5 * rough.r;
        let x0 = (rough.cx - grow).floor().max(0.0) as u32;
        let y0 = (rough.cy - grow).floor().max(0.0) as u32;
        let x1 = ((rough.cx + grow).ceil().max(0.0) as u32).min(width);
        let y1 = ((rough.cy + grow).ceil().max(0.0) as u32).min(height);
        let (w, h) = (x1.saturating_sub(x0) as usize, y1.saturating_sub(y0) as usize);
        Window { x0, y0, w, h, mean: vec![0.0; w * h], sq: vec![0.0; w * h], count: 0 }
    }

    /// Adds one frame's window rows (`rgb` holds `h` rows of `w` pixels, RGB).
    pub fn add(&mut self, rgb: &[f32]) {
        for (i, p) in rgb.chunks_exact(3).take(self.w * self.h).enumerate() {
            let l = (p[0] + p[1] + p[2]) / 3.0;
            self.mean[i] += l;
            self.sq[i] += l * l;
        }
        self.count += 1;
    }

    /// Adds a whole frame.
    pub fn add_frame(&mut self, frame: &LinearImage) {
        let crop = frame.crop(self.x0, self.y0, self.w as u32, self.h as u32);
        self.add(&crop.data);
    }

    /// Refines `rough` to the ball's outline; `None` when no consistent outline is found (the
    /// caller keeps the rough circle then).
    pub fn fit(&self, rough: &Circle) -> Option<Outline> {
        if self.count == 0 || self.w < 8 || self.h < 8 {
            return None;
        }
        let nf = self.count as f32;
        let mean: Vec<f32> = self.mean.iter().map(|m| m / nf).collect();
        let std: Vec<f32> = self.sq.iter().zip(&mean).map(|(s, m)| (s / nf - m * m).max(0.0).sqrt()).collect();
        let local = Circle { cx: rough.cx - f64::from(self.x0), cy: rough.cy - f64::from(self.y0), r: rough.r };
        let mut best: Option<(Outline, f64)> = None;
        for stat in [&mean, &std] {
            let mut c = local;
            let mut fit: Option<Outline> = None;
            for _ in 0..3 {
                let pts = edge_points(stat, self.w, self.h, &c);
                match robust_circle(&pts) {
                    // A refit must stay near the rough circle: it is a refinement, not a search.
                    Some(o)
                        if (o.circle.cx - local.cx).hypot(o.circle.cy - local.cy) < 0.3 * local.r
                            && (o.circle.r / local.r - 1.0).abs() < 0.3 =>
                    {
                        c = o.circle;
                        fit = Some(o);
                    }
                    _ => break,
                }
            }
            if let Some(o) = fit {
                let rel = o.rms / o.circle.r;
                if best.as_ref().is_none_or(|(_, b)| rel < *b) {
                    best = Some((o, rel));
                }
            }
        }
        let (Outline { circle: c, points: kept, .. }, rel) = best?;
        let (ox, oy) = (f64::from(self.x0), f64::from(self.y0));
        // An outline whose points scatter by more than 5 % of the radius is no outline.
        (rel < 0.05).then(|| Outline {
            circle: Circle { cx: c.cx + ox, cy: c.cy + oy, r: c.r },
            rms: rel * c.r,
            points: kept.iter().map(|&(x, y)| (x + ox, y + oy)).collect(),
        })
    }
}

/// Refines a rough circle from frames (see the module docs).
pub fn fit_outline(frames: &[LinearImage], rough: &Circle) -> Option<Outline> {
    let first = frames.first()?;
    let mut win = Window::around(rough, first.width, first.height);
    for f in frames {
        win.add_frame(f);
    }
    win.fit(rough)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc_frames(c: Circle, w: u32, h: u32, count: usize) -> Vec<LinearImage> {
        // A dark disc on a bright, varying background, anti-aliased by 4 × 4 supersampling.
        (0..count)
            .map(|i| {
                let mut img = LinearImage::new(w, h);
                for y in 0..h {
                    for x in 0..w {
                        let mut cover = 0.0;
                        for s in 0..16 {
                            let px = f64::from(x) + (f64::from(s % 4) + 0.5) / 4.0;
                            let py = f64::from(y) + (f64::from(s / 4) + 0.5) / 4.0;
                            if (px - c.cx).hypot(py - c.cy) <= c.r {
                                cover += 1.0 / 16.0;
                            }
                        }
                        let bg = 0.5 + 0.3 * ((x as f64 * 0.1 + i as f64).sin());
                        let v = (1.0 - cover) * bg + cover * 0.03;
                        img.set(x, y, [v as f32; 3]);
                    }
                }
                img
            })
            .collect()
    }

    #[test]
    fn the_outline_is_found_to_a_tenth_of_a_pixel() {
        let truth = Circle { cx: 61.3, cy: 47.8, r: 21.7 };
        let frames = disc_frames(truth, 120, 100, 4);
        let rough = Circle { cx: 58.0, cy: 50.0, r: 19.0 };
        let Outline { circle: fit, rms, .. } = fit_outline(&frames, &rough).unwrap();
        assert!((fit.cx - truth.cx).abs() < 0.1 && (fit.cy - truth.cy).abs() < 0.1, "{fit:?}");
        assert!((fit.r - truth.r).abs() < 0.15, "{fit:?}");
        assert!(rms < 0.3, "{rms}");
        assert!(fit.iou(&truth) > 0.99);
    }

    #[test]
    fn the_cone_through_a_spheres_outline_is_the_sphere() {
        // Edge rays of a sphere seen off axis: the cone fit gives back its centre and radius.
        let cam = CameraModel { width: 640, height: 480, focal_px: Some(500.0) };
        let axis = normalize([0.35, -0.2, -1.0]);
        let alpha = 0.08f64;
        // An orthonormal frame (u, v) around the axis, by cross products.
        let cross =
            |a: Vec3, b: Vec3| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
        let u = normalize(cross(axis, [0.0, 1.0, 0.0]));
        let v = cross(axis, u);
        let points: Vec<(f64, f64)> = (0..90)
            .map(|i| {
                let t = i as f64 / 90.0 * std::f64::consts::TAU;
                let d: Vec3 =
                    [0, 1, 2].map(|k| alpha.cos() * axis[k] + alpha.sin() * (t.cos() * u[k] + t.sin() * v[k]));
                // Back to pixels: x − W/2 = f d_x / (−d_z), H/2 − y = f d_y / (−d_z).
                (320.0 + 500.0 * d[0] / -d[2], 240.0 - 500.0 * d[1] / -d[2])
            })
            .collect();
        let cone = fit_cone(&points, &cam).unwrap();
        assert!(dot(cone.axis, axis) > 1.0 - 1e-10, "{cone:?}");
        assert!((cone.alpha - alpha).abs() < 1e-9, "{cone:?}");
        assert_eq!(fit_cone(&points, &CameraModel { focal_px: None, ..cam }), None);
    }

    #[test]
    fn a_flat_window_has_no_outline() {
        let frames: Vec<LinearImage> = (0..3)
            .map(|_| {
                let mut f = LinearImage::new(80, 80);
                f.data.iter_mut().for_each(|x| *x = 0.4);
                f
            })
            .collect();
        assert_eq!(fit_outline(&frames, &Circle { cx: 40.0, cy: 40.0, r: 15.0 }), None);
    }

    #[test]
    fn perspective_views_agree_with_orthographic_on_axis_and_tilt_off_axis() {
        let cam = CameraModel { width: 1000, height: 800, focal_px: Some(1e6) };
        let far = BallView::new(&Circle { cx: 500.0, cy: 400.0, r: 30.0 }, &cam);
        let ortho = BallView::new(&Circle { cx: 500.0, cy: 400.0, r: 30.0 }, &CameraModel { focal_px: None, ..cam });
        for (a, b) in far.samples.iter().zip(&ortho.samples) {
            if let (Some(a), Some(b)) = (a, b) {
                assert!(dot(a.n, b.n) > 0.999, "{a:?} {b:?}");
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
        assert!(dot(centre.n, centre.v) > 0.99);
        for s in side.samples.iter().flatten() {
            assert!((dot(s.n, s.n) - 1.0).abs() < 1e-9 && dot(s.n, s.v) >= -1e-9);
        }
    }
}
