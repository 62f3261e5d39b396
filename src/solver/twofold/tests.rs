use super::*;
use crate::solver::clipped::Restriction;
use crate::solver::map::{MapOptions, MapWorkspace, SumRule};
use crate::solver::testutil::{dense_map_reference, random_probes_with_noise, Lcg};
use crate::solver::Eta;

/// n captures of one probe pattern set for all three channels (m values each), and P pixels
/// whose values are fixed positive mixtures of the clean probes plus `noise`, clipped at
/// `white` (bits set where they clipped).
fn scene(n: usize, m: usize, px: usize, noise: f64, white: f32, seed: u64) -> (Vec<f64>, PixelSamples) {
    let mut rng = Lcg::new(seed);
    let clean = random_probes_with_noise(m, n, 6, 0.0, &mut rng);
    let probes: Vec<f64> = clean.iter().map(|v| v + 1e-3 * rng.normal()).collect();
    let mut s = PixelSamples::zeros(n, px);
    for x in 0..px {
        let w: Vec<f64> = (0..m).map(|_| rng.uniform().powi(4) * 4.0 / m as f64).collect();
        for i in 0..n {
            let v: f64 = (0..m).map(|r| w[r] * clean[i * m + r]).sum::<f64>() + noise * rng.normal();
            for c in 0..3 {
                let v = v as f32 * (1.0 + 0.1 * c as f32);
                s.values[(c * px + x) * n + i] = v.min(white);
                if v >= white {
                    s.clipped[x * n + i] |= 1 << c;
                }
            }
        }
    }
    (probes, s)
}

fn channels(probes: &[f64], m: usize) -> [ChannelProbes<'_>; 3] {
    [ChannelProbes { m, probes }, ChannelProbes { m, probes }, ChannelProbes { m, probes }]
}

/// Σλ = 1 always (`relight --sum one`).
fn one_route(rank: usize, clip_eta: Option<f64>) -> Route {
    Route { rank, clip_eta, free_sum_beyond: None }
}

/// PSNR of capture `j` relit as `Σ λ_a v_a` over the training half's stored values (no
/// fills), clipped to [0, 1].
fn held_out_psnr(samples: &PixelSamples, train: &[usize], lambda: &[f64], j: usize) -> f64 {
    let px = samples.pixels;
    let mut err = 0.0;
    for c in 0..3 {
        for x in 0..px {
            let relit: f64 = train.iter().zip(lambda).map(|(&i, l)| l * f64::from(samples.value(c, x, i))).sum();
            err += (relit.clamp(0.0, 1.0) - f64::from(samples.value(c, x, j))).powi(2);
        }
    }
    -10.0 * (err / (3 * px) as f64).log10()
}

/// The half's prior, as the criterion learns it.
fn half_prior(probes: &[f64], m: usize, train: &[usize], rank: usize) -> ChannelPrior {
    let samples: Vec<f64> = train.iter().flat_map(|&i| probes[i * m..(i + 1) * m].iter().copied()).collect();
    let params = PriorParams { max_rank: rank, ..PriorParams::default() };
    ChannelPrior::train(&samples, m, train.len(), &params, &mut PriorWorkspace::new(m, train.len())).unwrap()
}

#[test]
fn without_clipping_each_held_out_capture_is_relit_by_the_dense_map_over_the_other_half() {
    let (n, m, px) = (30, 40, 12);
    let (probes, samples) = scene(n, m, px, 0.01, f32::INFINITY, 5);
    let rel = 1e-3;
    let got = curve(&channels(&probes, m), &samples, &one_route(n, None), &[rel]).unwrap();
    let mut want = 0.0;
    for fold in 0..2 {
        let train: Vec<usize> = (0..n).filter(|i| i % 2 == fold).collect();
        let prior = half_prior(&probes, m, &train, train.len() - 1);
        let eta = rel * prior.sigma[0] * prior.sigma[0];
        let half: Vec<f64> = train.iter().flat_map(|&i| probes[i * m..(i + 1) * m].iter().copied()).collect();
        for j in (0..n).filter(|i| i % 2 != fold) {
            let lambda = dense_map_reference(&half, m, train.len(), &probes[j * m..(j + 1) * m], eta);
            want += held_out_psnr(&samples, &train, &lambda, j);
        }
    }
    want /= n as f64;
    assert!((got[0].psnr - want).abs() < 1e-6, "{} against {want}", got[0].psnr);
}

