//! Evaluation: leave-one-out over the captures, and fidelity against ground truth when the
//! session is synthetic.
//!
//! One streaming pass over the frames gives, per channel, the target Gram `R = TᵀT` (n × n over
//! the relit region) and for each truth light `b = Tᵀ I_true`. Any combination λ then has the
//! error `‖Tλ − I‖² = λᵀRλ − 2λᵀb + ‖I‖²` in closed form, so every method is scored exactly
//! without relighting. PSNR is relative to sensor white (peak 1), over all channels; the truth is
//! clipped to [0, 1] as a noise-free camera would record it.
//!
//! Leave-one-out uses [`crate::solver::loo`] on the centred `R`; its baselines are the mean of the
//! other captures (`‖I_j − Ī_{−j}‖² = (n/(n−1))² G_jj`) and the capture nearest in probe space.

use crate::base::Transfer;
use crate::image_io::{self, ImageIoError};
use crate::pipeline::relight::{self, ClipMode, ProbeSource, Trained};
use crate::pipeline::sum_rule::SumChoice;
use crate::probe;
use crate::session::{Session, SessionError};
use crate::solver::factors::CHANNELS;
use crate::solver::gram::{self, GramAccumulator};
use crate::solver::loo;
use crate::solver::map::MapOptions;
use crate::solver::{Eta, SolverError};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error(transparent)]
    Image(#[from] ImageIoError),
    #[error("truth file {path}: {source}")]
    TruthJson { path: PathBuf, source: serde_json::Error },
    #[error("truth file {path}: size differs from the relit region")]
    TruthSize { path: PathBuf },
    #[error("truth frame {path}: the session has no probe box")]
    TruthNoProbeBox { path: PathBuf },
    #[error("truth frame {path}: {source}")]
    TruthProbe { path: PathBuf, source: crate::probe::ProbeError },
    #[error("solving: {0}")]
    Solver(#[from] SolverError),
    #[error(transparent)]
    Relight(#[from] crate::pipeline::relight::RelightError),
}

/// One row of a table: a method and its PSNR (mean and worst over captures, or per light).
#[derive(Debug, Clone)]
pub struct Score {
    pub method: String,
    pub psnr: f64,
    pub worst: f64,
}

/// Fidelity for one ground-truth light.
#[derive(Debug, Clone)]
pub struct LightScores {
    pub light: String,
    pub scores: Vec<Score>,
}

#[derive(Debug, Clone)]
pub struct EvalReport {
    pub n: usize,
    pub pixels: usize,
    /// Where the captures clipped, if the factors record it.
    pub clip: Option<crate::session::clip_map::ClipMeta>,
    pub loo_eta: f64,
    pub loo: Vec<Score>,
    pub truth: Vec<LightScores>,
    /// The factors' rank, and the leave-one-out curve training chose it on (empty when the rank
    /// was given).
    pub rank: usize,
    pub rank_curve: Vec<crate::solver::loo::RankPoint>,
    /// The η the clip-aware pass predicts clipped values at, and the curve training chose it on.
    pub clip_eta: Option<f64>,
    pub clip_curve: Vec<crate::solver::censored::ShortfallPoint>,
    /// λ's η that `relight --eta session` takes, and the two-fold curve training chose it on
    /// (empty when leave-one-out chose it: fewer captures, or a session trained before).
    pub session_eta: Option<f64>,
    pub eta_curve: Vec<crate::solver::twofold::FoldPoint>,
    /// The η leave-one-out chose at train time beside the two-fold one.
    pub loo_eta_trained: Option<f64>,
}

/// The method name of the synthetic-probe row of the truth table.
pub const SYNTHETIC_ROW: &str = "probelight synthetic probe (--light / --envmap), session η";

/// The synthetic probe relit as `relight --light / --envmap` does (session η, Σλ = 1, the
/// clip-aware pass, output clipped at white): compared with [`DEFAULT_ROW`].
pub const SYNTHETIC_DEFAULT_ROW: &str = "synthetic probe relit as `relight` does (--light / --envmap)";
/// The truth table's rows of the probe photo relit through the factors at the session's η, in
/// each [`ClipMode`] with `Σλ = 1`, output clipped at white.
pub const CLIP_AWARE_ROW: &str = "probe photo relit, session η, Σλ = 1, clip-aware (censored, the default)";
pub const RESTRICTED_ROW: &str = "probe photo relit, session η, Σλ = 1, --clip-aware restricted";
pub const NOT_CLIP_AWARE_ROW: &str = "probe photo relit, session η, Σλ = 1, --no-clip-aware";
/// The probe photo relit as `relight` does by default (the sum rule [`crate::pipeline::sum_rule`] too),
/// at the photo's power and at half of it (scored after doubling), and with the sum always
/// fitted or always 1.
pub const DEFAULT_ROW: &str = "probe photo relit as `relight` does (session η, censored, --sum auto)";
/// The start of the rows that relight the probe photo as `relight` does but at another η.
pub const DEFAULT_AT: &str = "probe photo relit as `relight` does, at";
/// The default route with the clipped values predicted at λ's η, as before training chose theirs.
pub const SAME_CLIP_ETA_ROW: &str = "probe photo relit as `relight` does, --clip-eta same (clipped values at λ's η)";
pub const FREE_ROW: &str = "probe photo relit, --sum free";
/// [`DEFAULT_ROW`] with the photo's clipped cells fitted as values, not as lower bounds.
pub const CLIPPED_AS_VALUES_ROW: &str = "probe photo relit as `relight` does, its clipped cells as values";
/// The photo and its bracket (1/4 and 1/16 of its time), merged, relit as `relight` does; only
/// where the photo's probe clipped.
pub const BRACKET_ROW: &str = "probe photo bracketed (1, 1/4, 1/16 of its time), relit as `relight` does";
pub const HALF_ROW: &str = "probe photo at half power, as `relight` does (×2 after)";
pub const HALF_ONE_ROW: &str = "probe photo at half power, --sum one (×2 after)";

/// Fixed η values (relative to σ₁²) that the tables sweep.
pub const ETA_SWEEP: &[f64] = &[1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1];

/// PSNR in dB against peak 1, at most [`PSNR_CAP`]: an exact reproduction (a held-out capture
/// identical to another) scores the cap, not infinity, so means stay finite.
pub(crate) fn psnr_of(mse: f64) -> f64 {
    if mse > 0.0 {
        (-10.0 * mse.log10()).min(PSNR_CAP)
    } else {
        PSNR_CAP
    }
}

/// The highest PSNR reported, dB (an error of 1e-5 of white, far below 16-bit quantisation).
pub const PSNR_CAP: f64 = 100.0;

/// The η of `eval`'s leave-one-out rows: the one leave-one-out chooses over the captures (`loo`,
/// the default), or one given (which `eval --eta VALUE` also records as the session's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LooEta {
    Chosen,
    Given(f64),
}

impl std::str::FromStr for LooEta {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "loo" => Ok(LooEta::Chosen),
            "auto" => Err("`auto` is retired as eval's η: say `loo` (the default) for the η leave-one-out chooses, or a number to record".into()),
            v => match v.parse::<f64>() {
                Ok(v) if v.is_finite() && v >= 0.0 => Ok(LooEta::Given(v)),
                _ => Err(format!("eval's η is `loo` or a finite number ≥ 0 relative to σ₁², got `{v}`")),
            },
        }
    }
}

