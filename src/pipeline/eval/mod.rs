//! Evaluation: leave-one-out over the captures, and fidelity against ground truth when the
//! session is synthetic.
//!
//! One streaming pass over the frames ([`grams::gram_and_rhs`]) gives, per channel, the target
//! Gram `R = TᵀT` (n × n over the relit region) and for each truth light `b = Tᵀ I_true`. Any combination λ then has the
//! error `‖Tλ − I‖² = λᵀRλ − 2λᵀb + ‖I‖²` in closed form, so every method is scored exactly
//! without relighting. PSNR is relative to sensor white (peak 1), over all channels; the truth is
//! clipped to [0, 1] as a noise-free camera would record it.
//!
//! Leave-one-out uses [`crate::solver::loo`] on the centred `R`; its baselines are the mean of the
//! other captures (`‖I_j − Ī_{−j}‖² = (n/(n−1))² G_jj`) and the capture nearest in probe space.

mod light;

use crate::base::Transfer;
use crate::image_io::{self, ImageIoError};
use crate::pipeline::grams;
use crate::pipeline::relight::Trained;
use crate::session::{Session, SessionError};
use crate::solver::factors::CHANNELS;
use crate::solver::loo;
use crate::solver::SolverError;
use light::Scoring;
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
/// each [`crate::pipeline::relight::ClipMode`] with `Σλ = 1`, output clipped at white.
pub const CLIP_AWARE_ROW: &str = "probe photo relit, session η, Σλ = 1, clip-aware (censored, the default)";
pub const RESTRICTED_ROW: &str = "probe photo relit, session η, Σλ = 1, --clip-aware restricted";
pub const NOT_CLIP_AWARE_ROW: &str = "probe photo relit, session η, Σλ = 1, --no-clip-aware";
/// The probe photo relit as `relight` does by default (the sum rule [`crate::pipeline::relight::sum_rule`] too),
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
    let n = trained.meta.n;
    let region = trained.meta.region;
    let pixels = region.w as usize * region.h as usize;
    let Truth { entries, base, images } = load_truth(session, region)?;
    let (raw, rhs) = grams::gram_and_rhs(session, n, &images)?;
    let grids = (0..n).map(|i| session.probe(i)).collect::<Result<Vec<_>, _>>()?;
    let values = (pixels * CHANNELS) as f64;
    let (loo_eta, loo) = leave_one_out(trained, &raw, &grids, eta, values);
    let scoring = Scoring { session, trained, raw: &raw, grids: &grids, values, loo_eta, rows };
    let truth = entries
        .iter()
        .zip(&images)
        .enumerate()
        .map(|(l, (e, img))| scoring.light(e, img, rhs.iter().map(|r| r[l].as_slice()).collect(), &base))
        .collect::<Result<Vec<_>, _>>()?;
    let meta = &trained.meta;
    Ok(EvalReport {
        n,
        pixels,
        clip: meta.clip,
        loo,
        truth,
        rank: meta.k,
        rank_curve: meta.rank_curve.clone(),
        clip_eta: meta.clip_eta,
        clip_curve: meta.clip_curve.clone(),
        session_eta: meta.session_eta,
        eta_curve: meta.eta_curve.clone(),
        loo_eta_trained: meta.loo_eta,
    })
}

/// The leave-one-out table over the captures (each held out and predicted from the others'
/// probes): at leave-one-out's η or the one given, over [`ETA_SWEEP`], and the two baselines.
fn leave_one_out(
    trained: &Trained,
    raw: &[Vec<f64>],
    grids: &[Vec<f32>],
    eta: LooEta,
    values: f64,
) -> (f64, Vec<Score>) {
    let n = trained.meta.n;
    let centred: Vec<Vec<f64>> = raw.iter().map(|r| loo::centre_gram(r, n)).collect();
    let chans: Vec<(&crate::solver::ChannelPrior, &[f64])> =
        trained.priors.iter().zip(&centred).map(|(p, g)| (p, g.as_slice())).collect();
    let loo_eta = match eta {
        LooEta::Given(r) => r,
        LooEta::Chosen => loo::choose_eta(&chans, &loo::session_grid()).0,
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
    let mut rows = vec![summarise(
        format!("probelight η={loo_eta:.1e} ({})", if eta == LooEta::Chosen { "LOO-chosen" } else { "given" }),
        loo_scores(loo_eta),
    )];
    for &rel in ETA_SWEEP {
        rows.push(summarise(format!("probelight η={rel:.0e}"), loo_scores(rel)));
    }
    let nf = n as f64;
    let mean_other: Vec<f64> = (0..n)
        .map(|j| psnr_of(centred.iter().map(|g| g[j * n + j]).sum::<f64>() * (nf / (nf - 1.0)).powi(2) / values))
        .collect();
    rows.push(summarise("mean of the other captures".into(), mean_other));
    let nearest: Vec<f64> = (0..n)
        .map(|j| {
            let q = nearest_probe(grids, j, None);
            psnr_of(raw.iter().map(|r| r[j * n + j] + r[q * n + q] - 2.0 * r[j * n + q]).sum::<f64>() / values)
        })
        .collect();
    rows.push(summarise("nearest capture (probe distance)".into(), nearest));
    (loo_eta, rows)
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
