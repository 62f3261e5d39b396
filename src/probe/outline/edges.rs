//! Edge points of the outline: where along rays from a rough centre the statistic images
//! step, to sub-pixel accuracy.

use super::Circle;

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

/// Which sign of the radial derivative marks the outline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Polarity {
    /// The ball is darker or brighter than its surroundings all round: the sign that carries the
    /// larger summed extreme derivative over all rays is the outline's.
    Dominant,
    /// Each ray's own: the sign of its largest derivative, where [`Polarity::Dominant`] finds
    /// no outline. A matte gray ball is brighter than the backdrop on its lit side and darker
    /// than the table on its shaded side, so its mean image has an edge of each sign (the
    /// synthetic gray ball's outline was not found from 150 captures, and the captured box
    /// was kept).
    PerRay,
}

/// Edge points of a statistic image around `c`: along each ray, the sub-pixel radius of the
/// first strong derivative of the outline's sign ([`Polarity`]) between 0.7 r and 1.3 r.
pub(super) fn edge_points(v: &[f32], w: usize, h: usize, c: &Circle, polarity: Polarity) -> Vec<(f64, f64)> {
    let steps = ((0.6 * c.r) / 0.25).ceil().max(8.0) as usize;
    let profiles = radial_derivatives(v, w, h, c, steps, |s| c.r * (0.7 + 0.6 * s as f64 / steps as f64));
    let dr = 0.6 * c.r / steps as f64;
    signed(profiles, polarity)
        .iter()
        .filter_map(|(dx, dy, d)| {
            let peak = d.iter().cloned().max_by(f64::total_cmp)?;
            if peak <= 0.0 {
                return None;
            }
            // The first local maximum from the inside that reaches 40 % of the ray's largest: the
            // ball's own edge, not a stronger one further out (its contact shadow's on the table).
            let k = (0..d.len()).find(|&k| d[k] >= 0.4 * peak && is_local_max(d, k))?;
            // Derivative k sits between samples k and k + 1.
            let rr = c.r * 0.7 + (k as f64 + 0.5 + peak_offset(d, k)) * dr;
            Some((c.cx + rr * dx, c.cy + rr * dy))
        })
        .collect()
}

/// The profiles' derivatives times the outline's sign ([`Polarity`]), so that the outline's
/// edge is a positive peak.
fn signed(profiles: Vec<(f64, f64, Vec<f64>)>, polarity: Polarity) -> Vec<(f64, f64, Vec<f64>)> {
    let dominant = dominant_sign(&profiles);
    profiles
        .into_iter()
        .map(|(dx, dy, d)| {
            let sign = match polarity {
                Polarity::Dominant => dominant,
                Polarity::PerRay => ray_sign(&d),
            };
            (dx, dy, d.iter().map(|x| sign * x).collect())
        })
        .collect()
}

/// Whether `d[k]` is at least its neighbours.
fn is_local_max(d: &[f64], k: usize) -> bool {
    (k == 0 || d[k] >= d[k - 1]) && (k + 1 == d.len() || d[k] >= d[k + 1])
}

/// The sub-sample offset (within ±½) of the parabola through `d[k − 1]`, `d[k]`, `d[k + 1]`
/// (a missing neighbour taken as `d[k]`); 0 where it does not open downwards.
fn peak_offset(d: &[f64], k: usize) -> f64 {
    let m = d[k];
    let (l, r) = (if k > 0 { d[k - 1] } else { m }, if k + 1 < d.len() { d[k + 1] } else { m });
    let den = l - 2.0 * m + r;
    if den < 0.0 {
        (0.5 * (l - r) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    }
}

/// Rays sampled around `c`: per ray its direction and the differences between the luminance
/// of `v` at the `steps + 1` radii `radius(0..=steps)`.
fn radial_derivatives(
    v: &[f32],
    w: usize,
    h: usize,
    c: &Circle,
    steps: usize,
    radius: impl Fn(usize) -> f64,
) -> Vec<(f64, f64, Vec<f64>)> {
    const RAYS: usize = 180;
    (0..RAYS)
        .map(|i| {
            let a = i as f64 / RAYS as f64 * std::f64::consts::TAU;
            let (dx, dy) = (a.cos(), a.sin());
            let prof: Vec<f64> =
                (0..=steps).map(|s| bilinear(v, w, h, c.cx + radius(s) * dx, c.cy + radius(s) * dy)).collect();
            (dx, dy, prof.windows(2).map(|p| p[1] - p[0]).collect())
        })
        .collect()
}

/// The sign that carries the larger summed extreme derivative over the rays.
fn dominant_sign(profiles: &[(f64, f64, Vec<f64>)]) -> f64 {
    let (pos, neg) = profiles.iter().fold((0.0, 0.0), |(p, n), (_, _, d)| {
        (p + d.iter().cloned().fold(0.0, f64::max), n - d.iter().cloned().fold(0.0, f64::min))
    });
    if pos >= neg {
        1.0
    } else {
        -1.0
    }
}

/// The sign of a ray's largest derivative.
fn ray_sign(d: &[f64]) -> f64 {
    let (hi, lo) = d.iter().fold((0.0f64, 0.0f64), |(hi, lo), &x| (hi.max(x), lo.min(x)));
    if hi >= -lo {
        1.0
    } else {
        -1.0
    }
}

/// The half-widths (pixels) of the bands about the fitted circle that [`snapped_points`]
/// searches, in turn.
pub(super) const SNAP_WINDOWS_PX: [f64; 3] = [2.5, 1.5, 1.0];
/// A snapped edge must reach this share of the rays' median edge strength in the band.
const SNAP_SHARE: f64 = 0.1;

/// Edge points next to `c`: along each ray, the sub-pixel radius of the local maximum of the
/// radial derivative of the outline's sign ([`Polarity`], taken in the band) nearest to `c.r`
/// within `window` pixels, if it reaches [`SNAP_SHARE`] of the median over the rays of their
/// strongest in the band. Either sign would do better on a glossy ball whose rim mirrors a
/// bright table, and worse on a matte one, whose shading steps inside the rim.
pub(super) fn snapped_points(
    v: &[f32],
    w: usize,
    h: usize,
    c: &Circle,
    window: f64,
    polarity: Polarity,
) -> Vec<(f64, f64)> {
    const STEP_PX: f64 = 0.25;
    let steps = (2.0 * window / STEP_PX).ceil() as usize;
    let r0 = c.r - window;
    let profiles = radial_derivatives(v, w, h, c, steps, |s| r0 + s as f64 * STEP_PX);
    let profiles: Vec<(f64, f64, Vec<f64>)> = signed(profiles, polarity)
        .into_iter()
        .map(|(dx, dy, d)| (dx, dy, d.iter().map(|x| x.max(0.0)).collect()))
        .collect();
    let mut strongest: Vec<f64> = profiles.iter().map(|(_, _, d)| d.iter().cloned().fold(0.0, f64::max)).collect();
    strongest.sort_by(f64::total_cmp);
    let floor = SNAP_SHARE * strongest[strongest.len() / 2];
    if floor <= 0.0 {
        return Vec::new();
    }
    profiles
        .iter()
        .filter_map(|(dx, dy, d)| {
            let peaks = (0..d.len()).filter(|&k| d[k] >= floor && is_local_max(d, k));
            let radius = |k: usize| r0 + (k as f64 + 0.5 + peak_offset(d, k)) * STEP_PX;
            let rr = peaks.map(radius).min_by(|a, b| (a - c.r).abs().total_cmp(&(b - c.r).abs()))?;
            Some((c.cx + rr * dx, c.cy + rr * dy))
        })
        .collect()
}