/// Evaluates a trained session.
pub fn evaluate(session: &Session, trained: &Trained, eta: LooEta) -> Result<EvalReport, EvalError> {
    evaluate_rows(session, trained, eta, Rows::All)
}

/// Which rows against the ground truth [`evaluate_rows`] relights: the closed-form rows cost
/// little (n × n per channel); each relit row is a pass over the factors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rows {
    /// Every row: `eval`'s table.
    All,
    /// The closed-form rows and three relit ones: a probe photo and a rendered probe as
    /// `relight` relights them, and the photo without the clip-aware pass (the demo's table).
    Brief,
}

/// [`evaluate`], relighting only `rows`.
pub fn evaluate_rows(session: &Session, trained: &Trained, eta: LooEta, rows: Rows) -> Result<EvalReport, EvalError> {
    let all = rows == Rows::All;
    let n = trained.meta.n;
    let region = trained.meta.region;
    let pixels = region.w as usize * region.h as usize;
    let Truth { entries, base, images: truths } = load_truth(session, region)?;
    let (raw, rhs) = truth_gram(session, region, n, &truths)?;
    let centred: Vec<Vec<f64>> = raw.iter().map(|r| loo::centre_gram(r, n)).collect();
    let values = (pixels * CHANNELS) as f64;

    // Leave-one-out over the captures.
    let grid = loo::session_grid();
    let chans: Vec<(&crate::solver::ChannelPrior, &[f64])> =
        trained.priors.iter().zip(&centred).map(|(p, g)| (p, g.as_slice())).collect();
    let loo_eta = match eta {
        LooEta::Given(r) => r,
        LooEta::Chosen => loo::choose_eta(&chans, &grid).0,
    };
    let loo_scores = |rel: f64| -> Vec<f64> {
        let per: Vec<Vec<f64>> = chans.iter().map(|(p, g)| loo::loo_errors(p, g, rel * p.sigma[0].powi(2))).collect();
        (0..n).map(|j| psnr_of(per.iter().map(|e| e[j]).sum::<f64>() / values)).collect()
    };
    let summarise = |method: String, v: Vec<f64>| Score {
        method,
        psnr: v.iter().sum::<f64>() / v.len() as f64,
        worst: v.iter().cloned().fold(f64::INFINITY, f64::min),
    };
    let mut loo_rows = vec![summarise(
        format!("probelight η={loo_eta:.1e} ({})", if eta == LooEta::Chosen { "LOO-chosen" } else { "given" }),
        loo_scores(loo_eta),
    )];
    for &rel in ETA_SWEEP {
        loo_rows.push(summarise(format!("probelight η={rel:.0e}"), loo_scores(rel)));
    }
    let nf = n as f64;
    let mean_other: Vec<f64> = (0..n)
        .map(|j| psnr_of(centred.iter().map(|g| g[j * n + j]).sum::<f64>() * (nf / (nf - 1.0)).powi(2) / values))
        .collect();
    loo_rows.push(summarise("mean of the other captures".into(), mean_other));
    let grids = (0..n).map(|i| session.probe(i)).collect::<Result<Vec<_>, _>>()?;
    let nearest: Vec<f64> = (0..n)
        .map(|j| {
            let q = nearest_probe(&grids, j, None);
            psnr_of(raw.iter().map(|r| r[j * n + j] + r[q * n + q] - 2.0 * r[j * n + q]).sum::<f64>() / values)
        })
        .collect();
    loo_rows.push(summarise("nearest capture (probe distance)".into(), nearest));

    // Fidelity against ground truth.
    let mut truth_rows = Vec::new();
    for (l, e) in entries.iter().enumerate() {
        let t = &truths[l];
        let norms: Vec<f64> = (0..CHANNELS)
            .map(|c| t.data.iter().skip(c).step_by(CHANNELS).map(|&v| f64::from(v).powi(2)).sum())
            .collect();
        let err = |lambdas: &[Vec<f64>]| -> f64 {
            let mut total = 0.0;
            for c in 0..CHANNELS {
                let lam = &lambdas[c];
                let quad: f64 = (0..n).map(|i| lam[i] * (0..n).map(|j| raw[c][i * n + j] * lam[j]).sum::<f64>()).sum();
                let lin: f64 = lam.iter().zip(&rhs[c][l]).map(|(a, b)| a * b).sum();
                total += quad - 2.0 * lin + norms[c];
            }
            psnr_of(total.max(0.0) / values)
        };
        // A relit image (times `gain`) against the truth, clipped at white as the camera would.
        let relit_psnr = |img: &crate::base::LinearImage, gain: f32| {
            let mse = img
                .data
                .iter()
                .zip(&t.data)
                .map(|(a, b)| f64::from((gain * a).clamp(0.0, 1.0) - b).powi(2))
                .sum::<f64>()
                / values;
            psnr_of(mse)
        };
        let photo = image_io::load(&base.join(&e.frame), session.manifest.transfer)?;
        let bx = session.manifest.probe_box.ok_or_else(|| EvalError::TruthNoProbeBox { path: base.join(&e.frame) })?;
        let grid_l =
            probe::extract(&photo, bx).map_err(|source| EvalError::TruthProbe { path: base.join(&e.frame), source })?;
        let solve = |eta: Eta, second: Option<f64>| -> Result<Vec<Vec<f64>>, EvalError> {
            let sols = trained.solve(&grid_l, &MapOptions { eta, second_pass: second, ..MapOptions::default() })?;
            Ok(sols.iter().zip(&trained.priors).map(|(s, p)| s.lambda(p)).collect())
        };
        let mut scores = Vec::new();
        let single = |method: String, v: f64| Score { method, psnr: v, worst: v };
        scores.push(single("probelight η by GCV".into(), err(&solve(Eta::Gcv, None)?)));
        scores.push(single("probelight η by GCV + second pass".into(), err(&solve(Eta::Gcv, Some(0.1))?)));
        scores.push(single(
            format!("probelight η={loo_eta:.1e} (session LOO)"),
            err(&solve(Eta::Relative(loo_eta), None)?),
        ));
        for &rel in ETA_SWEEP {
            scores.push(single(format!("probelight η={rel:.0e}"), err(&solve(Eta::Relative(rel), None)?)));
        }
        scores.push(single("η=0 (pseudo-inverse)".into(), err(&solve(Eta::Relative(0.0), None)?)));
        let synthetic_source = match (&e.light, &e.envmap, trained.calibration.as_ref()) {
            (Some(spec), _, Some(_)) => {
                Some(ProbeSource::Light { direction: spec.direction, spread_deg: spec.spread_deg })
            }
            (None, Some((name, _)), Some(_)) if crate::probe::envmap::BUILTIN.iter().any(|(n, _)| n == name) => {
                Some(ProbeSource::BuiltinEnvmap { name: name.clone(), yaw: 0.0 })
            }
            _ => None,
        };
        let synthetic = synthetic_source.as_ref().map(|src| relight::probe_grid(session, trained, src)).transpose()?;
        let session_eta = trained.meta.session_eta.unwrap_or(loo_eta);
        let rendered_eta = trained.meta.rendered_eta().unwrap_or(loo_eta);
        let synthetic_at = |eta: Option<f64>| -> Result<f64, EvalError> {
            Ok(match &synthetic {
                Some(g) => {
                    let power = synthetic_source.as_ref().map_or(1.0, |src| 1.0 - relight::light_cut(trained, src));
                    let sols = trained.solve_synthetic(session, g, eta, rendered_eta, power)?;
                    err(&sols.iter().zip(&trained.priors).map(|(s, p)| s.lambda(p)).collect::<Vec<_>>())
                }
                None => f64::NAN,
            })
        };
        let synthetic_psnr = synthetic_at(Some(rendered_eta))?;
        scores.push(single(SYNTHETIC_ROW.into(), synthetic_psnr));
        scores.push(single("synthetic probe, discrepancy η (--eta gcv)".into(), synthetic_at(None)?));
        for &rel in &ETA_SWEEP[1..4] {
            scores.push(single(format!("synthetic probe η={rel:.0e}"), synthetic_at(Some(rel))?));
        }
        // Relit through the factors as `relight` does, with and without the clip-aware pass,
        // output and truth clipped at white (what the camera could record).
        if trained.meta.clip.is_some() {
            let sols =
                trained.solve(&grid_l, &MapOptions { eta: Eta::Relative(session_eta), ..MapOptions::default() })?;
            let modes = [
                (ClipMode::Censored, CLIP_AWARE_ROW),
                (ClipMode::Restricted, RESTRICTED_ROW),
                (ClipMode::Off, NOT_CLIP_AWARE_ROW),
            ];
            for (mode, name) in modes.into_iter().filter(|&(m, _)| all || m == ClipMode::Off) {
                let t2 = Trained { clip_mode: mode, ..trained.clone() };
                scores.push(single(name.into(), relit_psnr(&relight::relight_image(session, &t2, &sols)?, 1.0)));
            }
        }
        // The rendered probe relit as `relight --light / --envmap` does: against the photo's
        // default route below, the comparison issue 8's bar is about.
        let t2 = Trained { clip_mode: ClipMode::default(), ..trained.clone() };
        let synthetic_relit = match (&synthetic_source, &synthetic) {
            (Some(src), Some(g)) => {
                let solved = relight::solve_source(session, &t2, src, g, relight::EtaChoice::Session, None)?;
                relit_psnr(&relight::relight_image(session, &t2, &solved.solutions)?, 1.0)
            }
            _ => f64::NAN,
        };
        scores.push(single(SYNTHETIC_DEFAULT_ROW.into(), synthetic_relit));
        let source = ProbeSource::Photo(base.join(&e.frame));
        let half: Vec<f32> = grid_l.iter().map(|v| 0.5 * v).collect();
        let routes = [
            (DEFAULT_ROW, SumChoice::Auto, &grid_l, 1.0),
            (FREE_ROW, SumChoice::Free, &grid_l, 1.0),
            (HALF_ROW, SumChoice::Auto, &half, 2.0),
            (HALF_ONE_ROW, SumChoice::One, &half, 2.0),
        ];
        for (name, sum, grid, gain) in routes.into_iter().take(if all { 4 } else { 1 }) {
            let t2 = Trained { sum_choice: sum, clip_mode: ClipMode::default(), ..trained.clone() };
            let solved = relight::solve_source(session, &t2, &source, grid, relight::EtaChoice::Session, None)?;
            scores
                .push(single(name.into(), relit_psnr(&relight::relight_image(session, &t2, &solved.solutions)?, gain)));
            if all && name == DEFAULT_ROW && trained.meta.clip_eta.is_some() {
                let same = Trained { clip_eta_choice: relight::ClipEta::Same, ..t2 };
                let relit = relight::relight_image(session, &same, &solved.solutions)?;
                scores.push(single(SAME_CLIP_ETA_ROW.into(), relit_psnr(&relit, gain)));
            }
        }
        // The photo's clipped cells as values (before they were lower bounds), and the photo with
        // its bracket, where the highlight clipped.
        if all {
            let values = Trained { censor_probe: false, ..t2.clone() };
            let solved = relight::solve_source(session, &values, &source, &grid_l, relight::EtaChoice::Session, None)?;
            let relit = relight::relight_image(session, &values, &solved.solutions)?;
            scores.push(single(CLIPPED_AS_VALUES_ROW.into(), relit_psnr(&relit, 1.0)));
        }
        let bracketed = if e.brackets.is_empty() {
            f64::NAN
        } else {
            let photos = std::iter::once(base.join(&e.frame)).chain(e.brackets.iter().map(|b| base.join(&b.frame)));
            let exposures = std::iter::once(1.0).chain(e.brackets.iter().map(|b| b.exposure)).collect();
            let bracket = ProbeSource::Bracket { photos: photos.collect(), exposures };
            let grid = relight::probe_grid(session, &t2, &bracket)?;
            let solved = relight::solve_source(session, &t2, &bracket, &grid, relight::EtaChoice::Session, None)?;
            relit_psnr(&relight::relight_image(session, &t2, &solved.solutions)?, 1.0)
        };
        scores.push(single(BRACKET_ROW.into(), bracketed));
        // The default route at other η: what the leave-one-out choice of η is measured against.
        let sweep =
            ETA_SWEEP[1..4].iter().map(|&rel| (format!("{DEFAULT_AT} η={rel:.0e}"), relight::EtaChoice::Given(rel)));
        let at_other_eta = sweep.chain([(format!("{DEFAULT_AT} --eta gcv (GCV per probe)"), relight::EtaChoice::Gcv)]);
        for (name, eta) in at_other_eta.filter(|_| all) {
            let solved = relight::solve_source(session, &t2, &source, &grid_l, eta, None)?;
            scores.push(single(name, relit_psnr(&relight::relight_image(session, &t2, &solved.solutions)?, 1.0)));
        }
        let q = nearest_probe(&grids, usize::MAX, Some(&grid_l));
        let one_hot: Vec<f64> = (0..n).map(|i| if i == q { 1.0 } else { 0.0 }).collect();
        scores.push(single("nearest capture".into(), err(&vec![one_hot; CHANNELS])));
        scores.push(single("mean image".into(), err(&vec![vec![1.0 / nf; n]; CHANNELS])));
        let oracle: Vec<Vec<f64>> = (0..CHANNELS).map(|c| gram::least_squares(&raw[c], &rhs[c][l], n)).collect();
        scores.push(single("oracle (least squares on the truth)".into(), err(&oracle)));
        truth_rows.push(LightScores { light: e.name.clone(), scores });
    }
    Ok(EvalReport {
        n,
        pixels,
        clip: trained.meta.clip,
        loo_eta,
        loo: loo_rows,
        truth: truth_rows,
        rank: trained.meta.k,
        rank_curve: trained.meta.rank_curve.clone(),
        clip_eta: trained.meta.clip_eta,
        clip_curve: trained.meta.clip_curve.clone(),
        session_eta: trained.meta.session_eta,
        eta_curve: trained.meta.eta_curve.clone(),
        loo_eta_trained: trained.meta.loo_eta,
    })
}

