//! Training a session in two streaming passes: the probe prior from the probe vectors, then `B`
//! and `Ī` band by band over the frames (see [`crate::solver::factors`]). Memory is bounded by the
//! band (about `rows × width × 3 × (2n + k + 2) × 4` bytes: the band as decoded and as the product
//! takes it, the product, `B` and the clip records) plus the prior, whatever the frame count or size.

mod factor_pass;
pub mod mosaic;

use crate::pipeline::calib::{self, CalibrateError, SessionCalibration};
use crate::pipeline::clip_eta;
use crate::pipeline::fold_eta::{self, FoldEtaError};
use crate::pipeline::relight::sum_rule;
use crate::probe::calibrate::CalibOptions;
use crate::probe::mask_indices;
use crate::session::factors::{FactorMeta, FactorWriter};
use crate::session::{Session, SessionError};
use crate::solver::factors::CHANNELS;
use crate::solver::twofold::Route;
use crate::solver::{loo, ChannelPrior, PcaMethod, PriorParams, PriorWorkspace, SolverError, MIN_CAPTURES};
use std::time::Instant;

/// The rank of the prior and of `B`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Rank {
    /// Chosen with η by leave-one-out over the captures ([`loo::choose_rank_eta`]), up to
    /// [`rank_cap`].
    #[default]
    Auto,
    /// At most this many components per channel; η by leave-one-out at it.
    Fixed(usize),
}

impl std::str::FromStr for Rank {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(Rank::Auto);
        }
        match s.parse::<usize>() {
            Ok(k) if k >= 1 => Ok(Rank::Fixed(k)),
            _ => Err(format!("the rank is `auto` or a whole number ≥ 1, got `{s}`")),
        }
    }
}

/// Bytes of `b.i16` the automatic rank may take: `pixels × 3 channels × 2 bytes × k`. The
/// factors' size on disk and the relight's time grow with k (the relight streams them, so its
/// memory does not).
pub const FACTOR_BUDGET: u64 = 1 << 30;

/// Rank [`Rank::Auto`] is never held below by the budget (today's fixed default).
pub const RANK_FLOOR: usize = 64;

/// The largest rank [`Rank::Auto`] tries for `n` captures of `pixels` relit pixels: what
/// [`FACTOR_BUDGET`] holds, at least [`RANK_FLOOR`], at most `n − 1` (the prior's full rank).
pub fn rank_cap(pixels: u64, n: usize) -> usize {
    let by_budget = (FACTOR_BUDGET / (pixels.max(1) * CHANNELS as u64 * 2)) as usize;
    by_budget.max(RANK_FLOOR).min(n.saturating_sub(1)).max(1)
}

#[derive(Debug, Clone, Copy)]
pub struct TrainOptions {
    pub rank: Rank,
    pub method: PcaMethod,
    /// Bytes the band buffers may take.
    pub band_budget: usize,
    /// The probe calibration run first (its refined outline crops the probes the prior learns).
    pub calibration: CalibOptions,
    /// Target pixels the leave-one-out rank and η are chosen on (a strided subset).
    pub eta_pixels: usize,
    /// Keep a raw session's factors in its sensor's mosaic ([`mosaic`]); `false`: three
    /// channels a pixel, as for RGB sessions (`train --rgb-factors`).
    pub mosaic: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            rank: Rank::Auto,
            method: PcaMethod::Gram,
            band_budget: 16 << 20,
            calibration: CalibOptions::default(),
            eta_pixels: crate::session::lattice::LATTICE_PIXELS,
            mosaic: true,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Session(#[from] SessionError),
    #[error("training the probe prior of channel {channel}: {source}")]
    Solver { channel: usize, source: SolverError },
    #[error(transparent)]
    Calibrate(#[from] CalibrateError),
    #[error("session has {got} captures; training takes at most 65535 (split the sweep into sessions)")]
    TooManyCaptures { got: usize },
    #[error(transparent)]
    FoldEta(#[from] FoldEtaError),
    #[error("choosing the route of typed lights: {0}")]
    Route(Box<crate::pipeline::relight::RelightError>),
}

/// What chose the session's η.
#[derive(Debug, Clone, PartialEq)]
pub enum SessionEtaBy {
    /// Two-fold cross-validation along relight's route ([`fold_eta`]).
    TwoFold,
    /// Leave-one-out: fewer than [`crate::solver::twofold::MIN_CAPTURES`] captures to split.
    TooFewCaptures,
    /// Leave-one-out: a half's prior could not be learnt (the reason).
    HalvesUnusable(crate::solver::SolverError),
}

/// What training did, for the user.
#[derive(Debug, Clone)]
pub struct TrainReport {
    pub meta: FactorMeta,
    pub prior_seconds: f64,
    pub factor_seconds: f64,
    pub band_rows: u32,
    pub calibration: SessionCalibration,
    /// The session's η (relative to σ₁²), recorded for `relight`: the two-fold choice
    /// ([`fold_eta`]), or the leave-one-out one below [`crate::solver::twofold::MIN_CAPTURES`]
    /// captures.
    pub session_eta: f64,
    /// The η closed-form leave-one-out chose with the rank.
    pub loo_eta: f64,
    /// What chose `session_eta`.
    pub eta_by: SessionEtaBy,
    pub eta_seconds: f64,
    /// Seconds the two-fold choice took (sampling the pixels included).
    pub fold_seconds: f64,
    /// The largest rank tried (or the rank asked for).
    pub rank_cap: usize,
    /// Seconds the clip-aware pass's η took to choose ([`clip_eta::choose`]; in `factor_seconds`).
    pub clip_eta_seconds: f64,
    /// Seconds the learnt ball and the typed lights' route took ([`crate::pipeline::typed_route`]).
    pub route_seconds: f64,
}

/// Learns the prior for the three channels from the probe grids (in parallel, one thread each).
pub fn train_priors<G: AsRef<[f32]> + Sync>(
    grids: &[G],
    params: &PriorParams,
) -> Result<Vec<ChannelPrior>, TrainError> {
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..CHANNELS).map(|c| scope.spawn(move || channel_prior(grids, params, c))).collect();
        handles.into_iter().map(|h| h.join().expect("prior thread panicked")).collect()
    })
}

