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

/// [`loo_errors`] for many η and truncations of one prior: with `H_c = V_k F V_kᵀ`,
/// `[(I − H_c) G (I − H_c)]_jj = G_jj − 2 Σ_a V_ja f_a W_aj + Σ_ab V_ja f_a Γ_ab f_b V_jb`, where
/// `W = VᵀG` and `Γ = VᵀGV` are formed once (O(n² k)); each (k, η) then costs O(n k²) instead of
/// O(n³).
pub struct LooSystem<'a> {
    prior: &'a ChannelPrior,
    g_diag: Vec<f64>,
    /// `W = VᵀG`, row a contiguous (k × n).
    w: Vec<f64>,
    /// `Γ = VᵀGV` (k × k, row-major).
    gamma: Vec<f64>,
}

impl<'a> LooSystem<'a> {
    /// For the prior's components and the centred target Gram `gram` (n × n, row-major).
    pub fn new(prior: &'a ChannelPrior, gram: &[f64]) -> Self {
        let (n, k) = (prior.n, prior.rank());
        assert_eq!(gram.len(), n * n);
        let mut w = vec![0.0; k * n];
        for a in 0..k {
            let va = prior.v_col(a);
            let row = &mut w[a * n..(a + 1) * n];
            for (i, &v) in va.iter().enumerate() {
                if v != 0.0 {
                    row.iter_mut().zip(&gram[i * n..(i + 1) * n]).for_each(|(r, g)| *r += v * g);
                }
            }
        }
        let mut gamma = vec![0.0; k * k];
        for a in 0..k {
            for b in a..k {
                let v = super::dot(&w[a * n..(a + 1) * n], prior.v_col(b));
                gamma[a * k + b] = v;
                gamma[b * k + a] = v;
            }
        }
        LooSystem { prior, g_diag: (0..n).map(|j| gram[j * n + j]).collect(), w, gamma }
    }

    /// Per-capture leave-one-out squared errors of the prior truncated to its first `k`
    /// components, at absolute η (equal to [`loo_errors`] of `prior.truncated(k)`).
    pub fn errors(&self, k: usize, eta: f64) -> Vec<f64> {
        let (p, kk) = (self.prior, self.prior.rank());
        let (n, k) = (p.n, k.min(kk));
        let f: Vec<f64> = p.sigma[..k].iter().map(|s| s * s / (s * s + eta)).collect();
        let mut u = vec![0.0; k];
        (0..n)
            .map(|j| {
                let mut hjj = 1.0 / n as f64;
                let mut hg = 0.0;
                for a in 0..k {
                    let v = p.v_col(a)[j];
                    u[a] = v * f[a];
                    hjj += v * u[a];
                    hg += u[a] * self.w[a * n + j];
                }
                let hgh: f64 = (0..k).map(|a| u[a] * super::dot(&self.gamma[a * kk..a * kk + k], &u)).sum();
                let num = self.g_diag[j] - 2.0 * hg + hgh;
                num / ((1.0 - hjj) * (1.0 - hjj))
            })
            .collect()
    }
}

/// The relative η (over a log grid) that minimises the summed leave-one-out error of `grams`
/// (one per channel, with its prior).
pub fn choose_eta(channels: &[(&ChannelPrior, &[f64])], grid: &[f64]) -> (f64, f64) {
    let systems: Vec<LooSystem> = channels.iter().map(|(p, g)| LooSystem::new(p, g)).collect();
    eta_at_rank(&systems, usize::MAX, grid)
}

