//! MAP coefficients for a novel probe (eqs. 14–17), one colour channel.
//!
//! With `p = U_kᵀ(S − S̄)`:
//! `d_i = (1/√n) σ_i / (σ_i² + η) · p_i`, `c̃ = V_k d` (eq. 16), `λ_i = c̃_i + (1/n)(1 − Σ c̃)` (eq. 17).
//! The reconstructed probe is `S̃ = Σ λ_i S_i = S̄ + U_k diag(σ²/(σ²+η)) p` (eq. 14).
//!
//! Equivalently (the dense form used as the test reference), `x = c̃` solves the normal equations
//! `(AᵀA + nη I) x = Aᵀ(S − S̄)`: the MAP estimate under the prior `x ~ N(0, I/n)` and Gaussian
//! probe noise of variance η.
//!
//! Negative pixels (paper, section 4): `S̃` may dip below zero where the captures cannot form the
//! novel light. The optional second pass fits `N = max(−S̃, 0)` with a smaller `η₂` and adds its
//! coefficients: `Δd = diag((1/√n) σ/(σ²+η₂)) U_kᵀ N`, so the probe gains `U_k diag(σ²/(σ²+η₂)) U_kᵀ N`.
//! `N` is fitted with the prior's components alone (not as an affine probe around `S̄`), so `Σλ`
//! stays 1 and the mean image is not added a second time.
//!
//! The sum rule (eq. 17's `Σλ = 1`) says the novel light has the captures' power. A probe photo
//! from another room, or at another exposure, does not; [`SumRule::Free`] drops the rule and takes
//! the same prior over all of `λ = (s/n) 1 + c̃` (`c̃ = V_k d`, `1ᵀc̃ = 0`):
//! `min ‖P λ − S‖² + nη ‖λ‖² = ‖s S̄ + √n U_k Σ d − S‖² + η s² + nη ‖d‖²`. With `a = U_kᵀ S̄`,
//! `f_i = σ_i²/(σ_i² + η)` and `t = S̄ᵀ(S − S̄)`, eliminating `d` leaves one equation in `s`:
//! `s − 1 = (t − Σ f_i a_i p_i − η) / (‖S̄‖² − Σ f_i a_i² + η)`, then `d` is eq. 16 on
//! `p − (s − 1) a`. The denominator is at least η, as `‖U_kᵀ S̄‖ ≤ ‖S̄‖`. At full rank this is
//! `λ = (PᵀP + nηI)⁻¹ PᵀS`, the plain ridge solve over the raw captures, and scaling the probe by g
//! scales `λ` by g.

use super::{gcv, ChannelPrior, SolverError};

/// The noise variance η, scale-free: `η = value · σ_1²`, or chosen by generalised
/// cross-validation per probe ([`gcv`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Eta {
    Relative(f64),
    Gcv,
}

/// Why `auto` is not an η: what it used to mean (GCV per probe) relit below the session's η on
/// every scene measured, and users read "auto" as the best the program can do.
pub const ETA_AUTO_RETIRED: &str = "`auto` is retired as an η: it chose η per probe by generalised cross-validation, which relit below the session's η on every scene measured; leave --eta out for the session's η, or say `gcv` for that choice";

impl std::str::FromStr for Eta {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("gcv") {
            return Ok(Eta::Gcv);
        }
        if s.eq_ignore_ascii_case("auto") {
            return Err(ETA_AUTO_RETIRED.to_owned());
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(Eta::Relative(v)),
            _ => Err(format!("η must be `gcv` or a finite number ≥ 0 (relative to σ₁²), got `{s}`")),
        }
    }
}

impl std::fmt::Display for Eta {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Eta::Relative(v) => write!(f, "{v:e}"),
            Eta::Gcv => write!(f, "gcv"),
        }
    }
}

/// Whether `Σλ = 1` (eq. 17) holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SumRule {
    /// `Σλ = 1`: the novel light has the captures' power (the paper).
    #[default]
    One,
    /// `Σλ` is fitted with the rest (see the module docs).
    Free,
}

