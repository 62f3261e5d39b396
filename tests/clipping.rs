//! Clipped captures, end to end: training records where the sensor clipped, and relighting
//! relights those pixels from the captures that did not clip there. The reference is computed
//! another way: straight from the frames and a dense bordered solve of the restricted MAP.

use probelight::base::transfer::Transfer;
use probelight::image_io;
use probelight::pipeline::import::{self, ImportOptions, ProbeLocation};
use probelight::pipeline::relight::{self, ClipEta, ClipMode, ProbeSource, RelightOptions, Trained};
use probelight::pipeline::train::{self, TrainOptions};
use probelight::probe;
use probelight::session::Session;
use probelight::solver::{ChannelPrior, Eta, MapOptions};
use probelight::synth::{self, SynthOptions};

/// `λ` minimising `λᵀKλ − 2bᵀλ` with `K = n V diag(σ²) Vᵀ + αI` (the MAP's Hessian in λ), subject
/// to `Σλ = 1` and `λ_S = 0`: Gaussian elimination on the bordered system over the kept captures.
fn bordered_solve(prior: &ChannelPrior, b: &[f64], alpha: f64, excluded: &[usize]) -> Vec<f64> {
    let n = prior.n;
    let kept: Vec<usize> = (0..n).filter(|i| !excluded.contains(i)).collect();
    let q = kept.len();
    let gram = |i: usize, j: usize| -> f64 {
        (0..prior.rank()).map(|c| n as f64 * prior.sigma[c].powi(2) * prior.v_col(c)[i] * prior.v_col(c)[j]).sum()
    };
    let mut sys = vec![vec![0.0; q + 2]; q + 1];
    for (x, &i) in kept.iter().enumerate() {
        for (y, &j) in kept.iter().enumerate() {
            sys[x][y] = gram(i, j) + if x == y { alpha } else { 0.0 };
        }
        sys[x][q] = 1.0;
        sys[q][x] = 1.0;
        sys[x][q + 1] = b[i];
    }
    sys[q][q + 1] = 1.0;
    for col in 0..=q {
        let piv = (col..=q).max_by(|&a, &c| sys[a][col].abs().total_cmp(&sys[c][col].abs())).unwrap();
        sys.swap(col, piv);
        let pivot = sys[col].clone();
        for row in sys.iter_mut().skip(col + 1) {
            let f = row[col] / pivot[col];
            for (dst, src) in row[col..].iter_mut().zip(&pivot[col..]) {
                *dst -= f * src;
            }
        }
    }
    let mut x = vec![0.0; q + 1];
    for row in (0..=q).rev() {
        let s: f64 = (row + 1..=q).map(|c| sys[row][c] * x[c]).sum();
        x[row] = (sys[row][q + 1] - s) / sys[row][row];
    }
    let mut lambda = vec![0.0; n];
    for (x_i, &i) in x.iter().zip(&kept) {
        lambda[i] = *x_i;
    }
    lambda
}

/// A still-life sweep of 24 captures at 120 × 90 rendered into `dir/cap`, changed there by
/// `edit`, and imported into `dir/s`.
fn synth_session(dir: &std::path::Path, edit: impl FnOnce(&std::path::Path)) -> (synth::SynthOutput, Session) {
    let cap = dir.join("cap");
    let opts = SynthOptions {
        scene: "still-life".into(),
        captures: 24,
        width: 120,
        height: 90,
        seed: 5,
        bayer: false,
        ball: probelight::probe::calibrate::BallPreset::Snooker,
        rig: Default::default(),
        extra_truth: 0,
    };
    let out = synth::synthesize(&opts, &cap, |_, _| {}).unwrap();
    edit(&cap);
    let iopts = ImportOptions {
        probe: ProbeLocation::InFrame(out.info.probe_box),
        target_box: Some(out.info.target_box),
        transfer: Transfer::Linear,
        focal_px: out.info.focal_px,
        white: None,
    };
    let session = import::import(&cap, &dir.join("s"), &iopts, |_, _| {}).unwrap().session;
    (out, session)
}