/// As [`train_priors`], a channel after another: one channel's workspace (`m × n` and `n × n`
/// values) at a time, for callers that run on threads of their own.
pub fn train_priors_serially<G: AsRef<[f32]>>(
    grids: &[G],
    params: &PriorParams,
) -> Result<Vec<ChannelPrior>, TrainError> {
    (0..CHANNELS).map(|c| channel_prior(grids, params, c)).collect()
}

/// Channel `c`'s prior from the probe grids.
fn channel_prior<G: AsRef<[f32]>>(grids: &[G], params: &PriorParams, c: usize) -> Result<ChannelPrior, TrainError> {
    let mask = mask_indices();
    let (m, n) = (mask.len(), grids.len());
    let fill = |i: usize, col: &mut [f64]| {
        for (d, &g) in col.iter_mut().zip(mask.iter()) {
            *d = f64::from(grids[i].as_ref()[g * CHANNELS + c]);
        }
    };
    ChannelPrior::train_with(fill, m, n, params, &mut PriorWorkspace::new(m, n))
        .map_err(|source| TrainError::Solver { channel: c, source })
}

/// Trains the session and writes its factors, in the steps the method takes: the ball's
/// calibration, the probe prior, rank and η by leave-one-out, the factor pass at that rank (with
/// the clip map), the clipped values' η, and λ's η along relight's route by two-fold
/// cross-validation.
pub fn train(session: &Session, opts: &TrainOptions) -> Result<TrainReport, TrainError> {
    session.require_captures(MIN_CAPTURES)?;
    let n = session.captures.len();
    if n > usize::from(u16::MAX) {
        return Err(TrainError::TooManyCaptures { got: n });
    }
    let (mut calibration, grids) = calib::calibrate_session(session, &opts.calibration)?;
    let t0 = Instant::now();
    let region = session.manifest.region();
    let cap = match opts.rank {
        Rank::Fixed(k) => k.max(1),
        Rank::Auto => rank_cap(u64::from(region.w) * u64::from(region.h), n),
    };
    let params = PriorParams { method: opts.method, max_rank: cap, ..PriorParams::default() };
    let priors = train_priors(&grids, &params)?;
    // The prior holds what the factor pass needs of the probes.
    drop(grids);
    let prior_seconds = t0.elapsed().as_secs_f64();

    let t2 = Instant::now();
    let (priors, rank_curve, loo_eta, raw) = rank_and_eta(session, priors, opts)?;
    let eta_seconds = t2.elapsed().as_secs_f64();
    let t5 = Instant::now();
    let rank = priors.iter().map(ChannelPrior::rank).max().unwrap_or(1);
    choose_typed_route(session, &mut calibration, &raw, rank, loo_eta, opts.eta_pixels)?;
    drop(raw);
    let route_seconds = t5.elapsed().as_secs_f64();

    let t1 = Instant::now();
    let mut writer = FactorWriter::create(&session.dir)?;
    let (basis, band_rows, clip, mosaic) = factor_pass::write(session, &priors, opts, &mut writer)?;
    let t3 = Instant::now();
    let (clip_eta, clip_curve) = match clip_eta::choose(&writer.dir(), clip, &priors)? {
        Some((best, curve)) => (Some(best.eta), curve),
        None => (None, Vec::new()),
    };
    let clip_eta_seconds = t3.elapsed().as_secs_f64();
    let t4 = Instant::now();
    let (session_eta, eta_curve, eta_by) = two_fold_eta(session, basis.k, clip_eta, loo_eta)?;
    let fold_seconds = t4.elapsed().as_secs_f64();
    let meta = FactorMeta {
        n,
        k: basis.k,
        ranks: priors.iter().map(ChannelPrior::rank).collect(),
        m: priors[0].m,
        region,
        // Filled in by the writer.
        prior_crc: 0,
        b_crc: 0,
        mean_crc: 0,
        sigma1: priors.iter().map(|p| p.sigma[0]).collect(),
        energy: priors.iter().map(|p| p.sigma.iter().map(|s| s * s).sum::<f64>() / p.total_variance).collect(),
        b_layout: String::new(),
        session_eta: Some(session_eta),
        loo_eta: Some(loo_eta),
        eta_curve,
        clip: Some(clip),
        rank_curve,
        clip_eta,
        clip_curve,
        mosaic,
    };
    let factor_seconds = t1.elapsed().as_secs_f64();
    let meta = writer.commit(&priors, meta)?;
    Ok(TrainReport {
        meta,
        prior_seconds,
        factor_seconds,
        band_rows,
        calibration,
        session_eta,
        loo_eta,
        eta_by,
        eta_seconds,
        fold_seconds,
        rank_cap: cap,
        clip_eta_seconds,
        route_seconds,
    })
}

