//! The ball's outline from the captures, as RTI tools fit the sphere outline.
//!
//! * [`fit_outline`] / [`Window`]: the mean (and the spread) of the frames around the ball, edge
//!   points along 180 rays from the centre (the first strong radial derivative of the outline's
//!   sign, refined by a parabola; `edges`), then an algebraic circle fit
//!   `x² + y² + Dx + Ey + F = 0` with points beyond 2.5 median deviations dropped until none
//!   are. The sign is the one that dominates over all rays, or each ray's own where that finds
//!   no outline (a matte ball brighter than the backdrop and darker than the table). Then each
//!   ray takes the edge nearest the circle, in narrowing bands: where the ball's edge is faint
//!   (a black ball against a checkered table's dark squares), the first strong edge was the
//!   table's.
//! * [`fit_cone`]: under perspective an off-axis ball images as an ellipse, and no circle fits
//!   it; the cone of rays tangent to the sphere does, exactly.
//! * [`sphere_of`]: the ball rests on something. Where it meets its support, the contact shadow
//!   continues the ball's dark limb, and the edge found there lies outside the true outline (by
//!   1–2 px on the still-life scene, which moves the fitted sphere by a pixel and its rendered
//!   probe by 4 %). Each 90° arc is tested against the model fitted to the other points: the arc
//!   whose points sit, on average, furthest outside it is dropped when that mean exceeds
//!   [`CONTACT_PX`], grown by the neighbouring 15° sectors that lie more than half that outside,
//!   and the model is fitted again. The test needs an exact model (the cone
//!   with a focal length, the circle for an orthographic view): against a circle, an ellipse's
//!   ends would look like contacts.

use super::geometry::{CameraModel, Circle, Cone};
use crate::base::{LinearImage, Vec3};
use nalgebra::Matrix3;

mod edges;
use edges::{edge_points, snapped_points, Polarity, SNAP_WINDOWS_PX};

/// How far (pixels, mean over a 90° arc) an arc of the outline must lie outside the model fitted
/// to the rest to be taken for the ball's contact with its support and dropped.
pub const CONTACT_PX: f64 = 0.5;

/// The sphere behind an outline, without the arc where the ball meets its support: its circle
/// (refitted on the points kept) and, with a focal length, its cone.
pub fn sphere_of(outline: &Outline, camera: &CameraModel) -> (Circle, Option<Cone>) {
    let centre = (outline.circle.cx, outline.circle.cy);
    let kept = match camera.focal_px.filter(|f| f.is_finite() && *f > 0.0) {
        Some(f) => without_contact(
            &outline.points,
            centre,
            |p| fit_cone(p, camera),
            |cone, p| cone_outside(cone, camera, f, p),
        ),
        None => without_contact(&outline.points, centre, kasa, |c, &(x, y)| (x - c.cx).hypot(y - c.cy) - c.r),
    };
    let circle = kasa(&kept).unwrap_or(outline.circle);
    (circle, fit_cone(&kept, camera))
}

/// How far (pixels at the ball) the ray through `p` passes outside the cone.
fn cone_outside(cone: &Cone, camera: &CameraModel, f: f64, &(x, y): &(f64, f64)) -> f64 {
    let d = camera.ray(f, x, y);
    let angle = d.dot(&cone.axis).clamp(-1.0, 1.0).acos();
    (angle - cone.alpha) * f
}