#[test]
fn the_sum_rule_is_relights_free_beyond_the_tolerance_and_one_within() {
    // The odd captures' lights at 1.6 times the even ones' power (probes and targets): the free
    // fits put Σλ near 1.6 for the odd ones relit from the even half, near 1/1.6 the other way.
    let (n, m, px) = (30, 40, 12);
    let (mut probes, mut samples) = scene(n, m, px, 0.01, f32::INFINITY, 8);
    for i in (1..n).step_by(2) {
        probes[i * m..(i + 1) * m].iter_mut().for_each(|v| *v *= 1.6);
        for c in 0..3 {
            for x in 0..px {
                samples.values[(c * px + x) * n + i] *= 1.6;
            }
        }
    }
    let rel = 1e-3;
    let run = |free_sum_beyond| {
        curve(&channels(&probes, m), &samples, &Route { rank: n, clip_eta: None, free_sum_beyond }, &[rel]).unwrap()[0]
            .psnr
    };
    // The reference: map::solve with the rule each held-out capture's free fit asks for.
    let reference = |tolerance: f64| {
        let mut total = 0.0;
        for fold in 0..2 {
            let train: Vec<usize> = (0..n).filter(|i| i % 2 == fold).collect();
            let prior = half_prior(&probes, m, &train, train.len() - 1);
            for j in (0..n).filter(|i| i % 2 != fold) {
                let probe = &probes[j * m..(j + 1) * m];
                let solve = |sum| {
                    let opts = MapOptions { eta: Eta::Relative(rel), second_pass: None, sum };
                    map::solve(&prior, probe, &opts, &mut MapWorkspace::new(&prior)).unwrap()
                };
                let free = solve(SumRule::Free);
                let fitted = free.mean_weight + free.c_sum;
                let lambda = if (fitted - 1.0).abs() > tolerance { free } else { solve(SumRule::One) }.lambda(&prior);
                total += held_out_psnr(&samples, &train, &lambda, j);
            }
        }
        total / n as f64
    };
    let (one, free, auto) = (run(None), run(Some(0.0)), run(Some(0.25)));
    assert!((one - reference(f64::INFINITY)).abs() < 1e-9, "{one} against {}", reference(f64::INFINITY));
    assert!((free - reference(0.0)).abs() < 1e-9, "{free} against {}", reference(0.0));
    assert!((auto - reference(0.25)).abs() < 1e-9, "{auto} against {}", reference(0.25));
    // The rule matters here: the scaled captures relit with Σλ = 1 miss their brightness.
    assert!(free > one + 0.5, "free {free}, one {one}");
    assert!(auto > one + 0.5 && (auto - free).abs() > 1e-6, "auto {auto}, free {free}, one {one}");
}

