//! What the calibration's fitted lights say about each capture and about the sweep: the
//! dominant direction and spread of a light, and which directions the sweep lit the ball from.

use super::calibration::LightEstimate;
use super::directions::DirectionSet;
use super::model::{BallModel, Data, LightFit, CHANNELS};
use crate::base::Vec3;

/// Normals of the half-spaces bounding the lit region: directions of a
/// [`HULL_NORMALS`]-point Fibonacci set whose hemisphere `{d : d·n ≥ 0}` holds every capture's
/// dominant direction.
pub const HULL_NORMALS: usize = 4096;

/// The region the sweep lit the ball from: the spherical convex hull of the captures' dominant
/// directions, `H = ∩_n {d : d·n ≥ 0}` over the normals `n` whose hemisphere holds all of them.
///
/// Light from outside `H` never reached the ball in any capture (the table and a backdrop block
/// it, or the sweep never went there), so no combination of captures can reproduce it. The hull
/// is read from the dominant directions rather than from the fitted radiance itself: a matte
/// ball resolves where a light's centre is to a few degrees, but not where its edge is, and
/// its fitted radiance spreads 15–30° past the table's horizon and a backdrop.
/// An empty normal list (dominant directions over more than a hemisphere) is the whole sphere.
pub fn lit_region(directions: &[Vec3]) -> Vec<Vec3> {
    if directions.is_empty() {
        return Vec::new();
    }
    DirectionSet::fibonacci(HULL_NORMALS)
        .dirs
        .into_iter()
        .filter(|n| directions.iter().all(|d| d.dot(n) >= 0.0))
        .collect()
}

/// Whether `d` lies in the region bounded by `normals` ([`lit_region`]).
pub fn in_region(normals: &[Vec3], d: Vec3) -> bool {
    near_region(normals, d, 0.0)
}

/// Whether `d` lies in the region bounded by `normals` widened by `margin` radians: `d·n ≥
/// −sin(margin)` for every `n`, no further than `margin` past any of its bounding great circles.
pub fn near_region(normals: &[Vec3], d: Vec3, margin: f64) -> bool {
    let slack = margin.sin();
    normals.iter().all(|n| d.dot(n) >= -slack)
}

/// How far `d` lies outside the region bounded by `normals` ([`lit_region`]), radians: the
/// largest `asin(−d·n)` over its bounding great circles, negative inside (then minus the
/// distance to the nearest of them); `−π/2` for the whole sphere (no normals).
pub fn angle_past_region(normals: &[Vec3], d: Vec3) -> f64 {
    normals.iter().map(|n| -d.dot(n)).fold(-1.0f64, f64::max).clamp(-1.0, 1.0).asin()
}

pub(crate) fn median_of(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(s.len() / 2).copied().unwrap_or(0.0)
}

/// For each direction, the directions within `radius` of it.
pub fn neighbourhoods(set: &DirectionSet, radius: f64) -> Vec<Vec<usize>> {
    let c = radius.cos();
    (0..set.len()).map(|k| (0..set.len()).filter(|&j| set.dirs[k].dot(&set.dirs[j]) >= c).collect()).collect()
}

/// The densest 10° cap of a light, then its weighted mean direction and RMS angle within 25°.
pub(crate) fn dominant(set: &DirectionSet, l: &[f32], neighbours: &[Vec<usize>]) -> (Vec3, f64) {
    let mut best = (0, -1.0f64);
    for (k, nb) in neighbours.iter().enumerate() {
        let s: f64 = nb.iter().map(|&j| f64::from(l[j])).sum();
        if s > best.1 {
            best = (k, s);
        }
    }
    let mut dir = set.dirs[best.0];
    let cap = 25f64.to_radians().cos();
    for _ in 0..3 {
        let mut acc = Vec3::zeros();
        for (k, &d) in set.dirs.iter().enumerate() {
            if d.dot(&dir) >= cap {
                acc += f64::from(l[k]) * d;
            }
        }
        if acc.norm_squared() > 0.0 {
            dir = acc.normalize();
        }
    }
    let (mut w, mut th2) = (0.0, 0.0);
    for (k, &d) in set.dirs.iter().enumerate() {
        let c = d.dot(&dir);
        if c >= cap {
            let a = c.clamp(-1.0, 1.0).acos();
            w += f64::from(l[k]);
            th2 += f64::from(l[k]) * a * a;
        }
    }
    (dir, if w > 0.0 { (th2 / w).sqrt() } else { 0.0 })
}