/// `points` without the 90° arc (around `centre`) that lies furthest outside the model fitted
/// to the others, when that is more than [`CONTACT_PX`] on average; see the module docs.
fn without_contact<M>(
    points: &[(f64, f64)],
    centre: (f64, f64),
    fit: impl Fn(&[(f64, f64)]) -> Option<M>,
    outside: impl Fn(&M, &(f64, f64)) -> f64,
) -> Vec<(f64, f64)> {
    const SECTORS: usize = 24;
    const ARC: usize = 6;
    let sector = |&(x, y): &(f64, f64)| {
        let a = (y - centre.1).atan2(x - centre.0).rem_euclid(std::f64::consts::TAU);
        ((a / std::f64::consts::TAU * SECTORS as f64) as usize).min(SECTORS - 1)
    };
    let sectors: Vec<usize> = points.iter().map(sector).collect();
    // The arc of `len` sectors from `start`, wrapping round.
    let in_arc = |s: usize, start: usize, len: usize| (s + SECTORS - start) % SECTORS < len;
    // The model fitted outside the arc and the arc's mean outward distance from it; `None`
    // unless the rest still holds most of the outline and the arc enough points to average.
    let test = |start: usize, len: usize| -> Option<(f64, M)> {
        let (arc, rest): (Vec<_>, Vec<_>) = points.iter().zip(&sectors).partition(|(_, &s)| in_arc(s, start, len));
        if arc.len() < 8 || rest.len() * 10 < points.len() * 6 {
            return None;
        }
        let rest: Vec<(f64, f64)> = rest.into_iter().map(|(p, _)| *p).collect();
        let model = fit(&rest)?;
        let mean = arc.iter().map(|(p, _)| outside(&model, p)).sum::<f64>() / arc.len() as f64;
        Some((mean, model))
    };
    let worst = (0..SECTORS)
        .filter_map(|start| test(start, ARC).map(|(mean, _)| (mean, start)))
        .max_by(|a, b| a.0.total_cmp(&b.0));
    let Some((mean, mut start)) = worst else { return points.to_vec() };
    if mean <= CONTACT_PX {
        return points.to_vec();
    }
    // The contact's ends need not fall on sector boundaries: the arc grows by a neighbouring
    // sector whose points lie more than half the threshold outside the fit to the others.
    let mut len = ARC;
    while len + 1 < SECTORS / 2 {
        let Some((_, model)) = test(start, len) else { break };
        let mean_of = |s: usize| {
            let d: Vec<f64> =
                points.iter().zip(&sectors).filter(|(_, &t)| t == s).map(|(p, _)| outside(&model, p)).collect();
            if d.is_empty() {
                f64::NEG_INFINITY
            } else {
                d.iter().sum::<f64>() / d.len() as f64
            }
        };
        let (before, after) = ((start + SECTORS - 1) % SECTORS, (start + len) % SECTORS);
        let (mb, ma) = (mean_of(before), mean_of(after));
        if mb.max(ma) <= CONTACT_PX / 2.0 {
            break;
        }
        if mb > ma {
            start = before;
        }
        len += 1;
    }
    points.iter().zip(&sectors).filter(|(_, &s)| !in_arc(s, start, len)).map(|(p, _)| *p).collect()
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
    let (mut a, mut b) = (Matrix3::zeros(), Vec3::zeros());
    for &(x, y) in points {
        let (x, y) = (x - mx, y - my);
        let row = Vec3::new(x, y, 1.0);
        a += row * row.transpose();
        b += row * -(x * x + y * y);
    }
    let s = solve3(&a, &b)?;
    let (cx, cy) = (-s[0] / 2.0, -s[1] / 2.0);
    let r2 = cx * cx + cy * cy - s[2];
    (r2 > 0.0).then(|| Circle { cx: cx + mx, cy: cy + my, r: r2.sqrt() })
}

/// Solves the 3 × 3 normal equations `a x = b`; `None` when `a` is singular to working
/// precision (`|det a| ≤ 1e-14 · max|a_ij|³`).
fn solve3(a: &Matrix3<f64>, b: &Vec3) -> Option<Vec3> {
    let d = a.determinant();
    if d.abs() <= 1e-14 * a.amax().powi(3) || !d.is_finite() {
        return None;
    }
    a.lu().solve(b)
}

/// An outline whose points scatter by more than this share of the radius is no outline.
const MAX_SCATTER: f64 = 0.05;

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

