//! λ without the captures that clipped at a pixel (one colour channel).
//!
//! A clipped target value records "at least white", not the light, so a pixel that clipped in the
//! captures `S` is relit from the MAP estimate with those captures left out: `λ_S = 0`, the rest
//! solving the same problem. In λ space the MAP of [`super::map`] is (with `A = [S_1 − S̄ …]`
//! truncated to the prior's rank, `A_k = U_k W_k V_kᵀ`, `r = S − S̄` and `α = nη`)
//!
//! `λ = argmin ‖A_k λ − r‖² + α ‖λ‖²  subject to  1ᵀλ = 1`
//!
//! (for `1ᵀλ = 1`, `‖A_k λ − r‖² = ‖Σ λ_i S_i − S‖²` on the kept span and `‖λ‖² = ‖c̃‖² + 1/n`).
//! Its Hessian is `K = A_kᵀA_k + αI`. Adding the constraints `E_Sᵀλ = 0` to a solution under
//! `1ᵀλ = 1` moves it by
//!
//! `λ' = λ − M E_S (E_Sᵀ M E_S)⁻¹ λ_S,   M = K⁻¹ − K⁻¹1 (1ᵀK⁻¹1)⁻¹ 1ᵀK⁻¹`,
//!
//! the projected inverse (block elimination of the bordered system). Because `V_k ⊥ 1`,
//! `K⁻¹1 = 1/α` and, up to the factor `1/α` that cancels,
//!
//! `α M = I − 11ᵀ/n − V_k F V_kᵀ,   F = diag(σ_j² / (σ_j² + η))`,
//!
//! which is `I − 11ᵀ/n − H` with `H` the hat matrix of [`super::loo`]. So a restricted solve costs
//! `|S|` columns of an n × n matrix and a `|S| × |S|` Cholesky, and with `S` empty it is the MAP
//! itself: pixels that clip nowhere are relit exactly as the low-rank factors relight them.
//! `αM` is positive definite on vectors that are not multiples of `1` whenever `η > 0`, so the
//! small system is solvable for any `S` short of every capture.

use super::{chol, ChannelPrior};

/// `αM` for one channel at one η, built once for many clipping patterns.
pub struct Restriction {
    n: usize,
    /// `αM`, n × n row-major (symmetric).
    m: Vec<f64>,
}

/// Why a restricted solve has no answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RestrictError {
    #[error("every capture clipped at this pixel: no capture is left to relight it from")]
    NoneLeft,
    #[error("the restricted system is singular (η = 0 with a full-rank prior)")]
    Singular,
}

impl Restriction {
    /// The projected inverse at absolute `eta` (`η = σ_N²`, as in [`super::MapSolution::eta`]).
    pub fn new(prior: &ChannelPrior, eta: f64) -> Self {
        let n = prior.n;
        let inv_n = 1.0 / n as f64;
        let f: Vec<f64> = prior.sigma.iter().map(|s| s * s / (s * s + eta)).collect();
        let mut m = vec![0.0; n * n];
        for a in 0..n {
            for b in a..n {
                let mut h = 0.0;
                for (j, fj) in f.iter().enumerate() {
                    let v = prior.v_col(j);
                    h += fj * v[a] * v[b];
                }
                let val = if a == b { 1.0 } else { 0.0 } - inv_n - h;
                m[a * n + b] = val;
                m[b * n + a] = val;
            }
        }
        Restriction { n, m }
    }

    /// Captures this restriction is over.
    pub fn n(&self) -> usize {
        self.n
    }

    /// `λ'` into `out`: `λ` with the captures `excluded` (distinct, ascending or not) left out.
    #[cfg(test)]
    pub fn restrict(&self, lambda: &[f64], excluded: &[u16], out: &mut [f64]) -> Result<(), RestrictError> {
        let n = self.n;
        assert_eq!(lambda.len(), n);
        assert_eq!(out.len(), n);
        out.copy_from_slice(lambda);
        let s: Vec<usize> = excluded.iter().map(|&i| usize::from(i)).collect();
        if s.is_empty() {
            return Ok(());
        }
        if s.len() >= n {
            return Err(RestrictError::NoneLeft);
        }
        let q = s.len();
        // G = E_Sᵀ (αM) E_S, then G y = λ_S by Cholesky.
        let mut g: Vec<f64> = Vec::with_capacity(q * q);
        for &a in &s {
            g.extend(s.iter().map(|&b| self.m[a * n + b]));
        }
        let mut y: Vec<f64> = s.iter().map(|&i| lambda[i]).collect();
        chol::factor(&mut g, q, MIN_PIVOT).ok_or(RestrictError::Singular)?;
        chol::apply(&g, &mut y, q);
        for (&a, ya) in s.iter().zip(&y) {
            let col = &self.m[a * n..(a + 1) * n];
            for (o, mv) in out.iter_mut().zip(col) {
                *o -= ya * mv;
            }
        }
        // λ'_S is zero in exact arithmetic; make it exactly so.
        for &i in &s {
            out[i] = 0.0;
        }
        Ok(())
    }

