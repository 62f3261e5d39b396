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

use super::{gcv, ChannelPrior, SolverError};

/// The noise variance η, scale-free: `η = value · σ_1²`, or chosen by GCV per probe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Eta {
    Relative(f64),
    Auto,
}

impl std::str::FromStr for Eta {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(Eta::Auto);
        }
        match s.parse::<f64>() {
            Ok(v) if v.is_finite() && v >= 0.0 => Ok(Eta::Relative(v)),
            _ => Err(format!("η must be `auto` or a finite number ≥ 0 (relative to σ₁²), got `{s}`")),
        }
    }
}

impl std::fmt::Display for Eta {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Eta::Relative(v) => write!(f, "{v:e}"),
            Eta::Auto => write!(f, "auto"),
        }
    }
}

/// Options of a MAP solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapOptions {
    pub eta: Eta,
    /// Run the negative-pixel second pass with `η₂ = second_pass_factor · η`; `None` skips it.
    pub second_pass: Option<f64>,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions { eta: Eta::Auto, second_pass: None }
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
        Eta::Auto => gcv::choose_eta(prior, &ws.p, resid0).eta_relative,
    };
    let eta = eta_relative * s1;
    let mut d = vec![0.0; prior.rank()];
    d_from_projection(prior, &ws.p, eta, &mut d);
    if let Some(factor) = opts.second_pass {
        second_pass(prior, eta, factor, &mut d, ws);
    }
    let c_sum: f64 = d.iter().zip(&prior.v_sum).map(|(d, v)| d * v).sum();
    Ok(MapSolution { d, c_sum, mean_weight: 1.0 - c_sum, eta, eta_relative })
}

/// Adds the coefficients that fit `N = max(−S̃, 0)` at `η₂ = factor · η` to `d`.
fn second_pass(prior: &ChannelPrior, eta: f64, factor: f64, d: &mut [f64], ws: &mut MapWorkspace) {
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
mod tests {
    use super::*;
    use crate::solver::testutil::{dense_map_reference, random_probes, Lcg};
    use crate::solver::{PriorParams, PriorWorkspace};

    fn full_prior(s: &[f64], m: usize, n: usize) -> ChannelPrior {
        let params = PriorParams { max_rank: n, min_rel_sigma: 1e-9, ..PriorParams::default() };
        ChannelPrior::train(s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap()
    }

    fn lambda_for(prior: &ChannelPrior, probe: &[f64], eta: Eta) -> (Vec<f64>, MapSolution) {
        let opts = MapOptions { eta, second_pass: None };
        let sol = solve(prior, probe, &opts, &mut MapWorkspace::new(prior)).unwrap();
        (sol.lambda(prior), sol)
    }

    #[test]
    fn matches_dense_normal_equations() {
        let (m, n) = (120, 40);
        let mut rng = Lcg::new(5);
        let s = random_probes(m, n, n, &mut rng);
        let prior = full_prior(&s, m, n);
        let probe: Vec<f64> = (0..m).map(|_| rng.uniform()).collect();
        for rel in [1e-4, 1e-2, 1.0] {
            let (lambda, sol) = lambda_for(&prior, &probe, Eta::Relative(rel));
            let reference = dense_map_reference(&s, m, n, &probe, sol.eta);
            let scale = reference.iter().map(|x| x.abs()).fold(0.0, f64::max);
            for (a, b) in lambda.iter().zip(&reference) {
                assert!((a - b).abs() <= 1e-9 * scale, "η={rel}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn lambda_sums_to_one() {
        let (m, n) = (80, 15);
        let mut rng = Lcg::new(9);
        let s = random_probes(m, n, 6, &mut rng);
        let prior = full_prior(&s, m, n);
        let probe: Vec<f64> = (0..m).map(|_| 3.0 * rng.uniform()).collect();
        for eta in [Eta::Relative(0.0), Eta::Relative(0.1), Eta::Auto] {
            let (lambda, _) = lambda_for(&prior, &probe, eta);
            let scale: f64 = lambda.iter().map(|l| l.abs()).sum();
            assert!((lambda.iter().sum::<f64>() - 1.0).abs() < 1e-13 * (1.0 + scale), "{eta:?}");
        }
    }

    #[test]
    fn huge_eta_gives_the_mean() {
        let (m, n) = (60, 12);
        let mut rng = Lcg::new(2);
        let s = random_probes(m, n, 12, &mut rng);
        let prior = full_prior(&s, m, n);
        let probe: Vec<f64> = (0..m).map(|_| rng.uniform()).collect();
        let (lambda, _) = lambda_for(&prior, &probe, Eta::Relative(1e12));
        for l in lambda {
            assert!((l - 1.0 / n as f64).abs() < 1e-10);
        }
    }

    #[test]
    fn tiny_eta_reproduces_an_in_span_probe() {
        let (m, n) = (90, 20);
        let mut rng = Lcg::new(4);
        let s = random_probes(m, n, n, &mut rng);
        let prior = full_prior(&s, m, n);
        // A probe inside the affine span of the captures: Σ a_i S_i with Σ a_i = 1.
        let a: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.3).collect();
        let total: f64 = a.iter().sum();
        let a: Vec<f64> = a.iter().map(|x| x / total).collect();
        let mut probe = vec![0.0; m];
        for (i, ai) in a.iter().enumerate() {
            for r in 0..m {
                probe[r] += ai * s[i * m + r];
            }
        }
        let (lambda, _) = lambda_for(&prior, &probe, Eta::Relative(1e-14));
        let mut recon = vec![0.0; m];
        for (i, li) in lambda.iter().enumerate() {
            for r in 0..m {
                recon[r] += li * s[i * m + r];
            }
        }
        for (x, y) in recon.iter().zip(&probe) {
            assert!((x - y).abs() < 1e-8, "{x} vs {y}");
        }
    }

    #[test]
    fn second_pass_lifts_negative_probe_pixels() {
        let (m, n) = (100, 30);
        let mut rng = Lcg::new(21);
        let s: Vec<f64> = (0..m * n).map(|_| rng.uniform()).collect();
        let prior = full_prior(&s, m, n);
        // Capture 0 with every other pixel dark: out of the span, so the fit dips below zero there.
        let probe: Vec<f64> = (0..m).map(|r| if r % 2 == 0 { 0.0 } else { s[r] }).collect();
        let negative_energy = |second_pass| {
            let opts = MapOptions { eta: Eta::Relative(1e-8), second_pass };
            let sol = solve(&prior, &probe, &opts, &mut MapWorkspace::new(&prior)).unwrap();
            let lambda = sol.lambda(&prior);
            (0..m).map(|r| (0..n).map(|i| lambda[i] * s[i * m + r]).sum::<f64>().min(0.0).powi(2)).sum::<f64>()
        };
        let once = negative_energy(None);
        let twice = negative_energy(Some(0.1));
        assert!(once > 0.0, "the test probe must produce negative pixels");
        assert!(twice < once, "second pass: {twice} ≥ first pass {once}");
    }

    #[test]
    fn eta_parses() {
        assert_eq!("auto".parse::<Eta>(), Ok(Eta::Auto));
        assert_eq!("1e-3".parse::<Eta>(), Ok(Eta::Relative(1e-3)));
        assert!("-1".parse::<Eta>().is_err());
        assert!("NaN".parse::<Eta>().is_err());
    }
}