/// The cone through the outline's edge points: each edge ray `d_p` is tangent to the sphere, so
/// `d_p · axis = cos α`; with `w = axis / cos α` that is linear, `d_p · w = 1`, solved by least
/// squares (`axis = w/|w|`, `cos α = 1/|w|`).
pub fn fit_cone(points: &[(f64, f64)], camera: &CameraModel) -> Option<Cone> {
    let f = camera.focal_px.filter(|f| f.is_finite() && *f > 0.0)?;
    if points.len() < 12 {
        return None;
    }
    let (mut a, mut b) = (Matrix3::zeros(), Vec3::zeros());
    for &(x, y) in points {
        let d = camera.ray(f, x, y);
        a += d * d.transpose();
        b += d;
    }
    let w = solve3(&a, &b)?;
    let len = w.norm();
    (len > 1.0).then(|| Cone { axis: w.normalize(), alpha: (1.0 / len).acos() })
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

    /// The per-pixel mean and standard deviation of luminance over the frames added.
    pub fn statistics(&self) -> (Vec<f32>, Vec<f32>) {
        let nf = self.count.max(1) as f32;
        let mean: Vec<f32> = self.mean.iter().map(|m| m / nf).collect();
        let std = self.sq.iter().zip(&mean).map(|(s, m)| (s / nf - m * m).max(0.0).sqrt()).collect();
        (mean, std)
    }

    /// A window at (`x0`, `y0`) of `w` × `h` pixels with the given [`Window::statistics`].
    #[cfg(test)]
    pub fn from_statistics(x0: u32, y0: u32, w: usize, h: usize, mean: Vec<f32>, std: &[f32]) -> Option<Self> {
        (mean.len() == w * h && std.len() == w * h).then(|| {
            let sq = mean.iter().zip(std).map(|(m, s)| m * m + s * s).collect();
            Window { x0, y0, w, h, mean, sq, count: 1 }
        })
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
        let (mean, std) = self.statistics();
        let local = Circle { cx: rough.cx - f64::from(self.x0), cy: rough.cy - f64::from(self.y0), r: rough.r };
        let mut best: Option<(Outline, f64, &Vec<f32>, Polarity)> = None;
        let near_rough = |o: &Outline| {
            (o.circle.cx - local.cx).hypot(o.circle.cy - local.cy) < 0.3 * local.r
                && (o.circle.r / local.r - 1.0).abs() < 0.3
        };
        // Each ray's own sign only where one sign for the whole outline finds none: it also
        // takes a shading edge inside the ball for the outline on some rays.
        let candidates = [Polarity::Dominant, Polarity::PerRay].into_iter().flat_map(|p| [(&mean, p), (&std, p)]);
        for (stat, polarity) in candidates {
            if polarity == Polarity::PerRay && best.is_some() {
                break;
            }
            let mut c = local;
            let mut fit: Option<Outline> = None;
            for _ in 0..3 {
                let pts = edge_points(stat, self.w, self.h, &c, polarity);
                match robust_circle(&pts) {
                    // A refit must stay near the rough circle: it is a refinement, not a search.
                    Some(o) if near_rough(&o) => {
                        c = o.circle;
                        fit = Some(o);
                    }
                    _ => break,
                }
            }
            if let Some(o) = fit {
                let rel = o.rms / o.circle.r;
                if rel < MAX_SCATTER && best.as_ref().is_none_or(|(_, b, _, _)| rel < *b) {
                    best = Some((o, rel, stat, polarity));
                }
            }
        }
        let (mut found, _, stat, polarity) = best?;
        // Where the ball's own edge is faint (a black ball against a dark square of a checkered
        // table) the first strong edge along the ray is the table's, and the fit keeps only
        // the arc against the plain backdrop. Edges next to that arc's circle fill the rest in.
        for window in SNAP_WINDOWS_PX {
            let pts = snapped_points(stat, self.w, self.h, &found.circle, window, polarity);
            match robust_circle(&pts) {
                Some(o)
                    if near_rough(&o) && o.points.len() > found.points.len() && o.rms < MAX_SCATTER * o.circle.r =>
                {
                    found = o
                }
                _ => break,
            }
        }
        let rel = found.rms / found.circle.r;
        let Outline { circle: c, points: kept, .. } = found;
        let (ox, oy) = (f64::from(self.x0), f64::from(self.y0));
        (rel < MAX_SCATTER).then(|| Outline {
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
mod tests;
