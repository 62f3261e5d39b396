//! Leave-one-lighting-out error of the relit targets, in closed form.
//!
//! Relighting is ridge regression from probe space to target space with an unpenalised intercept:
//! the prediction for capture j from its own probe is `Ī + T_c H_c e_j` with the sample-space hat
//! matrix `H_c = V diag(f) Vᵀ`, `f_i = σ_i²/(σ_i² + η)` (= `w_i²/(w_i² + nη)`). With the intercept,
//! the full hat matrix is `H = 11ᵀ/n + H_c`, and the classic identity for linear smoothers gives the
//! leave-one-out residual exactly: `e_j^{(−j)} = e_j / (1 − H_jj)`. Summed over pixels, with the
//! centred target Gram matrix `G = T_cᵀ T_c`,
//!
//! `LOO_j(η) = [(I − H_c) G (I − H_c)]_jj / (1 − 1/n − (H_c)_jj)²`.
//!
//! It is exact when the held-out fit uses the same penalty `nη` (i.e. `η' = nη/(n−1)` with n − 1
//! captures) and the prior keeps every component; with truncation it is the standard approximation.
//! Each η costs O(n³).

use super::ChannelPrior;

/// `G = C TᵀT C` with `C = I − 11ᵀ/n`, from the uncentred Gram `TᵀT` (n × n, row-major).
pub fn centre_gram(raw: &[f64], n: usize) -> Vec<f64> {
    assert_eq!(raw.len(), n * n);
    let row_mean: Vec<f64> = (0..n).map(|i| raw[i * n..(i + 1) * n].iter().sum::<f64>() / n as f64).collect();
    let total_mean = row_mean.iter().sum::<f64>() / n as f64;
    let mut g = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            g[i * n + j] = raw[i * n + j] - row_mean[i] - row_mean[j] + total_mean;
        }
    }
    g
}

/// Per-capture leave-one-out squared errors (summed over the target's pixels) at absolute η.
pub fn loo_errors(prior: &ChannelPrior, gram: &[f64], eta: f64) -> Vec<f64> {
    let n = prior.n;
    assert_eq!(gram.len(), n * n);
    let f: Vec<f64> = prior.sigma.iter().map(|s| s * s / (s * s + eta)).collect();
    // R = I − V diag(f) Vᵀ, symmetric, row-major.
    let mut r = vec![0.0; n * n];
    for a in 0..n {
        for b in 0..n {
            let h: f64 = (0..prior.rank()).map(|j| prior.v_col(j)[a] * f[j] * prior.v_col(j)[b]).sum();
            r[a * n + b] = if a == b { 1.0 - h } else { -h };
        }
    }
    // M = G R; LOO numerator_j = Σ_a R_ja M_aj.
    let mut m = vec![0.0; n * n];
    for a in 0..n {
        for c in 0..n {
            let g = gram[a * n + c];
            if g != 0.0 {
                let (dst, src) = (&mut m[a * n..(a + 1) * n], &r[c * n..(c + 1) * n]);
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += g * s;
                }
            }
        }
    }
    (0..n)
        .map(|j| {
            let num: f64 = (0..n).map(|a| r[j * n + a] * m[a * n + j]).sum();
            let hjj = 1.0 / n as f64 + (1.0 - r[j * n + j]);
            num / ((1.0 - hjj) * (1.0 - hjj))
        })
        .collect()
}

/// The relative η (over a log grid) that minimises the summed leave-one-out error of `grams`
/// (one per channel, with its prior).
pub fn choose_eta(channels: &[(&ChannelPrior, &[f64])], grid: &[f64]) -> (f64, f64) {
    let mut best = (f64::NAN, f64::INFINITY);
    for &rel in grid {
        let total: f64 = channels
            .iter()
            .map(|(prior, g)| loo_errors(prior, g, rel * prior.sigma[0].powi(2)).iter().sum::<f64>())
            .sum();
        if total < best.1 {
            best = (rel, total);
        }
    }
    best
}

/// `count` points from `lo` to `hi`, evenly spaced in log.
pub fn log_grid(lo: f64, hi: f64, count: usize) -> Vec<f64> {
    let (a, b) = (lo.ln(), hi.ln());
    (0..count).map(|i| (a + (b - a) * i as f64 / (count.max(2) - 1) as f64).exp()).collect()
}