#[test]
fn the_clipped_values_of_the_training_half_are_filled_by_the_restricted_map_and_kept_above_the_bound() {
    let (n, m, px) = (30, 40, 16);
    let (probes, samples) = scene(n, m, px, 0.005, 0.6, 9);
    let clips = samples.clipped.iter().filter(|&&b| b != 0).count();
    assert!(clips > 20 && clips < n * px / 2, "{clips} clipped samples");
    let (rel, clip_rel, rank) = (1e-3, 1e-4, 10);
    let got = curve(&channels(&probes, m), &samples, &one_route(rank, Some(clip_rel)), &[rel]).unwrap();
    let mut want = 0.0;
    for fold in 0..2 {
        let train: Vec<usize> = (0..n).filter(|i| i % 2 == fold).collect();
        let prior = half_prior(&probes, m, &train, rank);
        let s1 = prior.sigma[0] * prior.sigma[0];
        let restriction = Restriction::new(&prior, clip_rel * s1);
        let solve = |probe: &[f64], rel: f64| {
            let opts = MapOptions { eta: Eta::Relative(rel), second_pass: None, sum: SumRule::One };
            map::solve(&prior, probe, &opts, &mut MapWorkspace::new(&prior)).unwrap().lambda(&prior)
        };
        for j in (0..n).filter(|i| i % 2 != fold) {
            let lambda = solve(&probes[j * m..(j + 1) * m], rel);
            let mut err = 0.0;
            for c in 0..3 {
                for x in 0..px {
                    let v: Vec<f64> = train.iter().map(|&i| f64::from(samples.value(c, x, i))).collect();
                    let excluded: Vec<u16> =
                        (0..train.len()).filter(|&a| samples.is_clipped(c, x, train[a])).map(|a| a as u16).collect();
                    let mut z = v.clone();
                    // A clipped capture's prediction: its own probe's MAP with the clipped ones left out.
                    for &a in &excluded {
                        let a = usize::from(a);
                        let own = solve(&probes[train[a] * m..(train[a] + 1) * m], clip_rel);
                        let mut restricted = vec![0.0; train.len()];
                        restriction.restrict(&own, &excluded, &mut restricted).unwrap();
                        let predicted: f64 = restricted.iter().zip(&v).map(|(l, v)| l * v).sum();
                        z[a] = predicted.max(v[a]);
                    }
                    let relit: f64 = lambda.iter().zip(&z).map(|(l, z)| l * z).sum();
                    err += (relit.clamp(0.0, 1.0) - f64::from(samples.value(c, x, j))).powi(2);
                }
            }
            want += -10.0 * (err / (3 * px) as f64).log10();
        }
    }
    want /= n as f64;
    assert!((got[0].psnr - want).abs() < 1e-6, "{} against {want}", got[0].psnr);
    // The fills matter: without them the curve differs.
    let unfilled = curve(&channels(&probes, m), &samples, &one_route(rank, None), &[rel]).unwrap();
    assert!((unfilled[0].psnr - got[0].psnr).abs() > 1e-3, "{} and {}", unfilled[0].psnr, got[0].psnr);
}

#[test]
fn noisy_targets_ask_for_a_larger_eta_than_clean_ones() {
    let (n, m, px) = (40, 40, 24);
    let grid = crate::solver::loo::log_grid(1e-7, 1.0, 29);
    let choice = |noise: f64| {
        let (probes, samples) = scene(n, m, px, noise, f32::INFINITY, 21);
        choose(&curve(&channels(&probes, m), &samples, &one_route(n, None), &grid).unwrap()).unwrap().eta
    };
    let (clean, noisy) = (choice(0.0), choice(0.05));
    assert!(noisy > 10.0 * clean, "clean targets chose {clean:e}, noisy ones {noisy:e}");
}

#[test]
fn the_choice_is_the_highest_mean_psnr_and_the_larger_eta_on_a_tie() {
    let p = |eta, psnr| FoldPoint { eta, psnr };
    assert_eq!(choose(&[p(1e-4, 30.0), p(1e-3, 31.0), p(1e-2, 29.0)]), Some(p(1e-3, 31.0)));
    assert_eq!(choose(&[p(1e-4, 31.0), p(1e-3, 31.0)]), Some(p(1e-3, 31.0)));
    assert_eq!(choose(&[p(1e-4, f64::NAN), p(1e-3, 20.0)]), Some(p(1e-3, 20.0)));
    assert_eq!(choose(&[]), None);
}

#[test]
fn too_few_captures_are_refused() {
    let (probes, samples) = scene(MIN_CAPTURES - 1, 20, 4, 0.01, f32::INFINITY, 3);
    let err = curve(&channels(&probes, 20), &samples, &one_route(8, None), &[1e-3]).err();
    assert_eq!(err, Some(SolverError::TooFewCaptures { got: MIN_CAPTURES - 1, min: MIN_CAPTURES }));
}