/// Options of a MAP solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapOptions {
    pub eta: Eta,
    /// Run the negative-pixel second pass with `η₂ = second_pass_factor · η`; `None` skips it.
    pub second_pass: Option<f64>,
    pub sum: SumRule,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions { eta: Eta::Gcv, second_pass: None, sum: SumRule::One }
    }
}

/// Result of a MAP solve for one channel.
#[derive(Debug, Clone, PartialEq)]
pub struct MapSolution {
    /// `d` (k values): the coordinates that the low-rank factors take.
    pub d: Vec<f64>,
    /// `1ᵀ c̃ = Σ_j v_sum_j d_j`.
    pub c_sum: f64,
    /// `1 − Σ c̃`: the weight of the mean image `Ī` in `I = (1 − Σc̃) Ī + B d`.
    pub mean_weight: f64,
    /// Absolute η of the first pass.
    pub eta: f64,
    /// η of the first pass relative to `σ_1²`.
    pub eta_relative: f64,
}

impl MapSolution {
    /// The solution for the probe scaled by `k`: `λ → kλ` (`d`, `Σc̃` and the mean image's
    /// weight all scale, so does the relit image `(1 − Σc̃) Ī + B d`); η is kept.
    pub fn scaled(&self, k: f64) -> MapSolution {
        MapSolution {
            d: self.d.iter().map(|x| k * x).collect(),
            c_sum: k * self.c_sum,
            mean_weight: k * self.mean_weight,
            ..*self
        }
    }

    /// `λ` (n values) from eq. 17: `λ = V_k d + mean_weight / n`.
    pub fn lambda(&self, prior: &ChannelPrior) -> Vec<f64> {
        let n = prior.n;
        let mut lambda = vec![self.mean_weight / n as f64; n];
        for (j, dj) in self.d.iter().enumerate() {
            for (l, v) in lambda.iter_mut().zip(prior.v_col(j)) {
                *l += v * dj;
            }
        }
        lambda
    }
}

/// `d_i = (1/√n) σ_i/(σ_i²+η) p_i`.
pub fn d_from_projection(prior: &ChannelPrior, p: &[f64], eta: f64, d: &mut [f64]) {
    let inv_sqrt_n = 1.0 / (prior.n as f64).sqrt();
    for ((di, pi), s) in d.iter_mut().zip(p).zip(&prior.sigma) {
        *di = inv_sqrt_n * s / (s * s + eta) * pi;
    }
}

/// Scratch of length m and k, reused across solves.
pub struct MapWorkspace {
    centred: Vec<f64>,
    p: Vec<f64>,
    recon: Vec<f64>,
}

impl MapWorkspace {
    pub fn new(prior: &ChannelPrior) -> Self {
        MapWorkspace { centred: vec![0.0; prior.m], p: vec![0.0; prior.rank()], recon: vec![0.0; prior.m] }
    }
}

/// Solves eqs. 14–17 for the probe `s` (m values).
pub fn solve(
    prior: &ChannelPrior,
    s: &[f64],
    opts: &MapOptions,
    ws: &mut MapWorkspace,
) -> Result<MapSolution, SolverError> {
    let resid0 = prior.project(s, &mut ws.centred, &mut ws.p)?;
    let s1 = prior.sigma[0] * prior.sigma[0];
    let eta_relative = match opts.eta {
        Eta::Relative(r) => r,
        Eta::Gcv => gcv::choose_eta(prior, &ws.p, resid0).eta_relative,
    };
    let eta = eta_relative * s1;
    let sum = match opts.sum {
        SumRule::One => 1.0,
        SumRule::Free => free_sum(prior, &ws.centred, eta, &mut ws.p),
    };
    let mut solution = from_projection(prior, &ws.p, eta_relative, sum);
    if let Some(factor) = opts.second_pass {
        add_second_pass(prior, eta, factor, &mut solution.d, ws);
        solution.c_sum = solution.d.iter().zip(&prior.v_sum).map(|(d, v)| d * v).sum();
        solution.mean_weight = sum - solution.c_sum;
    }
    Ok(solution)
}

