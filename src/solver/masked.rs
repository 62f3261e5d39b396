//! MAP coefficients fitted on part of the probe only.
//!
//! A synthetic probe is only known on the ball: the crop's rim cells, where a photo shows the
//! background, are not part of the model. The MAP estimate restricted to the kept rows `W` of the
//! probe is, in the prior's coordinates `c` (eq. 14's `S̃ = S̄ + U_k c`),
//!
//! `c = argmin ‖W(S − S̄ − U_k c)‖² + η Σ_i c_i²/σ_i²  ⇒  (U_kᵀ W U_k + η diag(σ⁻²)) c = U_kᵀ W (S − S̄)`,
//!
//! a k × k system (Cholesky). With every row kept `U_kᵀU_k = I` and `c_i = σ_i²/(σ_i²+η) p_i`, the
//! unmasked solve; in both `d_i = c_i / (√n σ_i)` (eq. 16), so the factors relight it unchanged.

use super::{ChannelPrior, MapSolution, SolverError};

/// The kept rows of a prior's components and their Gram `U_Wᵀ U_W`, built once for many solves.
pub struct MaskedSystem<'a> {
    prior: &'a ChannelPrior,
    rows: Vec<usize>,
    /// `U_W` column by column (k columns of the kept rows).
    cols: Vec<Vec<f64>>,
    gram: Vec<f64>,
}

impl<'a> MaskedSystem<'a> {
    pub fn new(prior: &'a ChannelPrior, keep: &[bool]) -> Self {
        assert_eq!(keep.len(), prior.m);
        let k = prior.rank();
        let rows: Vec<usize> = (0..prior.m).filter(|&r| keep[r]).collect();
        let cols: Vec<Vec<f64>> = (0..k).map(|j| rows.iter().map(|&r| prior.u_col(j)[r]).collect()).collect();
        let mut gram = vec![0.0; k * k];
        for a in 0..k {
            for b in a..k {
                let v = super::dot(&cols[a], &cols[b]);
                gram[a * k + b] = v;
                gram[b * k + a] = v;
            }
        }
        MaskedSystem { prior, rows, cols, gram }
    }

    /// Solves for the probe `s` (m values) at `η = eta_relative · σ_1²`.
    pub fn solve(&self, s: &[f64], eta_relative: f64) -> Result<MapSolution, SolverError> {
        let prior = self.prior;
        assert_eq!(s.len(), prior.m);
        if let Some(&element) = self.rows.iter().find(|&&r| !s[r].is_finite()) {
            return Err(SolverError::NonFiniteProbe { element });
        }
        let k = prior.rank();
        let eta = eta_relative * prior.sigma[0] * prior.sigma[0];
        let centred: Vec<f64> = self.rows.iter().map(|&r| s[r] - prior.mean[r]).collect();
        let mut m = self.gram.clone();
        for a in 0..k {
            m[a * k + a] += eta / (prior.sigma[a] * prior.sigma[a]).max(f64::MIN_POSITIVE);
        }
        let rhs: Vec<f64> = self.cols.iter().map(|c| super::dot(c, &centred)).collect();
        let c = cholesky_solve(&mut m, &rhs, k).ok_or(SolverError::MaskedSingular)?;
        let sqrt_n = (prior.n as f64).sqrt();
        let d: Vec<f64> = c.iter().zip(&prior.sigma).map(|(ci, s)| ci / (sqrt_n * s)).collect();
        let c_sum: f64 = d.iter().zip(&prior.v_sum).map(|(d, v)| d * v).sum();
        Ok(MapSolution { d, c_sum, mean_weight: 1.0 - c_sum, eta, eta_relative })
    }
}

/// Solves for the probe `s` (m values) using only the rows where `keep` is true, at
/// `η = eta_relative · σ_1²` (see [`MaskedSystem`] for many solves).
pub fn solve_masked(
    prior: &ChannelPrior,
    s: &[f64],
    keep: &[bool],
    eta_relative: f64,
) -> Result<MapSolution, SolverError> {
    MaskedSystem::new(prior, keep).solve(s, eta_relative)
}

/// Solves `M x = b` for symmetric positive-definite `M` (row-major, overwritten by its factor).
fn cholesky_solve(m: &mut [f64], b: &[f64], k: usize) -> Option<Vec<f64>> {
    for j in 0..k {
        let mut d = m[j * k + j];
        for p in 0..j {
            d -= m[j * k + p] * m[j * k + p];
        }
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        let d = d.sqrt();
        m[j * k + j] = d;
        for i in j + 1..k {
            let mut v = m[i * k + j];
            for p in 0..j {
                v -= m[i * k + p] * m[j * k + p];
            }
            m[i * k + j] = v / d;
        }
    }
    let mut y = vec![0.0; k];
    for i in 0..k {
        y[i] = (b[i] - (0..i).map(|p| m[i * k + p] * y[p]).sum::<f64>()) / m[i * k + i];
    }
    let mut x = vec![0.0; k];
    for i in (0..k).rev() {
        x[i] = (y[i] - (i + 1..k).map(|p| m[p * k + i] * x[p]).sum::<f64>()) / m[i * k + i];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::map::{solve, MapOptions, MapWorkspace};
    use crate::solver::testutil::{random_probes_with_noise, Lcg};
    use crate::solver::{Eta, PriorParams, PriorWorkspace};

    fn prior(m: usize, n: usize, seed: u64) -> (ChannelPrior, Vec<f64>) {
        let mut rng = Lcg::new(seed);
        let s = random_probes_with_noise(m, n, n, 1e-3, &mut rng);
        let params = PriorParams { max_rank: n, min_rel_sigma: 1e-9, ..PriorParams::default() };
        (ChannelPrior::train(&s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap(), s)
    }

    #[test]
    fn keeping_every_row_is_the_plain_map_solve() {
        let (p, s) = prior(90, 20, 3);
        let probe: Vec<f64> = (0..90).map(|i| s[i] * 0.7 + s[90 + i] * 0.4 + 0.01 * (i as f64).sin()).collect();
        for eta in [1e-4, 1e-2, 0.5] {
            let want = solve(
                &p,
                &probe,
                &MapOptions { eta: Eta::Relative(eta), second_pass: None },
                &mut MapWorkspace::new(&p),
            )
            .unwrap();
            let got = solve_masked(&p, &probe, &[true; 90], eta).unwrap();
            for (a, b) in got.d.iter().zip(&want.d) {
                assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()), "{a} vs {b}");
            }
            assert!((got.mean_weight - want.mean_weight).abs() < 1e-9);
        }
    }

    #[test]
    fn dropped_rows_do_not_matter_and_kept_rows_are_fitted() {
        // A probe that is a capture on the kept rows and garbage on the others gives the capture's
        // coefficients at small η.
        let (p, s) = prior(80, 12, 11);
        let mut probe: Vec<f64> = s[3 * 80..4 * 80].to_vec();
        let keep: Vec<bool> = (0..80).map(|i| i % 5 != 0).collect();
        for (i, x) in probe.iter_mut().enumerate() {
            if !keep[i] {
                *x = 1e3;
            }
        }
        let sol = solve_masked(&p, &probe, &keep, 1e-10).unwrap();
        let lambda = sol.lambda(&p);
        for (i, l) in lambda.iter().enumerate() {
            let want = if i == 3 { 1.0 } else { 0.0 };
            assert!((l - want).abs() < 1e-5, "λ_{i} = {l}");
        }
    }
}
