use super::*;
use crate::solver::masked::MaskedSystem;
use crate::solver::testutil::{random_probes, Lcg};
use crate::solver::{PriorParams, PriorWorkspace};

fn full_prior(s: &[f64], m: usize, n: usize) -> ChannelPrior {
    let params = PriorParams { max_rank: n, min_rel_sigma: 1e-9, ..PriorParams::default() };
    ChannelPrior::train(s, m, n, &params, &mut PriorWorkspace::new(m, n)).unwrap()
}

fn opts(eta: f64, sum: SumRule) -> MapOptions {
    MapOptions { eta: Eta::Relative(eta), second_pass: None, sum }
}

/// `P λ` from the raw probes (m × n, column-major): the reconstruction computed another way.
fn reconstruct(s: &[f64], m: usize, lambda: &[f64]) -> Vec<f64> {
    (0..m).map(|r| lambda.iter().enumerate().map(|(i, l)| l * s[i * m + r]).sum()).collect()
}

/// The censored objective of a solution, from `λ` and the raw probes: the squared misfit of the
/// rows below `level` as values, of the rows at or above it only where the fit falls short, plus
/// the prior's `nη‖d‖²`.
fn censored_objective(s: &[f64], m: usize, prior: &ChannelPrior, probe: &[f64], level: f64, sol: &MapSolution) -> f64 {
    let fit = reconstruct(s, m, &sol.lambda(prior));
    let misfit: f64 =
        fit.iter().zip(probe).map(|(f, v)| if *v >= level { (v - f).max(0.0).powi(2) } else { (v - f).powi(2) }).sum();
    misfit + prior.n as f64 * sol.eta * sol.d.iter().map(|d| d * d).sum::<f64>()
}

/// A probe three fifths brighter than capture 2, clipped at the level its 6th brightest row
/// has: `(clipped probe, truth, level)`.
fn clipped_probe(s: &[f64], m: usize, bright: usize) -> (Vec<f64>, Vec<f64>, f64) {
    let truth: Vec<f64> = (0..m).map(|r| 1.6 * s[2 * m + r]).collect();
    let mut sorted = truth.clone();
    sorted.sort_by(|a, b| b.total_cmp(a));
    let level = sorted[bright - 1];
    (truth.iter().map(|v| v.min(level)).collect(), truth, level)
}

#[test]
fn the_ridge_system_over_all_rows_is_the_closed_form_map() {
    let (m, n) = (90, 20);
    let mut rng = Lcg::new(3);
    let s = random_probes(m, n, 8, &mut rng);
    let prior = full_prior(&s, m, n);
    let probe: Vec<f64> = (0..m).map(|_| 1.3 * rng.uniform()).collect();
    for sum in [SumRule::One, SumRule::Free] {
        for rel in [1e-6, 1e-3, 0.1] {
            let closed = map::solve(&prior, &probe, &opts(rel, sum), &mut MapWorkspace::new(&prior)).unwrap();
            let system = System::new(&prior, &probe, sum, rel).unwrap();
            let ridge = system.solution(&system.solve_without(&[]).unwrap(), rel);
            let scale = closed.d.iter().map(|x| x.abs()).fold(1e-12, f64::max);
            for (a, b) in ridge.d.iter().zip(&closed.d) {
                assert!((a - b).abs() <= 1e-8 * scale, "{sum:?} η={rel}: {a} vs {b}");
            }
            assert!((ridge.mean_weight - closed.mean_weight).abs() < 1e-8, "{sum:?} η={rel}");
        }
    }
}