/// Each capture's light as the user reads it, and the fit's residual and energy over all.
pub(crate) struct Estimates {
    pub lights: Vec<LightEstimate>,
    /// The median capture's light power, which the lights are given relative to.
    pub median: f64,
    pub resid: f64,
    pub energy: f64,
}

/// Every capture's light from the final fit: its dominant direction and spread, colour, power
/// relative to the median capture's, and the share of its probe the model (diffuse `a`, lobe
/// `b` per channel) explains.
pub(crate) fn estimates(model: &BallModel, data: &Data, fit: &LightFit, a: [f64; 3], b: [f64; 3]) -> Estimates {
    let set = &model.set;
    let n = fit.kappa.len();
    let neighbours = neighbourhoods(set, 10f64.to_radians());
    let (l, xd, xg) = (&fit.lights, &fit.xd, &fit.xg);
    let powers: Vec<f64> =
        (0..n).map(|i| l.col_as_slice(i).iter().map(|&x| f64::from(x)).sum::<f64>() * set.solid_angle).collect();
    let median = median_of(&powers).max(1e-30);
    let mut lights = Vec::with_capacity(n);
    let (mut resid, mut energy) = (0.0, 0.0);
    for i in 0..n {
        let kappa = fit.kappa[i];
        let (mut res_i, mut en_i) = (0.0, 0.0);
        for c in 0..CHANNELS {
            let s = data.s[c].col_as_slice(i);
            for (p, &y) in s.iter().enumerate() {
                let x = a[c] * f64::from(xd[(p, i)]) + b[c] * f64::from(xg[(p, i)]);
                res_i += (f64::from(y) - x).powi(2);
                en_i += f64::from(y).powi(2);
            }
        }
        resid += res_i;
        energy += en_i;
        let top = kappa.iter().cloned().fold(0.0, f64::max);
        let (direction, spread) = dominant(set, l.col_as_slice(i), &neighbours);
        lights.push(LightEstimate {
            direction,
            spread_deg: spread.to_degrees(),
            colour: if top > 0.0 { kappa.map(|k| k / top) } else { [1.0; 3] },
            power: powers[i] / median,
            explained: if en_i > 0.0 { 1.0 - res_i / en_i } else { 0.0 },
        });
    }
    Estimates { lights, median, resid, energy }
}

/// `Σ_c Σ_p Σ_i (s_cpi − s̄_cp)²` over the fitted cells: what the lights' variation must explain.
pub(crate) fn variance_about_mean(data: &Data, cells: usize, n: usize) -> f64 {
    let mut variance = 0.0;
    for s in &data.s {
        for p in 0..cells {
            let mean = (0..n).map(|i| f64::from(s[(p, i)])).sum::<f64>() / n as f64;
            variance += (0..n).map(|i| (f64::from(s[(p, i)]) - mean).powi(2)).sum::<f64>();
        }
    }
    variance
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(elev_deg: f64, az_deg: f64) -> Vec3 {
        let (e, a) = (elev_deg.to_radians(), az_deg.to_radians());
        Vec3::new(e.cos() * a.sin(), e.sin(), e.cos() * a.cos())
    }

    #[test]
    fn the_lit_region_is_the_hull_of_the_dominant_directions() {
        // Lights over the front upper quarter (above a table, before a backdrop).
        let mut rng = crate::rng::Rng::new(5);
        let dirs: Vec<Vec3> = (0..60).map(|_| dir(2.0 + 80.0 * rng.uniform(), -85.0 + 170.0 * rng.uniform())).collect();
        let normals = lit_region(&dirs);
        assert!(!normals.is_empty());
        // Every dominant direction is inside, and so is a direction between two of them.
        assert!(dirs.iter().all(|&d| in_region(&normals, d)));
        assert!(in_region(&normals, (dirs[0] + dirs[1]).normalize()));
        assert!(in_region(&normals, dir(40.0, 0.0)));
        // Below the table's horizon and behind the backdrop are out.
        for d in [dir(-20.0, 0.0), dir(-5.0, 30.0), dir(30.0, 120.0), dir(30.0, -120.0), dir(-60.0, 180.0)] {
            assert!(!in_region(&normals, d), "{d:?}");
        }
        // Lights from every side leave no bounding half-space: the whole sphere.
        let all = DirectionSet::fibonacci(64).dirs;
        assert!(lit_region(&all).is_empty());
        assert!(in_region(&lit_region(&all), dir(-80.0, 180.0)));
        assert!(lit_region(&[]).is_empty());
    }
}
