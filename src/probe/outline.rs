//! The ball's outline from the captures, as RTI tools fit the sphere outline.
//!
//! * [`fit_outline`] / [`Window`]: the mean (and the spread) of the frames around the ball, edge
//!   points along 180 rays from the centre (the largest radial derivative, refined by a
//!   parabola), then an algebraic circle fit `x² + y² + Dx + Ey + F = 0` with points beyond 2.5
//!   median deviations dropped until none are.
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
    use crate::base::Vec3;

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

    /// Outline points of the sphere seen as the cone (`axis`, `alpha`) by a 640 × 480 camera
    /// of focal length 500 px.
    fn cone_points(axis: Vec3, alpha: f64, count: usize) -> Vec<(f64, f64)> {
        // An orthonormal frame (u, v) around the axis, by cross products.
        let u = axis.cross(&Vec3::y()).normalize();
        let v = axis.cross(&u);
        (0..count)
            .map(|i| {
                let t = i as f64 / count as f64 * std::f64::consts::TAU;
                let d: Vec3 = alpha.cos() * axis + alpha.sin() * (t.cos() * u + t.sin() * v);
                // Back to pixels: x − W/2 = f d_x / (−d_z), H/2 − y = f d_y / (−d_z).
                (320.0 + 500.0 * d[0] / -d[2], 240.0 - 500.0 * d[1] / -d[2])
            })
            .collect()
    }

    const CAM: CameraModel = CameraModel { width: 640, height: 480, focal_px: Some(500.0) };

    #[test]
    fn the_cone_through_a_spheres_outline_is_the_sphere() {
        // Edge rays of a sphere seen off axis: the cone fit gives back its centre and radius.
        let axis = Vec3::new(0.35, -0.2, -1.0).normalize();
        let alpha = 0.08f64;
        let points = cone_points(axis, alpha, 90);
        let cone = fit_cone(&points, &CAM).unwrap();
        assert!(cone.axis.dot(&axis) > 1.0 - 1e-10, "{cone:?}");
        assert!((cone.alpha - alpha).abs() < 1e-9, "{cone:?}");
        assert_eq!(fit_cone(&points, &CameraModel { focal_px: None, ..CAM }), None);
    }

    /// The points pushed outwards (from their mean) by `push` pixels where they lie within 40°
    /// of straight down in the image, as a contact shadow pushes the edge found.
    fn with_contact(points: &[(f64, f64)], push: f64) -> Vec<(f64, f64)> {
        let n = points.len() as f64;
        let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
        points
            .iter()
            .map(|&(x, y)| {
                let (dx, dy) = (x - mx, y - my);
                let len = dx.hypot(dy);
                if dy / len > 40f64.to_radians().cos() {
                    (x + push * dx / len, y + push * dy / len)
                } else {
                    (x, y)
                }
            })
            .collect()
    }

    #[test]
    fn the_arc_where_the_ball_meets_its_support_is_left_out_of_the_sphere() {
        // Far off axis the outline is an ellipse whose long axis ends lie 2 px outside any
        // circle: the exact cone model keeps every point of a clean outline.
        let axis = Vec3::new(0.5, -0.3, -1.0).normalize();
        let alpha = 0.1f64;
        let clean = cone_points(axis, alpha, 180);
        let outline = |points: Vec<(f64, f64)>| {
            let circle = kasa(&points).unwrap();
            Outline { circle, rms: 0.0, points }
        };
        let (_, cone) = sphere_of(&outline(clean.clone()), &CAM);
        let cone = cone.unwrap();
        assert!(cone.axis.dot(&axis) > 1.0 - 1e-10 && (cone.alpha - alpha).abs() < 1e-9, "{cone:?}");
        // With the bottom 80° pushed out by 1.5 px the plain fit moves by about a pixel; the
        // sphere without the contact arc stays within a twentieth of one.
        let pushed = with_contact(&clean, 1.5);
        let angle_px = |c: &Cone| c.axis.dot(&axis).clamp(-1.0, 1.0).acos() * 500.0;
        let plain = fit_cone(&pushed, &CAM).unwrap();
        assert!(angle_px(&plain) > 0.4, "the contact moves the plain fit by {} px", angle_px(&plain));
        let (_, cone) = sphere_of(&outline(pushed), &CAM);
        let cone = cone.unwrap();
        assert!(angle_px(&cone) < 0.05, "{} px", angle_px(&cone));
        assert!((cone.alpha - alpha).abs() * 500.0 < 0.05, "{cone:?}");
        // Without a focal length the circle is the model: a circle's outline with its contact.
        let truth = Circle { cx: 200.0, cy: 150.0, r: 40.0 };
        let ring: Vec<(f64, f64)> = (0..180)
            .map(|i| {
                let t = i as f64 / 180.0 * std::f64::consts::TAU;
                (truth.cx + truth.r * t.cos(), truth.cy + truth.r * t.sin())
            })
            .collect();
        let pushed = with_contact(&ring, 1.5);
        let plain = kasa(&pushed).unwrap();
        assert!((plain.cy - truth.cy).abs() > 0.4, "{plain:?}");
        let ortho = CameraModel { focal_px: None, ..CAM };
        let (circle, none) = sphere_of(&outline(pushed), &ortho);
        assert!(none.is_none());
        assert!(
            (circle.cx - truth.cx).hypot(circle.cy - truth.cy) < 0.05 && (circle.r - truth.r).abs() < 0.05,
            "{circle:?}"
        );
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
}