/// The learnt ball and the route of typed lights ([`crate::pipeline::typed_route`]), written into
/// `calibration.json`.
fn choose_typed_route(
    session: &Session,
    cal: &mut SessionCalibration,
    raw: &[Vec<f64>],
    rank: usize,
    model_eta: f64,
    eta_pixels: usize,
) -> Result<(), TrainError> {
    use crate::pipeline::typed_route;
    let grids = (0..session.captures.len()).map(|i| session.probe(i)).collect::<Result<Vec<_>, _>>()?;
    let refs: Vec<&[f32]> = grids.iter().map(Vec::as_slice).collect();
    let dirs: Vec<crate::base::Vec3> = cal.ball.lights.iter().map(|l| l.direction).collect();
    // Fitted at the estimated lights first; where it describes the ball better than the model
    // (a matte ball), again with the lights refined on it, which it keeps.
    let model_misfit = cal.probe_misfit();
    cal.learnt = match typed_route::fit_learnt(session, cal, &refs, &dirs, false) {
        Some((ball, _)) if ball.misfit < model_misfit => {
            typed_route::fit_learnt(session, cal, &refs, &dirs, true).map(|(mut ball, lights)| {
                ball.lights = lights;
                ball
            })
        }
        other => other.map(|(ball, _)| ball),
    };
    let region = session.manifest.region();
    let (rows, cols) =
        crate::pipeline::frames::lattice(region, crate::pipeline::frames::stride_for(region, eta_pixels));
    let values = (rows.len() * cols.len() * CHANNELS) as f64;
    let inputs = typed_route::Inputs { session, cal, grids: &grids, raw, values, rank, model_eta };
    cal.typed_route = typed_route::choose(&inputs)?;
    calib::save(session, cal)?;
    Ok(())
}

/// The priors cut to the chosen rank, the rank curve, leave-one-out's η and the strided Gram.
type RankAndEta = (Vec<ChannelPrior>, Vec<loo::RankPoint>, f64, Vec<Vec<f64>>);

/// Rank and η by leave-one-out, from the target Gram over a strided subset of the pixels,
/// before the factor pass (which writes `B` at the chosen rank): the priors cut to the rank,
/// the curve it was chosen on (empty when the rank was given), the η and the Gram.
fn rank_and_eta(session: &Session, priors: Vec<ChannelPrior>, opts: &TrainOptions) -> Result<RankAndEta, TrainError> {
    let raw = crate::pipeline::grams::strided_gram(session, session.captures.len(), opts.eta_pixels)?;
    Ok(match opts.rank {
        Rank::Fixed(_) => {
            let eta = loo::session_eta(&priors, &raw);
            (priors, Vec::new(), eta, raw)
        }
        Rank::Auto => {
            let top = priors.iter().map(ChannelPrior::rank).max().unwrap_or(1);
            let (curve, chosen) = loo::choose_rank_eta(&priors, &raw, &loo::rank_grid(top));
            (priors.iter().map(|p| p.truncated(chosen.rank)).collect(), curve, chosen.eta, raw)
        }
    })
}

/// λ's η along the route `relight` takes, at rank `k`, by two-fold cross-validation; the probes
/// are read again (the prior let go of them before the factor pass). Leave-one-out's `loo_eta`
/// stands where there are too few captures to split, or a half has no prior to learn (every
/// odd capture the same, say, though the whole set varies), and the user is told why.
fn two_fold_eta(
    session: &Session,
    k: usize,
    clip_eta: Option<f64>,
    loo_eta: f64,
) -> Result<(f64, Vec<crate::solver::twofold::FoldPoint>, SessionEtaBy), TrainError> {
    let route = Route { rank: k, clip_eta, free_sum_beyond: Some(sum_rule::TOLERANCE) };
    Ok(match fold_eta::choose(session, &route, &loo::session_grid()) {
        Ok(Some((best, curve))) => (best.eta, curve, SessionEtaBy::TwoFold),
        Ok(None) => (loo_eta, Vec::new(), SessionEtaBy::TooFewCaptures),
        Err(FoldEtaError::Solver(e)) => {
            tracing::warn!("two-fold cross-validation failed ({e}); the session keeps leave-one-out's η");
            (loo_eta, Vec::new(), SessionEtaBy::HalvesUnusable(e))
        }
        Err(e) => return Err(e.into()),
    })
}