/// Eqs. 16–17 for a probe already projected (`p = U_kᵀ(S − S̄)`, [`ChannelPrior::project`]) at
/// `η = eta_relative · σ₁²`, with `Σλ = sum`: what [`solve`] does after the projection, for a
/// caller that solves one probe at many η (the projection, m·k multiply-adds, is done once).
pub fn from_projection(prior: &ChannelPrior, p: &[f64], eta_relative: f64, sum: f64) -> MapSolution {
    let eta = eta_relative * (prior.sigma[0] * prior.sigma[0]);
    let mut d = vec![0.0; prior.rank()];
    d_from_projection(prior, p, eta, &mut d);
    let c_sum: f64 = d.iter().zip(&prior.v_sum).map(|(d, v)| d * v).sum();
    MapSolution { d, c_sum, mean_weight: sum - c_sum, eta, eta_relative }
}

/// [`from_projection`] with the sum rule dropped (`SumRule::Free`): `centred = S − S̄` is the
/// probe, `p` its projection, taken as scratch (it becomes the adjusted projection eq. 16 uses).
pub fn from_projection_free(prior: &ChannelPrior, centred: &[f64], p: &mut [f64], eta_relative: f64) -> MapSolution {
    let eta = eta_relative * (prior.sigma[0] * prior.sigma[0]);
    let sum = free_sum(prior, centred, eta, p);
    from_projection(prior, p, eta_relative, sum)
}

/// `Σλ` of a solve, averaged over the channels.
pub fn mean_sum(solutions: &[MapSolution]) -> f64 {
    solutions.iter().map(|s| s.mean_weight + s.c_sum).sum::<f64>() / solutions.len().max(1) as f64
}

/// Whether a free solve whose `Σλ` (the mean over the channels) is `fitted` is kept under the
/// rule "fit `Σλ` when it lies more than `tolerance` from 1, else `Σλ = 1`" (a NaN sum is kept
/// free: the constrained solve would not make it sound).
pub fn keeps_free(fitted: f64, tolerance: f64) -> bool {
    (fitted - 1.0).abs() > tolerance || fitted.is_nan()
}

/// `s = Σλ` with the sum rule dropped, for the probe `centred = S − S̄` whose projection is `p`;
/// `p` becomes `p − (s − 1) a`, so that eq. 16 on it gives `d` (module docs).
fn free_sum(prior: &ChannelPrior, centred: &[f64], eta: f64, p: &mut [f64]) -> f64 {
    let t = super::dot(&prior.mean, centred);
    let mut den = super::dot(&prior.mean, &prior.mean) + eta;
    let mut num = t - eta;
    let a: Vec<f64> = (0..prior.rank()).map(|j| super::dot(prior.u_col(j), &prior.mean)).collect();
    for ((aj, pj), s) in a.iter().zip(p.iter()).zip(&prior.sigma) {
        let f = s * s / (s * s + eta);
        num -= f * aj * pj;
        den -= f * aj * aj;
    }
    let excess = num / den;
    p.iter_mut().zip(&a).for_each(|(pj, aj)| *pj -= excess * aj);
    1.0 + excess
}

/// Adds the coefficients that fit `N = max(−S̃, 0)` at `η₂ = factor · η` to `d`.
pub(crate) fn add_second_pass(prior: &ChannelPrior, eta: f64, factor: f64, d: &mut [f64], ws: &mut MapWorkspace) {
    // S̃ = S̄ + U_k diag(σ²/(σ²+η)) p; note √n σ d = σ²/(σ²+η) p.
    let sqrt_n = (prior.n as f64).sqrt();
    ws.recon.copy_from_slice(&prior.mean);
    for j in 0..prior.rank() {
        let c = sqrt_n * prior.sigma[j] * d[j];
        for (r, u) in ws.recon.iter_mut().zip(prior.u_col(j)) {
            *r += c * u;
        }
    }
    ws.recon.iter_mut().for_each(|x| *x = (-*x).max(0.0));
    for (j, pj) in ws.p.iter_mut().enumerate() {
        *pj = super::dot(prior.u_col(j), &ws.recon);
    }
    let mut d2 = vec![0.0; prior.rank()];
    d_from_projection(prior, &ws.p, factor * eta, &mut d2);
    d.iter_mut().zip(&d2).for_each(|(a, b)| *a += b);
}

#[cfg(test)]
mod tests;
