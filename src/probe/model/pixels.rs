//! The samples the calibration fits each probe cell on: the view's, or, for a cell of many
//! (a large ball), a few merged ones.

use super::super::brdf::Vec3;
use super::super::geometry::BallView;

/// Per fitted cell, its samples (normal, view, weight).
pub(crate) struct Pixels {
    pub(crate) samples: Vec<Vec<(Vec3, Vec3, f64)>>,
}

/// A cell with more samples than this (a ball of over about 200 pixels across) is fitted on
/// [`MERGED`] × [`MERGED`] merged ones instead: the cost of `D` and `G` then no longer grows
/// with the ball's size in pixels. (Merging from 9 samples moved the demo's rendered-probe rows
/// by up to 0.07 dB; a ball small enough to stay under 16 is cheap to fit anyway.)
pub const MERGE_ABOVE: usize = 16;
/// Merged samples a side of a cell.
pub const MERGED: usize = 2;

impl Pixels {
    pub(crate) fn new(view: &BallView, cells: &[usize]) -> Self {
        Pixels {
            samples: cells
                .iter()
                .map(|&cell| {
                    let all: Vec<_> = view.cell(cell).filter_map(|(s, w)| s.map(|s| (s.n, s.v, w))).collect();
                    if all.len() > MERGE_ABOVE {
                        merge(&all)
                    } else {
                        all
                    }
                })
                .collect(),
        }
    }
}

/// A cell's samples merged into at most `MERGED²`: binned by where their normals lie across the
/// cell (two tangent axes of the mean normal), each bin the weighted mean of its normals and
/// view directions (renormalised) with the bin's whole weight. The cell's weight is kept, and
/// its normals move by under half a cell's angle.
fn merge(samples: &[(Vec3, Vec3, f64)]) -> Vec<(Vec3, Vec3, f64)> {
    let mean = samples.iter().fold(Vec3::zeros(), |acc, (n, _, w)| acc + *n * *w).normalize();
    let helper = if mean.x.abs() < 0.9 { Vec3::x() } else { Vec3::y() };
    let t1 = mean.cross(&helper).normalize();
    let t2 = mean.cross(&t1);
    let (u, v): (Vec<f64>, Vec<f64>) = samples.iter().map(|(n, _, _)| (n.dot(&t1), n.dot(&t2))).unzip();
    let span = |x: &[f64]| {
        let (lo, hi) = x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &a| (l.min(a), h.max(a)));
        (lo, (hi - lo).max(1e-12))
    };
    let ((u0, du), (v0, dv)) = (span(&u), span(&v));
    let bin = |x: f64, lo: f64, d: f64| (((x - lo) / d * MERGED as f64) as usize).min(MERGED - 1);
    let mut bins = vec![(Vec3::zeros(), Vec3::zeros(), 0.0); MERGED * MERGED];
    for (i, &(n, view, w)) in samples.iter().enumerate() {
        let b = &mut bins[bin(v[i], v0, dv) * MERGED + bin(u[i], u0, du)];
        b.0 += n * w;
        b.1 += view * w;
        b.2 += w;
    }
    bins.into_iter().filter(|b| b.2 > 0.0).map(|(n, view, w)| (n.normalize(), view.normalize(), w)).collect()
}
