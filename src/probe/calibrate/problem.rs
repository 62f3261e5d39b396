//! The calibration's fixed problem (the ball's geometry, `D` and `DᵀD`) and the material fits
//! on it: the scales `a_c, b_c` for given lights and lobe, and the lobe's exponent by
//! golden-section search ([`super::calibrate`] alternates them with the lights).

use super::super::directions::DirectionSet;
use super::super::geometry::BallView;
use super::super::model::{diffuse_matrix, lobe_matrix, solve_grey_lights, Data, Pixels, CHANNELS};
use super::super::nnls::{frob_dot, golden, nnls2, product};
use faer::Mat;

/// The current material: `a_c`, `b_c`, `e`, `ior`.
#[derive(Debug, Clone, Copy)]
pub(super) struct Params {
    pub(super) a: [f64; 3],
    pub(super) b: [f64; 3],
    pub(super) exponent: f64,
    pub(super) ior: f64,
    /// No lobe at all (`b = 0`): a matte ball, whose diffuse and a broad lobe would otherwise
    /// trade against each other under lights the ball cannot resolve.
    pub(super) matte: bool,
}

/// What the lobe matrix `G(e, ior)` depends on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Lobe {
    pub(super) exponent: f64,
    pub(super) ior: f64,
}

impl Lobe {
    pub(super) fn of(p: &Params) -> Self {
        Lobe { exponent: p.exponent, ior: p.ior }
    }
}

/// The fixed parts of the problem: geometry, `D` and `DᵀD`.
pub(super) struct Problem {
    pub(super) px: Pixels,
    pub(super) set: DirectionSet,
    pub(super) d: Mat<f32>,
    pub(super) dtd: Mat<f32>,
}

impl Problem {
    pub(super) fn new(view: &BallView, mask: &[usize], set: DirectionSet) -> Self {
        let px = Pixels::new(view, mask);
        let d = diffuse_matrix(&px, &set);
        let dtd = product(d.transpose(), d.as_ref());
        Problem { px, set, d, dtd }
    }

    /// Solves the lights of `data` for `params`, warm-starting from `l`.
    pub(super) fn lights(&self, data: &Data, params: &Params, g: &Mat<f32>, l: &mut Mat<f32>, iterations: usize) {
        solve_grey_lights(&self.d, &self.dtd, g, params.a, params.b, data, l, iterations);
    }

    /// Best `a, b` for fixed lights and `(e, ior)`, and the residual `Σ_c ‖S_c − a_c X_D − b_c X_G‖²`.
    pub(super) fn scales(
        &self,
        data: &Data,
        xd: &Mat<f32>,
        l: &Mat<f32>,
        exponent: f64,
        ior: f64,
        matte: bool,
    ) -> (Params, f64) {
        let g = lobe_matrix(&self.px, &self.set, exponent, ior);
        self.scales_with(data, xd, l, &g, Lobe { exponent, ior }, matte)
    }

    /// As [`Problem::scales`], with `g` the lobe matrix of `lobe` (made by the caller, who has it).
    pub(super) fn scales_with(
        &self,
        data: &Data,
        xd: &Mat<f32>,
        l: &Mat<f32>,
        g: &Mat<f32>,
        lobe: Lobe,
        matte: bool,
    ) -> (Params, f64) {
        let Lobe { exponent, ior } = lobe;
        let xg = product(g.as_ref(), l.as_ref());
        let (g11, g12, g22) = (frob_dot(xd, xd), frob_dot(xd, &xg), frob_dot(&xg, &xg));
        let mut params = Params { a: [0.0; 3], b: [0.0; 3], exponent, ior, matte };
        let mut resid = 0.0;
        for c in 0..CHANNELS {
            let (r1, r2, ss) = (frob_dot(&data.s[c], xd), frob_dot(&data.s[c], &xg), frob_dot(&data.s[c], &data.s[c]));
            let (a, b) = if matte {
                (if g11 > 0.0 { (r1 / g11).max(0.0) } else { 0.0 }, 0.0)
            } else {
                nnls2(g11, g12, g22, r1, r2)
            };
            params.a[c] = a;
            params.b[c] = b;
            resid += ss - 2.0 * (a * r1 + b * r2) + a * a * g11 + 2.0 * a * b * g12 + b * b * g22;
        }
        (params, resid.max(0.0))
    }

    /// Material for fixed lights: golden-section search of `e` in log (the index stays the
    /// preset's: see [`super::calibrate`]).
    /// `g` is the lobe matrix at `start`'s lobe.
    pub(super) fn material(&self, data: &Data, l: &Mat<f32>, start: &Params, g: &Mat<f32>) -> (Params, f64) {
        let xd = product(self.d.as_ref(), l.as_ref());
        let matte = start.matte;
        let mut best = self.scales_with(data, &xd, l, g, Lobe::of(start), matte);
        if matte {
            return best;
        }
        let ior = best.0.ior;
        // The search's answer is one of the points it evaluated: each is kept, not made again.
        let mut seen: Vec<(f64, (Params, f64))> = Vec::new();
        let (e, _) = golden(1f64.ln(), 20000f64.ln(), 11, |x| {
            let s = self.scales(data, &xd, l, x.exp(), ior, false);
            seen.push((x, s));
            s.1
        });
        let cand = match seen.iter().find(|(x, _)| x.to_bits() == e.to_bits()) {
            Some(&(_, s)) => s,
            None => self.scales(data, &xd, l, e.exp(), ior, false),
        };
        if cand.1 < best.1 {
            best = cand;
        }
        best
    }
}