/// The ground truth a synthetic session carries: its lights, the folder their paths are
/// relative to, and each light's target clipped at white.
struct Truth {
    entries: Vec<crate::session::truth::TruthLight>,
    base: std::path::PathBuf,
    images: Vec<crate::base::LinearImage>,
}

/// Reads the session's `truth/lights.json` and targets (none for a camera's session).
fn load_truth(session: &Session, region: crate::base::Rect) -> Result<Truth, EvalError> {
    let root = session.manifest.truth.clone();
    let entries: Vec<crate::session::truth::TruthLight> = match &root {
        Some(dir) => {
            let p = dir.join("lights.json");
            let bytes = std::fs::read(&p).map_err(|e| SessionError::io(&p, e))?;
            serde_json::from_slice(&bytes).map_err(|source| EvalError::TruthJson { path: p, source })?
        }
        None => Vec::new(),
    };
    let base = root.as_deref().and_then(Path::parent).map(Path::to_owned).unwrap_or_default();
    let images = entries
        .iter()
        .map(|e| {
            let mut img = image_io::load(&base.join(&e.target), Transfer::Linear)?;
            // Score against what a noise-free camera records: every capture is clipped at white,
            // so no combination of captures can reach unclipped highlights.
            img.data.iter_mut().for_each(|x| *x = x.clamp(0.0, 1.0));
            if (img.width, img.height) != (region.w, region.h) {
                return Err(EvalError::TruthSize { path: base.join(&e.target) });
            }
            Ok(img)
        })
        .collect::<Result<Vec<_>, EvalError>>()?;
    Ok(Truth { entries, base, images })
}