#[test]
fn a_half_whose_probes_do_not_vary_leaves_the_session_with_leave_one_outs_eta() {
    // Every odd capture (zero-based) is the same frame: the whole set varies, the odd half does
    // not, so the two-fold criterion has no prior to learn from it.
    let tmp = tempfile::tempdir().unwrap();
    let (_, session) = synth_session(tmp.path(), |cap| {
        for i in (4..=24).step_by(2) {
            std::fs::copy(cap.join("frame_0002.ppm"), cap.join(format!("frame_{i:04}.ppm"))).unwrap();
        }
    });
    let report =
        train::train(&session, &TrainOptions { rank: train::Rank::Fixed(8), ..TrainOptions::default() }).unwrap();
    match &report.eta_by {
        train::SessionEtaBy::HalvesUnusable(why) => assert!(why.to_string().contains("do not vary"), "{why}"),
        other => panic!("expected leave-one-out's η for lack of a half's prior, got {other:?}"),
    }
    assert_eq!(report.session_eta, report.loo_eta);
    let trained = Trained::load(&session).unwrap();
    assert_eq!(trained.meta.session_eta, Some(report.loo_eta));
    assert!(trained.meta.eta_curve.is_empty(), "no two-fold curve is recorded");
}

#[test]
fn a_pixel_clipped_in_k_captures_is_relit_as_the_solve_over_the_other_n_minus_k() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let (out, session) = synth_session(tmp.path(), |_| {});
    train::train(&session, &TrainOptions { rank: train::Rank::Fixed(12), ..TrainOptions::default() }).unwrap();
    let trained = Trained::load(&session).unwrap();
    let clip = trained.meta.clip.expect("training records the clip map");
    let (n, region) = (trained.meta.n, trained.meta.region);
    let pixels = (region.w * region.h) as usize;

    // The frames, read back with the sensor's clip flags.
    let mut values = vec![vec![0.0f32; pixels * 3]; n];
    let mut flags = vec![vec![0u8; pixels]; n];
    for i in 0..n {
        let mut r = session.frame_reader(i).unwrap();
        r.read_rows_clipped(region.y, region.y + region.h, region.x, region.w, &mut values[i], &mut flags[i]).unwrap();
    }
    let clipped_px = (0..pixels).filter(|&p| (0..n).any(|i| flags[i][p] != 0)).count();
    assert_eq!(clip.pixels as usize, clipped_px, "the map lists every pixel that clipped somewhere");
    assert!(clip.fraction() > 0.05, "this exposure clips the bright parts: {}", clip.fraction());

    let photo = cap.join(&out.truth[1].frame);
    let grid = relight::probe_grid(&session, &trained, &ProbeSource::Photo(photo.clone())).unwrap();
    let eta = trained.meta.session_eta.unwrap();
    let sols = trained.solve(&grid, &MapOptions { eta: Eta::Relative(eta), ..MapOptions::default() }).unwrap();
    // Training chose the η the clipped values are predicted at; the restricted solve is checked at
    // λ's own η (where it is exactly the MAP without S), the censored pass at the chosen one.
    let clip_eta = trained.meta.clip_eta.expect("training chooses the clip η");
    assert!(trained.meta.clip_curve.iter().any(|p| p.eta == clip_eta), "the choice lies on its curve");
    // λ's η is the two-fold choice along the route, the best point of its curve, with
    // leave-one-out's choice recorded beside it.
    let best =
        probelight::solver::twofold::choose(&trained.meta.eta_curve).expect("training records the two-fold curve");
    assert_eq!(trained.meta.session_eta, Some(best.eta));
    assert_eq!(trained.meta.eta_curve.len(), probelight::solver::loo::session_grid().len());
    assert!(trained.meta.loo_eta.is_some_and(|e| (1e-6..=1.0).contains(&e)), "{:?}", trained.meta.loo_eta);
    // Under `--eta session` a photo takes the two-fold η and a rendered light leave-one-out's
    // (set apart here, as the two may coincide on a small scene).
    let apart = Trained {
        meta: probelight::session::factors::FactorMeta {
            session_eta: Some(2e-3),
            loo_eta: Some(3e-2),
            ..trained.meta.clone()
        },
        ..trained.clone()
    };
    let session_eta_of = |source: &ProbeSource| {
        let g = relight::probe_grid(&session, &apart, source).unwrap();
        let solved = relight::solve_source(&session, &apart, source, &g, &RelightOptions::default()).unwrap();
        solved.solutions.iter().map(|s| s.eta_relative).collect::<Vec<_>>()
    };
    assert_eq!(session_eta_of(&ProbeSource::Photo(photo.clone())), vec![2e-3; 3]);
    let light = ProbeSource::Light { direction: [0.3, 0.6, 0.7], spread_deg: 10.0 };
    assert_eq!(session_eta_of(&light), vec![3e-2; 3]);
    let relit = |mode: ClipMode, clip_eta_choice: ClipEta| {
        let opts = RelightOptions { clip_mode: mode, clip_eta: clip_eta_choice, ..RelightOptions::default() };
        let path = tmp.path().join(format!("{mode}.exr"));
        let written = relight::relight_to_file(&session, &trained, &opts, &sols, &path).unwrap();
        assert_eq!(written.clip.is_some(), mode != ClipMode::Off);
        if let Some(c) = written.clip {
            let want = if clip_eta_choice == ClipEta::Same { eta } else { clip_eta };
            assert!((c.eta_relative - want).abs() <= 1e-12 * want, "{} vs {want}", c.eta_relative);
        }
        image_io::load(&path, Transfer::Linear).unwrap()
    };
    let off = relit(ClipMode::Off, ClipEta::Session);
    let restricted = relit(ClipMode::Restricted, ClipEta::Same);
    let censored = relit(ClipMode::Censored, ClipEta::Session);

    let mut checked = [0usize; 2];
    for c in 0..3 {
        let prior = &trained.priors[c];
        let alpha = n as f64 * sols[c].eta;
        let alpha_clip = n as f64 * clip_eta * prior.sigma[0].powi(2);
        // b = A_kᵀ(S − S̄) = √n V diag(σ) U_kᵀ(S − S̄) for the novel probe.
        let s = probe::channel_vector(&grid, &trained.mask, c);
        let mut centred = vec![0.0; prior.m];
        let mut p = vec![0.0; prior.rank()];
        prior.project(&s, &mut centred, &mut p).unwrap();
        let sqrt_n = (n as f64).sqrt();
        let b: Vec<f64> = (0..n)
            .map(|i| (0..prior.rank()).map(|j| sqrt_n * prior.sigma[j] * p[j] * prior.v_col(j)[i]).sum())
            .collect();
        let lambda = bordered_solve(prior, &b, alpha, &[]);
        for (a, w) in lambda.iter().zip(sols[c].lambda(prior)) {
            assert!((a - w).abs() < 1e-6, "the reference solve is the MAP with nothing excluded");
        }
        for px in (0..pixels).step_by(7) {
            let v = |i: usize| f64::from(values[i][px * 3 + c]);
            let excluded: Vec<usize> = (0..n).filter(|&i| flags[i][px] & (1 << c) != 0).collect();
            let got_r = f64::from(restricted.data[px * 3 + c]);
            let got_c = f64::from(censored.data[px * 3 + c]);
            if excluded.is_empty() {
                assert_eq!(got_r, f64::from(off.data[px * 3 + c]), "unclipped pixels are the factors' own");
                assert_eq!(got_c, got_r);
                continue;
            }
            if excluded.len() == n {
                continue;
            }
            let lam_r = bordered_solve(prior, &b, alpha, &excluded);
            let want_r: f64 = (0..n).map(|i| lam_r[i] * v(i)).sum();
            // Storage: each value within half an i16 step of max |v| over the captures.
            let step = (0..n).map(|i| v(i).abs()).fold(0.0, f64::max) / 32767.0;
            let tol = 1e-5 + step * lam_r.iter().map(|x| x.abs()).sum::<f64>();
            assert!((got_r - want_r).abs() <= tol, "px {px} c {c} S {excluded:?}: {got_r} vs {want_r}");
            // Censored: each excluded capture predicted from the others (its own probe's MAP
            // without S at the clip η, b = A_kᵀA_k e_s), kept at least its clipped value.
            let mut want_c: f64 = (0..n).filter(|i| !excluded.contains(i)).map(|i| lambda[i] * v(i)).sum();
            for &s_i in &excluded {
                let b_s: Vec<f64> = (0..n)
                    .map(|i| {
                        (0..prior.rank())
                            .map(|j| n as f64 * prior.sigma[j].powi(2) * prior.v_col(j)[i] * prior.v_col(j)[s_i])
                            .sum()
                    })
                    .collect();
                let lam_s = bordered_solve(prior, &b_s, alpha_clip, &excluded);
                let est: f64 = (0..n).map(|i| lam_s[i] * v(i)).sum();
                want_c += lambda[s_i] * est.max(v(s_i));
            }
            let tol_c = 1e-4 + step * (lambda.iter().map(|x| x.abs()).sum::<f64>() * (1 + excluded.len()) as f64);
            assert!((got_c - want_c).abs() <= tol_c, "censored px {px} c {c}: {got_c} vs {want_c}");
            checked[usize::from(excluded.len() > 1)] += 1;
        }
    }
    assert!(
        checked[0] > 0 && checked[1] > 0,
        "pixels clipped in one and in several captures were checked: {checked:?}"
    );
}

