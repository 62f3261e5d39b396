use super::*;
use crate::solver::testutil::{dense_free_reference, dense_map_reference, random_probes, Lcg};
use crate::solver::{PriorParams, PriorWorkspace};

fn full_prior(s: &[f64], m: usize, n: usize) -> ChannelPrior {
    let params = PriorParams { max_rank: n, min_rel_sigma: 1e-9, ..PriorParams::default() };
    ChannelPrior::train(s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap()
}

fn lambda_for(prior: &ChannelPrior, probe: &[f64], eta: Eta) -> (Vec<f64>, MapSolution) {
    let opts = MapOptions { eta, ..MapOptions::default() };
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
    for eta in [Eta::Relative(0.0), Eta::Relative(0.1), Eta::Gcv] {
        let (lambda, _) = lambda_for(&prior, &probe, eta);
        let scale: f64 = lambda.iter().map(|l| l.abs()).sum();
        assert!((lambda.iter().sum::<f64>() - 1.0).abs() < 1e-13 * (1.0 + scale), "{eta:?}");
    }
}

#[test]
fn a_scaled_solution_is_the_scaled_lambda_and_sums_to_the_scale() {
    let (m, n) = (80, 15);
    let mut rng = Lcg::new(11);
    let s = random_probes(m, n, 6, &mut rng);
    let prior = full_prior(&s, m, n);
    let probe: Vec<f64> = (0..m).map(|_| rng.uniform()).collect();
    let (lambda, sol) = lambda_for(&prior, &probe, Eta::Relative(0.01));
    for k in [0.0, 0.3, 1.0] {
        let scaled = sol.scaled(k);
        let got = scaled.lambda(&prior);
        for (a, b) in got.iter().zip(&lambda) {
            assert!((a - k * b).abs() < 1e-12, "k={k}: {a} vs {}", k * b);
        }
        assert!((scaled.mean_weight + scaled.c_sum - k).abs() < 1e-12);
        assert!((got.iter().sum::<f64>() - k).abs() < 1e-12);
        assert_eq!(scaled.eta, sol.eta);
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
        let opts = MapOptions { eta: Eta::Relative(1e-8), second_pass, ..MapOptions::default() };
        let sol = solve(&prior, &probe, &opts, &mut MapWorkspace::new(&prior)).unwrap();
        let lambda = sol.lambda(&prior);
        (0..m).map(|r| (0..n).map(|i| lambda[i] * s[i * m + r]).sum::<f64>().min(0.0).powi(2)).sum::<f64>()
    };
    let once = negative_energy(None);
    let twice = negative_energy(Some(0.1));
    assert!(once > 0.0, "the test probe must produce negative pixels");
    assert!(twice < once, "second pass: {twice} ≥ first pass {once}");
}

fn free_lambda(prior: &ChannelPrior, probe: &[f64], rel: f64) -> (Vec<f64>, MapSolution) {
    let opts = MapOptions { eta: Eta::Relative(rel), sum: SumRule::Free, ..MapOptions::default() };
    let sol = solve(prior, probe, &opts, &mut MapWorkspace::new(prior)).unwrap();
    (sol.lambda(prior), sol)
}

fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    let scale = b.iter().map(|x| x.abs()).fold(0.0, f64::max);
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= tol * scale, "{what}: {x} vs {y}");
    }
}

#[test]
fn free_sum_is_the_ridge_solve_over_the_raw_captures_at_full_rank() {
    let (m, n) = (90, 30);
    let mut rng = Lcg::new(21);
    let s = random_probes(m, n, n, &mut rng);
    let prior = full_prior(&s, m, n);
    assert_eq!(prior.rank(), n - 1);
    let unit: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| f64::from(u8::from(i == j))).collect()).collect();
    let probe: Vec<f64> = (0..m).map(|_| 2.5 * rng.uniform()).collect();
    for rel in [1e-4, 1e-2, 1.0] {
        let (lambda, sol) = free_lambda(&prior, &probe, rel);
        let reference = dense_free_reference(&s, m, n, &probe, sol.eta, &unit);
        assert_close(&lambda, &reference, 1e-8, &format!("η={rel}"));
        assert!((lambda.iter().sum::<f64>() - 1.0).abs() > 1e-3, "a probe 2.5× as bright must not keep Σλ = 1");
    }
}

#[test]
fn free_sum_at_truncated_rank_solves_over_the_mean_and_the_kept_components() {
    let (m, n) = (80, 25);
    let mut rng = Lcg::new(33);
    let s = random_probes(m, n, n, &mut rng);
    let params = PriorParams { max_rank: 7, min_rel_sigma: 1e-9, ..PriorParams::default() };
    let prior = ChannelPrior::train(&s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap();
    let mut basis = vec![vec![1.0 / (n as f64).sqrt(); n]];
    basis.extend((0..prior.rank()).map(|j| prior.v_col(j).to_vec()));
    let probe: Vec<f64> = (0..m).map(|_| 0.4 * rng.uniform()).collect();
    for rel in [1e-3, 0.1] {
        let (lambda, sol) = free_lambda(&prior, &probe, rel);
        let reference = dense_free_reference(&s, m, n, &probe, sol.eta, &basis);
        assert_close(&lambda, &reference, 1e-9, &format!("η={rel}"));
    }
}

#[test]
fn free_sum_scales_with_the_probe_and_the_sum_rule_does_not() {
    let (m, n) = (70, 20);
    let mut rng = Lcg::new(4);
    // Captures of equal power (each probe sums to 1), as a sweep of one spotlight gives.
    let mut s = random_probes(m, n, 8, &mut rng);
    for col in s.chunks_mut(m) {
        let total: f64 = col.iter().sum();
        col.iter_mut().for_each(|x| *x /= total);
    }
    let prior = full_prior(&s, m, n);
    // A captured probe at twice its power: the free solve gives twice its λ, and Σλ = 1
    // cannot reach it (every affine combination sums to 1).
    let probe: Vec<f64> = s[3 * m..4 * m].to_vec();
    let double: Vec<f64> = probe.iter().map(|x| 2.0 * x).collect();
    let (once, _) = free_lambda(&prior, &probe, 1e-3);
    let (twice, _) = free_lambda(&prior, &double, 1e-3);
    let expect: Vec<f64> = once.iter().map(|x| 2.0 * x).collect();
    assert_close(&twice, &expect, 1e-10, "free");
    let (one, _) = lambda_for(&prior, &double, Eta::Relative(1e-3));
    assert!((one.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let relit = |l: &[f64]| (0..m).map(|r| (0..n).map(|i| l[i] * s[i * m + r]).sum::<f64>()).collect::<Vec<_>>();
    let err = |l: &[f64]| relit(l).iter().zip(&double).map(|(a, b)| (a - b).powi(2)).sum::<f64>();
    assert!(err(&twice) < 0.01 * err(&one), "free {} against Σλ = 1 {}", err(&twice), err(&one));
}

#[test]
fn eta_parses() {
    assert_eq!("gcv".parse::<Eta>(), Ok(Eta::Gcv));
    let retired = "auto".parse::<Eta>().unwrap_err();
    assert!(retired.contains("retired") && retired.contains("gcv"), "{retired}");
    assert_eq!("1e-3".parse::<Eta>(), Ok(Eta::Relative(1e-3)));
    assert!("-1".parse::<Eta>().is_err());
    assert!("NaN".parse::<Eta>().is_err());
}
