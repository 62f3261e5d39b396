//! Choosing η by generalised cross-validation, in closed form (docs/method.md).
//!
//! With `p = U_kᵀ(S − S̄)` and the MAP filter `f_i = σ_i²/(σ_i² + η)`, the probe residual is
//! `r(η) = ‖S − S̄‖² − Σ (2 f_i − f_i²) p_i²` and the effective degrees of freedom are `Σ f_i`.
//! GCV picks the η minimising `r(η) / (m − Σ f_i)²` over a log grid of η/σ_1², then refines the
//! best grid point by golden-section search on log η between its neighbours.

use super::ChannelPrior;

/// Lower and upper end of the grid, relative to σ_1².
pub const GRID_MIN: f64 = 1e-10;
pub const GRID_MAX: f64 = 1e2;
const GRID_POINTS: usize = 97;

/// The chosen η and its GCV score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GcvChoice {
    pub eta_relative: f64,
    pub score: f64,
}

/// GCV score at absolute η.
pub fn score(prior: &ChannelPrior, p: &[f64], resid0: f64, eta: f64) -> f64 {
    let mut resid = resid0;
    let mut dof = 0.0;
    for (s, pi) in prior.sigma.iter().zip(p) {
        let f = s * s / (s * s + eta);
        resid -= (2.0 * f - f * f) * pi * pi;
        dof += f;
    }
    let denom = prior.m as f64 - dof;
    resid.max(0.0) / (denom * denom)
}

/// Minimises the GCV score for the projected probe `p` with `‖S − S̄‖² = resid0`.
pub fn choose_eta(prior: &ChannelPrior, p: &[f64], resid0: f64) -> GcvChoice {
    let s1 = prior.sigma[0] * prior.sigma[0];
    let (lo, hi) = (GRID_MIN.ln(), GRID_MAX.ln());
    let at = |i: usize| lo + (hi - lo) * i as f64 / (GRID_POINTS - 1) as f64;
    let eval = |log_rel: f64| score(prior, p, resid0, log_rel.exp() * s1);
    let mut best = 0;
    let mut best_score = f64::INFINITY;
    for i in 0..GRID_POINTS {
        let sc = eval(at(i));
        if sc < best_score {
            best_score = sc;
            best = i;
        }
    }
    let (mut a, mut b) = (at(best.saturating_sub(1)), at((best + 1).min(GRID_POINTS - 1)));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..40 {
        let c = b - phi * (b - a);
        let d = a + phi * (b - a);
        if eval(c) < eval(d) {
            b = d;
        } else {
            a = c;
        }
    }
    let mid = 0.5 * (a + b);
    let mid_score = eval(mid);
    if mid_score < best_score {
        GcvChoice { eta_relative: mid.exp(), score: mid_score }
    } else {
        GcvChoice { eta_relative: at(best).exp(), score: best_score }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::testutil::{random_probes, Lcg};
    use crate::solver::{PriorParams, PriorWorkspace};

    fn setup(noise: f64) -> (ChannelPrior, Vec<f64>, f64) {
        let (m, n) = (400, 40);
        let mut rng = Lcg::new(13);
        let s = random_probes(m, n, 12, &mut rng);
        let params = PriorParams { max_rank: n, ..PriorParams::default() };
        let prior = ChannelPrior::train(&s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap();
        // A novel probe in the span (an affine mix of two captures) plus white noise.
        let probe: Vec<f64> = (0..m).map(|r| 0.7 * s[3 * m + r] + 0.3 * s[17 * m + r] + noise * rng.normal()).collect();
        let mut p = vec![0.0; prior.rank()];
        let resid0 = prior.project(&probe, &mut vec![0.0; m], &mut p).unwrap();
        (prior, p, resid0)
    }

    #[test]
    fn noisy_probe_gets_a_finite_eta() {
        let (prior, p, r0) = setup(0.05);
        let c = choose_eta(&prior, &p, r0);
        assert!(c.eta_relative > 1e-6 && c.eta_relative < GRID_MAX, "η = {}", c.eta_relative);
        // It is a minimum: both neighbours a factor 3 away score higher.
        let s1 = prior.sigma[0].powi(2);
        let at = |rel: f64| score(&prior, &p, r0, rel * s1);
        assert!(at(c.eta_relative * 3.0) >= c.score && at(c.eta_relative / 3.0) >= c.score);
    }

    #[test]
    fn clean_probe_gets_a_tiny_eta() {
        let (prior, p, r0) = setup(0.0);
        let clean = choose_eta(&prior, &p, r0).eta_relative;
        let (prior_n, p_n, r0_n) = setup(0.05);
        let noisy = choose_eta(&prior_n, &p_n, r0_n).eta_relative;
        assert!(clean < 1e-6, "η = {clean}");
        assert!(clean < noisy / 100.0, "clean {clean} vs noisy {noisy}");
    }
}