/// The η grid the session's leave-one-out choice searches (relative to σ₁²): the pseudo-inverse
/// corner below 1e-6 is left out, as it only wins when a capture is repeated.
pub fn session_grid() -> Vec<f64> {
    log_grid(1e-6, 1.0, 25)
}

/// The η (relative to σ₁²) that minimises the closed-form leave-one-out error over the captures,
/// from the uncentred target Gram `raw` (per channel).
pub fn session_eta(priors: &[ChannelPrior], raw: &[Vec<f64>]) -> f64 {
    let n = priors[0].n;
    let centred: Vec<Vec<f64>> = raw.iter().map(|r| centre_gram(r, n)).collect();
    let chans: Vec<(&ChannelPrior, &[f64])> = priors.iter().zip(&centred).map(|(p, g)| (p, g.as_slice())).collect();
    choose_eta(&chans, &session_grid()).0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solver::map::{solve, MapOptions, MapWorkspace};
    use crate::solver::testutil::{random_probes, Lcg};
    use crate::solver::{Eta, PriorParams, PriorWorkspace};

    fn prior_of(s: &[f64], m: usize, n: usize) -> ChannelPrior {
        let params = PriorParams { max_rank: n, min_rel_sigma: 1e-12, ..PriorParams::default() };
        ChannelPrior::train(s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap()
    }

    #[test]
    fn closed_form_matches_brute_force_leave_one_out() {
        let (m, n, pixels) = (60, 14, 25);
        let mut rng = Lcg::new(77);
        let s = random_probes(m, n, n, &mut rng);
        // Targets: a fixed random linear map of the probes plus independent noise.
        let map: Vec<f64> = (0..pixels * m).map(|_| rng.normal()).collect();
        let t: Vec<f64> = (0..n)
            .flat_map(|i| {
                let probe = &s[i * m..(i + 1) * m];
                let noise: Vec<f64> = (0..pixels).map(|_| 0.1 * rng.normal()).collect();
                (0..pixels)
                    .map(|p| (0..m).map(|r| map[p * m + r] * probe[r]).sum::<f64>() + noise[p])
                    .collect::<Vec<_>>()
            })
            .collect();
        let prior = prior_of(&s, m, n);
        let eta = 0.05 * prior.sigma[0].powi(2);
        let raw: Vec<f64> = (0..n * n)
            .map(|ij| (0..pixels).map(|p| t[(ij / n) * pixels + p] * t[(ij % n) * pixels + p]).sum())
            .collect();
        let closed = loo_errors(&prior, &centre_gram(&raw, n), eta);
        for j in 0..n {
            let keep: Vec<usize> = (0..n).filter(|&i| i != j).collect();
            let s_minus: Vec<f64> = keep.iter().flat_map(|&i| s[i * m..(i + 1) * m].to_vec()).collect();
            let p_minus = prior_of(&s_minus, m, n - 1);
            let eta_minus = eta * n as f64 / (n - 1) as f64;
            let opts = MapOptions { eta: Eta::Relative(eta_minus / p_minus.sigma[0].powi(2)), ..MapOptions::default() };
            let sol = solve(&p_minus, &s[j * m..(j + 1) * m], &opts, &mut MapWorkspace::new(&p_minus)).unwrap();
            let lambda = sol.lambda(&p_minus);
            let err: f64 = (0..pixels)
                .map(|p| {
                    let pred: f64 = keep.iter().zip(&lambda).map(|(&i, l)| l * t[i * pixels + p]).sum();
                    (pred - t[j * pixels + p]).powi(2)
                })
                .sum();
            assert!(
                (err - closed[j]).abs() <= 1e-7 * err.max(1e-12),
                "capture {j}: brute {err} vs closed {}",
                closed[j]
            );
        }
    }

    #[test]
    fn centred_gram_has_zero_row_sums() {
        let n = 5;
        let raw: Vec<f64> = (0..n * n).map(|ij| ((ij / n) * (ij % n)) as f64 + 1.0).collect();
        let g = centre_gram(&raw, n);
        for i in 0..n {
            assert!(g[i * n..(i + 1) * n].iter().sum::<f64>().abs() < 1e-12);
        }
    }
}
