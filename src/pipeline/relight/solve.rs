//! Solving a novel probe for its coefficients: η as the user chose it, and the sum rule.

use crate::pipeline::relight::options::RelightOptions;
use crate::pipeline::relight::sum_rule::{self, SumChoice};
use crate::pipeline::relight::{Censored, ProbeSource, RelightError, Trained};
use crate::pipeline::typed_route::TypedRoute;
use crate::session::{Session, SessionError};
use crate::solver::map::{MapOptions, SumRule};
use crate::solver::{Eta, MapSolution};

/// How η is chosen for a relight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EtaChoice {
    /// The session's η (chosen at train time): for probe photos the two-fold choice along the
    /// route ([`crate::solver::twofold`]), for rendered probes leave-one-out's
    /// ([`crate::session::factors::FactorMeta::rendered_eta`]). Over 16 lights and maps per scene,
    /// relit as `relight` writes them, leave-one-out's η beat the discrepancy rule (`auto`) by
    /// 0.3–1.2 dB on three snooker scenes and 1.1 dB on the gray ball; the discrepancy rule won
    /// by 2.4 dB on the chrome ball (docs/history.md).
    Session,
    /// Generalised cross-validation per probe photo (`gcv`); a rendered probe is noise-free, so
    /// GCV would drive it to the bottom of its range: lights and maps use the discrepancy
    /// principle at a typed light's misfit instead, never below the session's η. Below the
    /// session's η on every scene measured (docs/fidelity.md), so never a default.
    Gcv,
    /// Relative to σ₁².
    Given(f64),
}

impl std::fmt::Display for EtaChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EtaChoice::Session => f.write_str("session"),
            EtaChoice::Gcv => f.write_str("gcv"),
            EtaChoice::Given(v) => write!(f, "{v:e}"),
        }
    }
}

impl std::str::FromStr for EtaChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "session" => Ok(EtaChoice::Session),
            other => match other.parse::<Eta>() {
                Ok(Eta::Gcv) => Ok(EtaChoice::Gcv),
                Ok(Eta::Relative(v)) => Ok(EtaChoice::Given(v)),
                Err(_) if other.eq_ignore_ascii_case("auto") => Err(crate::solver::ETA_AUTO_RETIRED.to_owned()),
                Err(_) => Err(format!(
                    "η must be `session` (the η chosen at train time), `gcv` (generalised cross-validation per probe photo) or a finite number ≥ 0 relative to σ₁², got `{other}`"
                )),
            },
        }
    }
}

/// A probe solved: the solutions and what chose η and the sum rule.
#[derive(Debug, Clone)]
pub struct Solved {
    pub solutions: Vec<MapSolution>,
    /// How η was chosen ("the session's two-fold η", "GCV per probe", ...).
    pub eta_by: &'static str,
    pub sum: SumRule,
    /// Why the sum rule is what it is ([`sum_rule::explain`]).
    pub sum_by: String,
    /// Share of a typed light's power left out, coming from where no captured light reached
    /// the ball ([`crate::pipeline::relight::light_cut`]); 0 for photos and maps.
    pub cut: f64,
    /// How a photo's clipped values entered the solve ([`Trained::solve_photo`]).
    pub censored: Censored,
}

/// Solves a probe of `source` with the η and the sum rule `opts` choose (and its censoring of a
/// photo's clipped cells). Synthetic probes are solved on the ball's cells
/// ([`Trained::solve_synthetic`]) with `Σλ = 1`: they are rendered at the captures' power (a
/// typed light partly cut keeps `Σλ` = the share left, [`crate::pipeline::relight::light_cut`]).
pub fn solve_source(
    session: &Session,
    trained: &Trained,
    source: &ProbeSource,
    grid: &[f32],
    opts: &RelightOptions,
) -> Result<Solved, RelightError> {
    let (choice, second_pass) = (opts.eta, opts.second_pass);
    let synthetic =
        matches!(source, ProbeSource::Light { .. } | ProbeSource::Envmap { .. } | ProbeSource::BuiltinEnvmap { .. });
    let meta = &trained.meta;
    let untrained = || RelightError::Session(SessionError::NotTrained { path: session.dir.clone() });
    if synthetic {
        let floor = meta.rendered_eta().ok_or_else(untrained)?;
        let cut = crate::pipeline::relight::light_cut(trained, source);
        let power = 1.0 - cut;
        let route = crate::pipeline::relight::source_route(trained, source);
        let route_eta =
            trained.calibration.as_ref().and_then(|c| c.route_eta()).filter(|_| route != Some(TypedRoute::Model));
        let solve = |eta| trained.solve_synthetic(session, source, grid, eta, floor, power);
        let (solutions, eta_by) = match (choice, route_eta) {
            (EtaChoice::Given(v), _) => (solve(Some(v))?, "given"),
            (_, Some(v)) => (solve(Some(v))?, "the η train chose for typed lights on this route (leave-one-out)"),
            (EtaChoice::Session, None) => {
                (solve(Some(floor))?, "the session's leave-one-out η (rendered probes keep it)")
            }
            (EtaChoice::Gcv, None) => (
                solve(None)?,
                "the discrepancy principle at a typed light's misfit, at least the session's leave-one-out η",
            ),
        };
        let sum_by = if power < 1.0 {
            format!("Σλ = {power:.2}: the share of the light that comes from where the captured lights reached")
        } else {
            "Σλ = 1: a rendered probe has the captures' power".to_owned()
        };
        return Ok(Solved { solutions, eta_by, sum: SumRule::One, sum_by, cut, censored: Censored::default() });
    }
    let (eta, which) = match choice {
        EtaChoice::Given(v) => (Eta::Relative(v), "given"),
        EtaChoice::Gcv => (Eta::Gcv, "GCV per probe"),
        EtaChoice::Session => (
            Eta::Relative(meta.session_eta.ok_or_else(untrained)?),
            // `eval --eta VALUE` records over the trained choice and keeps the curve and
            // leave-one-out's η, so a session η that is neither's was recorded by it.
            match crate::solver::twofold::choose(&meta.eta_curve) {
                Some(best) if Some(best.eta) == meta.session_eta => {
                    "the session's two-fold η (cross-validated along relight's route)"
                }
                None if meta.loo_eta.is_none() || meta.loo_eta == meta.session_eta => "the session's leave-one-out η",
                _ => "the session's η, as `eval --eta` recorded it",
            },
        ),
    };
    // Values at the photo's clip are lower bounds of the light (censored), under either sum rule.
    let level = source.clip_level().unwrap_or(crate::probe::model::CENSOR_LEVEL);
    let solve = |sum| trained.solve_photo(grid, &MapOptions { eta, second_pass, sum }, level, opts.censor_probe);
    let ((solutions, censored), sum, fitted) = match opts.sum {
        SumChoice::One => {
            let s = solve(SumRule::One)?;
            (s, SumRule::One, f64::NAN)
        }
        choice => {
            let free = solve(SumRule::Free)?;
            let fitted = sum_rule::mean_sum(&free.0);
            if choice == SumChoice::Free || sum_rule::keeps_free(fitted) {
                (free, SumRule::Free, fitted)
            } else {
                (solve(SumRule::One)?, SumRule::One, fitted)
            }
        }
    };
    let sum_by = sum_rule::explain(opts.sum, sum, fitted);
    Ok(Solved { solutions, eta_by: which, sum, sum_by, cut: 0.0, censored })
}
