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
        let (c, _) = self.coords(s, eta_relative)?;
        let sqrt_n = (prior.n as f64).sqrt();
        let d: Vec<f64> = c.iter().zip(&prior.sigma).map(|(ci, s)| ci / (sqrt_n * s)).collect();
        let c_sum: f64 = d.iter().zip(&prior.v_sum).map(|(d, v)| d * v).sum();
        let eta = eta_relative * prior.sigma[0] * prior.sigma[0];
        Ok(MapSolution { d, c_sum, mean_weight: 1.0 - c_sum, eta, eta_relative })
    }

    /// The misfit of the solution at `eta_relative` on the kept rows and the probe's energy there:
    /// `(‖W(S − S̄ − U_k c)‖², ‖W S‖²)`, the first as `‖r‖² − 2cᵀU_Wᵀr + cᵀ(U_WᵀU_W)c` with
    /// `r = W(S − S̄)`, so it counts the part of the probe outside the span too.
    pub fn misfit(&self, s: &[f64], eta_relative: f64) -> Result<(f64, f64), SolverError> {
        let (c, centred) = self.coords(s, eta_relative)?;
        let k = c.len();
        let r2 = super::dot(&centred, &centred);
        let cross: f64 = self.cols.iter().zip(&c).map(|(col, ci)| ci * super::dot(col, &centred)).sum();
        let quad: f64 = (0..k).map(|a| c[a] * (0..k).map(|b| self.gram[a * k + b] * c[b]).sum::<f64>()).sum();
        let energy: f64 = self.rows.iter().map(|&r| s[r] * s[r]).sum();
        Ok(((r2 - 2.0 * cross + quad).max(0.0), energy))
    }

    /// The prior coordinates `c` at `eta_relative`, and the centred kept rows `W(S − S̄)`.
    fn coords(&self, s: &[f64], eta_relative: f64) -> Result<(Vec<f64>, Vec<f64>), SolverError> {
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
        Ok((c, centred))
    }
}

/// η by Morozov's discrepancy principle, one η for all channels: a probe known only up to a
/// relative error `δ` (a rendered probe carries the calibrated model's misfit) should be fitted
/// no closer than that error, so η is the largest in `[lo, hi]` whose misfit stays within it,
///
/// `Σ_c ‖W(S_c − S̄_c − U_c c_c(η))‖² = δ² Σ_c ‖W S_c‖²`.
///
/// The misfit grows with η (Tikhonov), so the root is found by bisection on log η. A probe
/// misfitting more than `δ²` already at `lo` (far outside the span) gets `lo`; one within it even
/// at `hi` gets `hi`.
pub fn discrepancy_eta(
    systems: &[MaskedSystem],
    probes: &[Vec<f64>],
    delta2: f64,
    lo: f64,
    hi: f64,
) -> Result<f64, SolverError> {
    let excess = |eta: f64| -> Result<f64, SolverError> {
        let (mut misfit, mut energy) = (0.0, 0.0);
        for (sys, s) in systems.iter().zip(probes) {
            let (r, e) = sys.misfit(s, eta)?;
            misfit += r;
            energy += e;
        }
        Ok(misfit - delta2 * energy)
    };
    if excess(lo)? >= 0.0 {
        return Ok(lo);
    }
    if excess(hi)? <= 0.0 {
        return Ok(hi);
    }
    let (mut a, mut b) = (lo.ln(), hi.ln());
    for _ in 0..DISCREPANCY_STEPS {
        let mid = 0.5 * (a + b);
        if excess(mid.exp())? <= 0.0 {
            a = mid;
        } else {
            b = mid;
        }
    }
    Ok(a.exp())
}

/// Bisection steps on ln η: 40 halve a range of e^25 to 2e-11 in ln η.
const DISCREPANCY_STEPS: usize = 40;

/// Solves for the probe `s` (m values) using only the rows where `keep` is true, at
/// `η = eta_relative · σ_1²` (see [`MaskedSystem`] for many solves).
#[cfg(test)]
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
    super::chol::factor(m, k, 0.0)?;
    let mut x = b.to_vec();
    super::chol::apply(m, &mut x, k);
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
                &MapOptions { eta: Eta::Relative(eta), ..MapOptions::default() },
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
    #[test]
    fn misfit_is_the_residual_formed_row_by_row() {
        let (p, s) = prior(70, 15, 5);
        let probe: Vec<f64> =
            (0..70).map(|i| s[2 * 70 + i] * 0.6 + s[9 * 70 + i] * 0.5 + 0.02 * (i as f64).cos()).collect();
        let keep: Vec<bool> = (0..70).map(|i| i % 4 != 1).collect();
        let sys = MaskedSystem::new(&p, &keep);
        for eta in [1e-6, 1e-3, 0.2] {
            let sol = sys.solve(&probe, eta).unwrap();
            let sqrt_n = (p.n as f64).sqrt();
            let c: Vec<f64> = sol.d.iter().zip(&p.sigma).map(|(d, s)| d * sqrt_n * s).collect();
            let (mut want, mut energy) = (0.0, 0.0);
            for r in (0..70).filter(|&r| keep[r]) {
                let fit: f64 = p.mean[r] + (0..p.rank()).map(|j| p.u_col(j)[r] * c[j]).sum::<f64>();
                want += (probe[r] - fit).powi(2);
                energy += probe[r] * probe[r];
            }
            let (got, e) = sys.misfit(&probe, eta).unwrap();
            assert!((got - want).abs() < 1e-9 * (1.0 + want), "η {eta}: {got} vs {want}");
            assert!((e - energy).abs() < 1e-9 * energy);
        }
    }

    #[test]
    fn the_discrepancy_eta_fits_down_to_the_stated_error_and_no_further() {
        let (p, s) = prior(90, 20, 7);
        let keep = vec![true; 90];
        let sys = vec![MaskedSystem::new(&p, &keep)];
        let clean: Vec<f64> = (0..90).map(|i| 0.5 * s[4 * 90 + i] + 0.5 * s[11 * 90 + i]).collect();
        let energy: f64 = clean.iter().map(|x| x * x).sum();
        let (mut misfits, mut last) = (Vec::new(), -1.0);
        for delta in [0.005, 0.02, 0.08] {
            let eta = discrepancy_eta(&sys, std::slice::from_ref(&clean), delta * delta, 1e-9, 1e3).unwrap();
            let (r, e) = sys[0].misfit(&clean, eta).unwrap();
            assert!((e - energy).abs() < 1e-9 * energy);
            assert!((r / e - delta * delta).abs() < 1e-6 * delta * delta, "δ {delta}: misfit {} at η {eta}", r / e);
            assert!(eta > last, "a larger stated error allows a larger η");
            last = eta;
            misfits.push(r);
        }
        // The misfit only grows with η.
        let mut prev = 0.0;
        for eta in [1e-8, 1e-6, 1e-4, 1e-2, 1.0, 1e2] {
            let (r, _) = sys[0].misfit(&clean, eta).unwrap();
            assert!(r >= prev - 1e-12, "misfit fell from {prev} to {r} at η {eta}");
            prev = r;
        }
        // Bounds: a stated error of zero gives the lower end, a huge one the upper end.
        assert_eq!(discrepancy_eta(&sys, std::slice::from_ref(&clean), 0.0, 1e-9, 1e3).unwrap(), 1e-9);
        assert_eq!(discrepancy_eta(&sys, &[clean], 10.0, 1e-9, 1e3).unwrap(), 1e3);
    }
}