/// Per channel `c`, one pass over the frames: the uncentred target Gram `R_c = TᵀT` (n × n,
/// row-major) and, for each truth light `l`, `b_{c,l} = Tᵀ I_l`.
type GramAndRhs = (Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>);
fn truth_gram(
    session: &Session,
    region: crate::base::Rect,
    n: usize,
    truths: &[crate::base::LinearImage],
) -> Result<GramAndRhs, EvalError> {
    let mut gram = GramAccumulator::new(n);
    let mut rhs = vec![vec![vec![0.0f64; n]; truths.len()]; CHANNELS];
    let mut readers = (0..n).map(|i| session.frame_reader(i)).collect::<Result<Vec<_>, _>>()?;
    let band_rows = (((8usize << 20) / (region.w as usize * n * 8).max(1)) as u32).clamp(1, region.h);
    let mut buf = vec![0.0f32; band_rows as usize * region.w as usize * CHANNELS];
    let mut y = 0;
    while y < region.h {
        let rows = band_rows.min(region.h - y);
        let p = rows as usize * region.w as usize;
        gram.begin_band(p);
        for (i, r) in readers.iter_mut().enumerate() {
            let band = &mut buf[..p * CHANNELS];
            r.read_rows(region.y + y, region.y + y + rows, region.x, region.w, band).map_err(SessionError::from)?;
            for (px, rgb) in band.chunks_exact(CHANNELS).enumerate() {
                gram.set(px, i, rgb);
            }
        }
        gram.end_band();
        let start = y as usize * region.w as usize;
        for c in 0..CHANNELS {
            for (l, t) in truths.iter().enumerate() {
                for i in 0..n {
                    rhs[c][l][i] += (0..p)
                        .map(|px| gram.sample(c, px, i) * f64::from(t.data[(start + px) * CHANNELS + c]))
                        .sum::<f64>();
                }
            }
        }
        y += rows;
    }
    Ok((gram.into_rows(), rhs))
}