    /// The predictors of the excluded captures from the others: `out` (n × |S|, column a for
    /// capture `excluded[a]`) is `P = −(αM) E_S (E_Sᵀ αM E_S)⁻¹` with the rows of S set to zero,
    /// so `P_aᵀ I` predicts capture `s_a`'s value from the captures outside S (the restricted
    /// solve for that capture's own probe, whose MAP weights are `e_i − αM e_i`). With those
    /// predictions in place of the excluded values, `λ` relights exactly as `λ'` does:
    /// `Σ_{j∉S} λ_j I_j + Σ_a λ_{s_a} (P_aᵀ I) = λ'ᵀ I` (the tests hold it to `λ'` computed directly).
    pub fn predictors(&self, excluded: &[u16], out: &mut [f64]) -> Result<(), RestrictError> {
        let n = self.n;
        let s: Vec<usize> = excluded.iter().map(|&i| usize::from(i)).collect();
        let q = s.len();
        assert_eq!(out.len(), n * q);
        if q >= n {
            return Err(RestrictError::NoneLeft);
        }
        let mut g: Vec<f64> = Vec::with_capacity(q * q);
        for &a in &s {
            g.extend(s.iter().map(|&b| self.m[a * n + b]));
        }
        chol::factor(&mut g, q, MIN_PIVOT).ok_or(RestrictError::Singular)?;
        out.iter_mut().for_each(|x| *x = 0.0);
        let mut y = vec![0.0; q];
        for a in 0..q {
            y.iter_mut().enumerate().for_each(|(b, v)| *v = if a == b { 1.0 } else { 0.0 });
            chol::apply(&g, &mut y, q);
            let col = &mut out[a * n..(a + 1) * n];
            for (&b, yb) in s.iter().zip(&y) {
                for (o, mv) in col.iter_mut().zip(&self.m[b * n..(b + 1) * n]) {
                    *o -= yb * mv;
                }
            }
            for &i in &s {
                col[i] = 0.0;
            }
        }
        Ok(())
    }
    /// The excluded captures' values less their predictions from the others, without forming
    /// the predictors: with `P` as in [`Restriction::predictors`], `v_S − Pᵀv = G⁻¹ (αM v)_S`,
    /// `G = E_Sᵀ αM E_S` (the rows of `αM v` outside S carry the prediction, those in S the
    /// held-out values; the leave-group-out residual `(I − H)_SS⁻¹ e_S` of [`super::loo`] in
    /// this form). `O(|S| n + |S|³)` per call against `O(|S|² n)` for the predictors.
    pub fn shortfall(&self, excluded: &[u16], values: &[f32], out: &mut Vec<f64>) -> Result<(), RestrictError> {
        let n = self.n;
        assert_eq!(values.len(), n);
        let q = excluded.len();
        if q >= n {
            return Err(RestrictError::NoneLeft);
        }
        let mut g: Vec<f64> = Vec::with_capacity(q * q);
        out.clear();
        for &a in excluded {
            let row = &self.m[usize::from(a) * n..(usize::from(a) + 1) * n];
            g.extend(excluded.iter().map(|&b| row[usize::from(b)]));
            out.push(row.iter().zip(values).map(|(m, &v)| m * f64::from(v)).sum());
        }
        chol::factor(&mut g, q, MIN_PIVOT).ok_or(RestrictError::Singular)?;
        chol::apply(&g, out, q);
        Ok(())
    }
}