#[test]
fn the_censored_solve_is_the_best_of_every_choice_of_bounds_to_drop() {
    // Brute force: each subset F of the bounded rows, dropped (the masked solve, written apart),
    // scored by the censored objective computed from λ and the raw probes; the minimum over all
    // 2⁶ subsets is the censored minimum, since the active set at the minimum is one of them.
    let (m, n, bright) = (80, 14, 6);
    let mut rng = Lcg::new(17);
    let s = random_probes(m, n, 6, &mut rng);
    let prior = full_prior(&s, m, n);
    let (probe, _, level) = clipped_probe(&s, m, bright);
    let rows: Vec<usize> = (0..m).filter(|&r| probe[r] >= level).collect();
    assert_eq!(rows.len(), bright);
    for rel in [1e-4, 1e-2] {
        let got =
            solve_bounded(&prior, &probe, level, &opts(rel, SumRule::One), &mut MapWorkspace::new(&prior)).unwrap();
        assert!(got.converged && got.bounded == bright, "{got:?}");
        let got_f = censored_objective(&s, m, &prior, &probe, level, &got.solution);
        let mut best = (f64::INFINITY, 0u32);
        for subset in 0u32..1 << bright {
            let keep: Vec<bool> =
                (0..m).map(|r| rows.iter().position(|&b| b == r).is_none_or(|i| subset & (1 << i) == 0)).collect();
            let sol = MaskedSystem::new(&prior, &keep).solve(&probe, rel).unwrap();
            let f = censored_objective(&s, m, &prior, &probe, level, &sol);
            if f < best.0 {
                best = (f, subset);
            }
        }
        assert!((got_f - best.0).abs() <= 1e-9 * best.0.max(1e-12), "η={rel}: {got_f} vs brute force {}", best.0);
        assert_eq!(got.raised, best.1.count_ones() as usize, "η={rel}");
        assert!(got.raised > 0, "η={rel}: the clipped rows should be fitted above the clip");
    }
}

#[test]
fn a_clipped_probe_is_fitted_brighter_than_its_clip_and_closer_to_the_truth() {
    let (m, n) = (120, 30);
    let mut rng = Lcg::new(29);
    let s = random_probes(m, n, 10, &mut rng);
    let prior = full_prior(&s, m, n);
    let (probe, truth, level) = clipped_probe(&s, m, 15);
    let rel = 1e-6;
    for sum in [SumRule::One, SumRule::Free] {
        let o = opts(rel, sum);
        let plain = map::solve(&prior, &probe, &o, &mut MapWorkspace::new(&prior)).unwrap();
        let got = solve_bounded(&prior, &probe, level, &o, &mut MapWorkspace::new(&prior)).unwrap();
        let err = |sol: &MapSolution| -> f64 {
            reconstruct(&s, m, &sol.lambda(&prior)).iter().zip(&truth).map(|(a, b)| (a - b).powi(2)).sum::<f64>()
        };
        assert!(err(&got.solution) < 0.25 * err(&plain), "{sum:?}: {} vs {}", err(&got.solution), err(&plain));
        let fit = reconstruct(&s, m, &got.solution.lambda(&prior));
        for r in (0..m).filter(|&r| probe[r] >= level) {
            assert!(fit[r] >= level - 1e-3, "{sum:?}: row {r} fitted at {} below its bound {level}", fit[r]);
        }
    }
}

#[test]
fn nothing_at_the_level_is_the_plain_solve_and_gcv_keeps_the_plain_eta() {
    let (m, n) = (70, 12);
    let mut rng = Lcg::new(5);
    let s = random_probes(m, n, 5, &mut rng);
    let prior = full_prior(&s, m, n);
    let (probe, _, level) = clipped_probe(&s, m, 5);
    let gcv = MapOptions { eta: Eta::Gcv, second_pass: Some(0.1), sum: SumRule::Free };
    let plain = map::solve(&prior, &probe, &gcv, &mut MapWorkspace::new(&prior)).unwrap();
    let above = solve_bounded(&prior, &probe, level + 1.0, &gcv, &mut MapWorkspace::new(&prior)).unwrap();
    assert_eq!((above.solution, above.bounded, above.steps), (plain.clone(), 0, 0));
    let bounded = solve_bounded(&prior, &probe, level, &gcv, &mut MapWorkspace::new(&prior)).unwrap();
    assert_eq!(bounded.solution.eta_relative, plain.eta_relative);
    assert_eq!(bounded.bounded, 5);
    let mut bad = probe.clone();
    bad[3] = f64::NAN;
    assert_eq!(
        solve_bounded(&prior, &bad, level, &gcv, &mut MapWorkspace::new(&prior)),
        Err(SolverError::NonFiniteProbe { element: 3 })
    );
}