/// The uncentred target Gram `TᵀT` per channel (n × n, row-major) over every `stride`-th row
/// and column of the relit region, in one pass over the frames.
pub fn target_gram(session: &Session, n: usize, stride: u32) -> Result<Vec<Vec<f64>>, SessionError> {
    let region = session.manifest.region();
    let stride = stride.max(1);
    let mut gram = GramAccumulator::new(n);
    let mut readers = (0..n).map(|i| session.frame_reader(i)).collect::<Result<Vec<_>, _>>()?;
    let cols: Vec<usize> = (0..region.w as usize).step_by(stride as usize).collect();
    // Up to sixteen picked rows a band, the band's samples (pixels × n × 3 f64) at most
    // 12.6 MB; each row read on its own, so a reader holds a row, not the band.
    let rows: Vec<u32> = (0..region.h).step_by(stride as usize).collect();
    let per_band = ((1usize << 19) / (cols.len() * n).max(1)).clamp(1, 16);
    let mut row = vec![0.0f32; region.w as usize * CHANNELS];
    for band in rows.chunks(per_band) {
        gram.begin_band(band.len() * cols.len());
        for (i, r) in readers.iter_mut().enumerate() {
            for (a, &ry) in band.iter().enumerate() {
                r.read_rows(region.y + ry, region.y + ry + 1, region.x, region.w, &mut row)?;
                for (b, &cx) in cols.iter().enumerate() {
                    gram.set(a * cols.len() + b, i, &row[cx * CHANNELS..(cx + 1) * CHANNELS]);
                }
            }
        }
        gram.end_band();
    }
    Ok(gram.into_rows())
}