#[test]
fn a_relight_that_reuses_the_last_ones_predictions_writes_what_a_cold_one_writes() {
    // The clipped values' predictions depend on the captures and η, not on the probe: the second
    // relight of one loaded session takes the first one's, and must write, for its own probe,
    // exactly what a freshly loaded session computes from scratch.
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    let (out, session) = synth_session(tmp.path(), |_| {});
    train::train(&session, &TrainOptions { rank: train::Rank::Fixed(12), ..TrainOptions::default() }).unwrap();
    let trained = Trained::load(&session).unwrap();
    assert!(trained.meta.clip.is_some_and(|c| c.fraction() > 0.05), "this exposure clips the bright parts");
    let relit = |trained: &Trained, truth: usize, mode: ClipMode, name: &str| {
        let source = ProbeSource::Photo(cap.join(&out.truth[truth].frame));
        let grid = relight::probe_grid(&session, trained, &source).unwrap();
        let opts = RelightOptions { clip_mode: mode, ..RelightOptions::default() };
        let sols = relight::solve_source(&session, trained, &source, &grid, &opts).unwrap().solutions;
        let path = tmp.path().join(format!("{name}.exr"));
        let stats = relight::relight_to_file(&session, trained, &opts, &sols, &path).unwrap().clip.unwrap();
        (stats, image_io::load(&path, Transfer::Linear).unwrap().data)
    };
    let (first, a) = relit(&trained, 0, ClipMode::Censored, "a");
    assert!(!first.reused && first.solves > 0, "{first:?}");
    let (second, b) = relit(&trained, 1, ClipMode::Censored, "b");
    assert!(second.reused && second.solves == 0, "the same η: the predictions are kept, {second:?}");
    assert_eq!((second.pixels, second.none_left), (first.pixels, first.none_left));
    let (cold, b_cold) = relit(&Trained::load(&session).unwrap(), 1, ClipMode::Censored, "b-cold");
    assert!(!cold.reused && cold.solves == first.solves, "{cold:?}");
    assert_ne!(a, b, "two probes relight differently");
    assert!(b.iter().zip(&b_cold).all(|(x, y)| x.to_bits() == y.to_bits()), "reused and cold relights differ");
    // The kept predictions serve the other mode too (the bound is applied after): restricted,
    // reused, equals restricted, cold.
    let (r, restricted) = relit(&trained, 1, ClipMode::Restricted, "r");
    assert!(r.reused, "{r:?}");
    let (_, restricted_cold) = relit(&Trained::load(&session).unwrap(), 1, ClipMode::Restricted, "r-cold");
    assert!(restricted.iter().zip(&restricted_cold).all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_ne!(restricted, b, "the bound changes some pixels");
    // Another η is another set of predictions: computed again, and kept in place of the first.
    let clone = trained.clone();
    let (same_eta, _) = relit(&clone, 2, ClipMode::Censored, "c");
    assert!(same_eta.reused, "clones share what was kept");
    let other = RelightOptions { clip_eta: ClipEta::Same, ..RelightOptions::default() };
    let source = ProbeSource::Photo(cap.join(&out.truth[2].frame));
    let grid = relight::probe_grid(&session, &trained, &source).unwrap();
    let sols = relight::solve_source(&session, &trained, &source, &grid, &other).unwrap().solutions;
    let path = tmp.path().join("same.exr");
    let stats = relight::relight_to_file(&session, &trained, &other, &sols, &path).unwrap().clip.unwrap();
    assert!(!stats.reused && stats.solves > 0, "{stats:?}");
}