/// The relative η of `grid` with the least leave-one-out error summed over the channels'
/// `systems` truncated to rank `k`, and that error.
fn eta_at_rank(systems: &[LooSystem], k: usize, grid: &[f64]) -> (f64, f64) {
    let mut best = (f64::NAN, f64::INFINITY);
    for &rel in grid {
        let total: f64 = systems.iter().map(|s| s.errors(k, rel * s.prior.sigma[0].powi(2)).iter().sum::<f64>()).sum();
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

/// A rank of the prior with the η (relative to σ₁²) that the leave-one-out error prefers there,
/// and that error (summed over captures, pixels and channels).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RankPoint {
    pub rank: usize,
    pub eta: f64,
    pub loo: f64,
}

/// The ranks the joint choice tries, up to `max`: 4, 6, 8, 12, 16, 24, 32, 48, ... (each 1.5 or
/// 1.33 times the last) and `max` itself.
pub fn rank_grid(max: usize) -> Vec<usize> {
    let mut ranks = Vec::new();
    let mut k = 4usize;
    while k < max {
        ranks.push(k);
        k = if k.is_power_of_two() { k + k / 2 } else { k / 3 * 4 };
    }
    ranks.push(max.max(1));
    ranks
}

/// Share by which a rank's leave-one-out error may exceed the least before a smaller rank is
/// taken instead: factors of a smaller rank are smaller and relight faster, for the same fit.
pub const RANK_TIE: f64 = 0.005;

/// Rank and η chosen together: for each rank of `ranks` the η of [`session_grid`] with the least
/// leave-one-out error of the priors truncated there ([`loo_errors`]; exact at the full rank,
/// the standard approximation below it), then the smallest rank within [`RANK_TIE`] of the
/// least error. Returns the curve (one point per rank) and the choice.
pub fn choose_rank_eta(priors: &[ChannelPrior], raw: &[Vec<f64>], ranks: &[usize]) -> (Vec<RankPoint>, RankPoint) {
    let curve = rank_curve(priors, raw, ranks);
    let chosen = choose_on_curve(&curve).unwrap_or(RankPoint { rank: priors[0].rank(), eta: f64::NAN, loo: f64::NAN });
    (curve, chosen)
}

/// The point of `curve` the joint choice takes: the smallest rank within [`RANK_TIE`] of the
/// least error (`None` for an empty curve).
pub fn choose_on_curve(curve: &[RankPoint]) -> Option<RankPoint> {
    let least = curve.iter().map(|p| p.loo).fold(f64::INFINITY, f64::min);
    curve.iter().find(|p| p.loo <= least * (1.0 + RANK_TIE)).copied()
}

/// For each rank of `ranks`, the η of [`session_grid`] with the least leave-one-out error of the
/// priors truncated there, and that error.
pub fn rank_curve(priors: &[ChannelPrior], raw: &[Vec<f64>], ranks: &[usize]) -> Vec<RankPoint> {
    let n = priors[0].n;
    let centred: Vec<Vec<f64>> = raw.iter().map(|r| centre_gram(r, n)).collect();
    let systems: Vec<LooSystem> = priors.iter().zip(&centred).map(|(p, g)| LooSystem::new(p, g)).collect();
    let grid = session_grid();
    ranks
        .iter()
        .map(|&rank| {
            let (eta, loo) = eta_at_rank(&systems, rank, &grid);
            RankPoint { rank: priors.iter().map(|p| p.rank().min(rank)).max().unwrap_or(0), eta, loo }
        })
        .collect()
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
    fn the_factored_system_matches_the_direct_formula_at_every_truncation() {
        let (m, n, pixels) = (40, 18, 12);
        let mut rng = Lcg::new(8);
        let s = random_probes(m, n, n, &mut rng);
        let prior = prior_of(&s, m, n);
        let t: Vec<f64> = (0..n * pixels).map(|_| rng.normal()).collect();
        let raw: Vec<f64> = (0..n * n)
            .map(|ij| (0..pixels).map(|p| t[(ij / n) * pixels + p] * t[(ij % n) * pixels + p]).sum())
            .collect();
        let gram = centre_gram(&raw, n);
        let system = LooSystem::new(&prior, &gram);
        for k in [1, 4, 9, prior.rank()] {
            for rel in [1e-5, 1e-2, 0.5] {
                let eta = rel * prior.sigma[0].powi(2);
                let direct = loo_errors(&prior.truncated(k), &gram, eta);
                for (a, b) in system.errors(k, eta).iter().zip(&direct) {
                    assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-12), "k={k} η={rel}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn the_rank_grid_grows_by_half_and_ends_at_the_cap() {
        assert_eq!(rank_grid(149), vec![4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 149]);
        assert_eq!(rank_grid(64), vec![4, 6, 8, 12, 16, 24, 32, 48, 64]);
        assert_eq!(rank_grid(3), vec![3]);
        assert_eq!(rank_grid(0), vec![1]);
    }

    #[test]
    fn a_truncated_prior_is_the_prior_trained_at_that_rank() {
        let (m, n) = (50, 20);
        let s = random_probes(m, n, n, &mut Lcg::new(3));
        let full = prior_of(&s, m, n);
        let params = PriorParams { max_rank: 6, min_rel_sigma: 1e-12, ..PriorParams::default() };
        let six = ChannelPrior::train(&s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap();
        let cut = full.truncated(6);
        assert_eq!(cut.rank(), 6);
        for j in 0..6 {
            assert!((cut.sigma[j] - six.sigma[j]).abs() <= 1e-10 * six.sigma[0]);
            // Singular vectors agree up to sign.
            let d: f64 = cut.v_col(j).iter().zip(six.v_col(j)).map(|(a, b)| a * b).sum();
            assert!((d.abs() - 1.0).abs() < 1e-8, "component {j}: |v·v'| = {}", d.abs());
        }
        assert_eq!(full.truncated(500).rank(), full.rank());
    }

    /// Targets that see only the probes' two leading components (plus noise) are best relit at
    /// a low rank; targets that see every component, at the full rank. The full rank's point is
    /// the plain η choice.
    #[test]
    fn the_joint_choice_follows_what_the_targets_see() {
        let (m, n, pixels) = (60, 40, 30);
        let mut rng = Lcg::new(12);
        let s = random_probes(m, n, n, &mut rng);
        let prior = prior_of(&s, m, n);
        let gram_of = |t: &[f64]| -> Vec<f64> {
            (0..n * n)
                .map(|ij| (0..pixels).map(|p| t[(ij / n) * pixels + p] * t[(ij % n) * pixels + p]).sum())
                .collect()
        };
        let targets = |used: usize, noise: f64, rng: &mut Lcg| -> Vec<f64> {
            let map: Vec<f64> = (0..pixels * used).map(|_| rng.normal()).collect();
            (0..n)
                .flat_map(|i| {
                    let coords: Vec<f64> = (0..used).map(|j| prior.sigma[j] * prior.v_col(j)[i]).collect();
                    (0..pixels)
                        .map(|p| (0..used).map(|j| map[p * used + j] * coords[j]).sum::<f64>() + noise * rng.normal())
                        .collect::<Vec<_>>()
                })
                .collect()
        };
        let ranks = rank_grid(prior.rank());
        let low = gram_of(&targets(2, 0.05 * prior.sigma[1], &mut rng));
        let (curve, chosen) = choose_rank_eta(std::slice::from_ref(&prior), &[low], &ranks);
        assert_eq!(curve.len(), ranks.len());
        assert!(chosen.rank <= 8, "targets of two components chose rank {} ({curve:?})", chosen.rank);
        let all = gram_of(&targets(prior.rank(), 1e-3 * prior.sigma[prior.rank() - 1], &mut rng));
        let (curve, chosen) = choose_rank_eta(std::slice::from_ref(&prior), std::slice::from_ref(&all), &ranks);
        assert_eq!(chosen.rank, prior.rank(), "targets of every component ({curve:?})");
        let plain = session_eta(std::slice::from_ref(&prior), &[all]);
        assert_eq!(curve.last().map(|p| p.eta), Some(plain));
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
