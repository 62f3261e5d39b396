//! What the calibration's fitted lights say about each capture and about the sweep: the
//! dominant direction and spread of a light, and which directions the sweep lit the ball from.

use super::directions::DirectionSet;
use crate::base::Vec3;
use faer::Mat;

/// Which directions the sweep lit: `c_k = max_i L_ik / P_i` (each capture's radiance relative
/// to its power), averaged over a 10° cap; `w_k = 1` where `c_k ≥ 0.5 c_90` (`c_90` the 90th
/// percentile over the directions), else 0.
pub(crate) fn coverage(set: &DirectionSet, l: &Mat<f32>, powers: &[f64], neighbours: &[Vec<usize>]) -> Vec<f32> {
    let raw: Vec<f64> = (0..set.len())
        .map(|k| (0..l.ncols()).map(|i| f64::from(l[(k, i)]) / powers[i].max(1e-30)).fold(0.0, f64::max))
        .collect();
    let smooth: Vec<f64> =
        neighbours.iter().map(|nb| nb.iter().map(|&j| raw[j]).sum::<f64>() / nb.len().max(1) as f64).collect();
    let mut sorted = smooth.clone();
    sorted.sort_by(f64::total_cmp);
    let c90 = sorted[sorted.len() * 9 / 10].max(1e-30);
    // A soft weight would take part of a compact light (the sun of a map) and the power
    // renormalisation would then brighten the rest: a direction is lit or not.
    smooth.iter().map(|&c| if c >= super::calibrate::COVERAGE_KNEE * c90 { 1.0 } else { 0.0 }).collect()
}

pub(crate) fn median_of(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(s.len() / 2).copied().unwrap_or(0.0)
}

/// For each direction, the directions within `radius` of it.
pub(crate) fn neighbourhoods(set: &DirectionSet, radius: f64) -> Vec<Vec<usize>> {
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