/// The strided target Gram of at most about `max_pixels` pixels (see [`target_gram`]).
pub fn strided_gram(session: &Session, n: usize, max_pixels: usize) -> Result<Vec<Vec<f64>>, SessionError> {
    let region = session.manifest.region();
    let pixels = region.w as f64 * region.h as f64;
    let stride = (pixels / max_pixels.max(1) as f64).sqrt().ceil().max(1.0) as u32;
    target_gram(session, n, stride)
}

/// Records `eta_relative` as the session's η in its factors, for `relight --eta session`
/// (`eval --eta VALUE`).
pub fn record_session_eta(session: &Session, eta_relative: f64) -> Result<(), SessionError> {
    let mut meta = crate::session::factors::load_meta(&session.dir)?;
    meta.session_eta = Some(eta_relative);
    crate::session::factors::save_meta(&session.dir.join(crate::session::factors::DIR), &meta)
}

/// Index of the capture whose probe is nearest to capture `skip`'s (or to `probe`), skipping `skip`.
fn nearest_probe(grids: &[Vec<f32>], skip: usize, probe: Option<&Vec<f32>>) -> usize {
    let target = probe.unwrap_or_else(|| &grids[skip]);
    let mut best = (0, f64::INFINITY);
    for (i, g) in grids.iter().enumerate() {
        if i == skip {
            continue;
        }
        let d: f64 = g.iter().zip(target).map(|(a, b)| f64::from(a - b).powi(2)).sum();
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}