/// Pivots below this make a restricted system singular: `αM`'s entries lie in [−1, 1].
const MIN_PIVOT: f64 = 1e-12;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::map::{self, MapOptions, MapWorkspace};
    use crate::solver::testutil::{gauss_solve, random_probes, Lcg};
    use crate::solver::{Eta, PcaMethod, PriorParams, PriorWorkspace};

    /// The restricted problem solved another way: the bordered system of
    /// `min ‖A_R λ_R − r‖² + α‖λ_R‖², 1ᵀλ_R = 1` over the kept captures R only, with `A_k`
    /// rebuilt from the prior as `√n U_k diag(σ) V_kᵀ` and `r` its projection.
    fn brute_force(prior: &ChannelPrior, probe: &[f64], eta: f64, excluded: &[usize]) -> Vec<f64> {
        let (m, n, k) = (prior.m, prior.n, prior.rank());
        let sqrt_n = (n as f64).sqrt();
        let a = |r: usize, i: usize| -> f64 {
            (0..k).map(|j| sqrt_n * prior.u_col(j)[r] * prior.sigma[j] * prior.v_col(j)[i]).sum()
        };
        let a_full: Vec<Vec<f64>> = (0..m).map(|r| (0..n).map(|i| a(r, i)).collect()).collect();
        let centred: Vec<f64> = probe.iter().zip(&prior.mean).map(|(s, mu)| s - mu).collect();
        let kept: Vec<usize> = (0..n).filter(|i| !excluded.contains(i)).collect();
        let q = kept.len();
        let alpha = n as f64 * eta;
        let mut sys = vec![vec![0.0; q + 2]; q + 1];
        for (x, &i) in kept.iter().enumerate() {
            for (y, &j) in kept.iter().enumerate() {
                sys[x][y] = (0..m).map(|r| a_full[r][i] * a_full[r][j]).sum::<f64>() + if x == y { alpha } else { 0.0 };
            }
            sys[x][q] = 1.0;
            sys[q][x] = 1.0;
            sys[x][q + 1] = (0..m).map(|r| a_full[r][i] * centred[r]).sum();
        }
        sys[q][q + 1] = 1.0;
        let sol = gauss_solve(sys);
        let mut lambda = vec![0.0; n];
        for (x, &i) in kept.iter().enumerate() {
            lambda[i] = sol[x];
        }
        lambda
    }

    fn setup(n: usize, rank: usize, max_rank: usize, seed: u64) -> (ChannelPrior, Vec<f64>) {
        let m = 40;
        let mut rng = Lcg::new(seed);
        let s = random_probes(m, n + 1, rank, &mut rng);
        let params = PriorParams { method: PcaMethod::Gram, max_rank, ..PriorParams::default() };
        let prior = ChannelPrior::train(&s[..m * n], m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap();
        (prior, s[m * n..].to_vec())
    }

    fn map_lambda(prior: &ChannelPrior, probe: &[f64], eta_rel: f64) -> (Vec<f64>, f64) {
        let opts = MapOptions { eta: Eta::Relative(eta_rel), ..MapOptions::default() };
        let sol = map::solve(prior, probe, &opts, &mut MapWorkspace::new(prior)).unwrap();
        (sol.lambda(prior), sol.eta)
    }

    #[test]
    fn restricted_lambda_equals_the_solve_without_those_captures() {
        // Full rank (k = n − 1) and truncated (k = 6), several patterns each.
        for (max_rank, seed) in [(64, 3), (6, 4)] {
            let (prior, probe) = setup(14, 9, max_rank, seed);
            let (lambda, eta) = map_lambda(&prior, &probe, 1e-3);
            let r = Restriction::new(&prior, eta);
            let mut out = vec![0.0; prior.n];
            for excluded in [vec![], vec![3usize], vec![0, 13], vec![2, 5, 7, 11], (0..12).collect::<Vec<_>>()] {
                let ex16: Vec<u16> = excluded.iter().map(|&i| i as u16).collect();
                r.restrict(&lambda, &ex16, &mut out).unwrap();
                let want = brute_force(&prior, &probe, eta, &excluded);
                let scale = want.iter().map(|x| x.abs()).fold(0.0, f64::max);
                for (i, (a, b)) in out.iter().zip(&want).enumerate() {
                    assert!((a - b).abs() <= 1e-8 * scale.max(1.0), "k={max_rank} S={excluded:?} λ'_{i}: {a} vs {b}");
                }
                assert!((out.iter().sum::<f64>() - 1.0).abs() < 1e-10, "Σλ' = 1");
                assert!(excluded.iter().all(|&i| out[i] == 0.0));
            }
        }
    }

    #[test]
    fn predicting_the_excluded_captures_then_relighting_with_lambda_is_the_restricted_solve() {
        let (prior, probe) = setup(12, 7, 64, 5);
        let (lambda, eta) = map_lambda(&prior, &probe, 1e-3);
        let r = Restriction::new(&prior, eta);
        let mut rng = Lcg::new(77);
        let values: Vec<f64> = (0..12).map(|_| rng.uniform()).collect();
        for excluded in [vec![4u16], vec![0, 3, 9], vec![1, 2, 5, 6, 7]] {
            let q = excluded.len();
            let mut p = vec![0.0; 12 * q];
            r.predictors(&excluded, &mut p).unwrap();
            let mut restricted = vec![0.0; 12];
            r.restrict(&lambda, &excluded, &mut restricted).unwrap();
            let want: f64 = restricted.iter().zip(&values).map(|(l, v)| l * v).sum();
            let mut got: f64 =
                (0..12).filter(|i| !excluded.contains(&(*i as u16))).map(|i| lambda[i] * values[i]).sum();
            for (a, &s) in excluded.iter().enumerate() {
                let col = &p[a * 12..(a + 1) * 12];
                assert!(excluded.iter().all(|&i| col[usize::from(i)] == 0.0), "a prediction uses no excluded capture");
                got += lambda[usize::from(s)] * col.iter().zip(&values).map(|(w, v)| w * v).sum::<f64>();
            }
            assert!((got - want).abs() < 1e-10, "S={excluded:?}: {got} vs {want}");
        }
    }

    #[test]
    fn nothing_excluded_is_the_map_itself_and_everything_excluded_is_refused() {
        let (prior, probe) = setup(10, 5, 64, 8);
        let (lambda, eta) = map_lambda(&prior, &probe, 1e-2);
        let r = Restriction::new(&prior, eta);
        let mut out = vec![0.0; 10];
        r.restrict(&lambda, &[], &mut out).unwrap();
        assert_eq!(out, lambda);
        let all: Vec<u16> = (0..10).collect();
        assert_eq!(r.restrict(&lambda, &all, &mut out), Err(RestrictError::NoneLeft));
        // Leaving one capture: λ' is that capture alone.
        let nine: Vec<u16> = (1..10).collect();
        r.restrict(&lambda, &nine, &mut out).unwrap();
        assert!((out[0] - 1.0).abs() < 1e-9 && out[1..].iter().all(|&x| x == 0.0), "{out:?}");
    }

    #[test]
    fn a_full_rank_prior_at_eta_zero_is_singular_not_garbage() {
        let (prior, probe) = setup(8, 8, 64, 9);
        let (lambda, _) = map_lambda(&prior, &probe, 0.0);
        let r = Restriction::new(&prior, 0.0);
        let mut out = vec![0.0; 8];
        assert_eq!(r.restrict(&lambda, &[1, 2], &mut out), Err(RestrictError::Singular));
    }

    #[test]
    fn the_shortfall_is_the_value_less_its_prediction() {
        let (prior, _) = setup(12, 7, 5, 6);
        let r = Restriction::new(&prior, 1e-3 * prior.sigma[0] * prior.sigma[0]);
        let mut rng = Lcg::new(78);
        let values: Vec<f32> = (0..12).map(|_| rng.uniform() as f32).collect();
        let mut got = Vec::new();
        for excluded in [vec![4u16], vec![0, 3, 9], vec![1, 2, 5, 6, 7]] {
            let q = excluded.len();
            let mut p = vec![0.0; 12 * q];
            r.predictors(&excluded, &mut p).unwrap();
            r.shortfall(&excluded, &values, &mut got).unwrap();
            assert_eq!(got.len(), q);
            for (a, &s) in excluded.iter().enumerate() {
                let pred: f64 = p[a * 12..(a + 1) * 12].iter().zip(&values).map(|(w, &v)| w * f64::from(v)).sum();
                let want = f64::from(values[usize::from(s)]) - pred;
                assert!((got[a] - want).abs() < 1e-10, "S={excluded:?} capture {s}: {} vs {want}", got[a]);
            }
        }
        let all: Vec<u16> = (0..12).collect();
        assert_eq!(r.shortfall(&all, &values, &mut got), Err(RestrictError::NoneLeft));
    }
}
