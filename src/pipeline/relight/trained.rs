//! A trained session loaded for relighting: its factors' metadata, the per-channel priors, the
//! probe calibration, and how a probe is solved on them (a photo on every cell, a rendered
//! probe on the ball's own cells). What one relight asks for apart from that is
//! [`crate::pipeline::relight::options::RelightOptions`].

use super::predictors::EstimateCache;
use crate::pipeline::calib::{self, SessionCalibration};
use crate::pipeline::relight::synthetic::{solve_at_power, solve_on_ball, source_route};
use crate::pipeline::relight::{ProbeSource, RelightError};
use crate::pipeline::typed_route;
use crate::probe;
use crate::session::factors::{self, FactorMeta};
use crate::session::{Session, SessionError};
use crate::solver::bounded;
use crate::solver::factors::CHANNELS;
use crate::solver::map::{self, MapOptions, MapWorkspace};
use crate::solver::{ChannelPrior, MapSolution};
use std::sync::Arc;

/// A trained session, ready to relight: what `train` wrote, loaded once.
#[derive(Clone)]
pub struct Trained {
    pub meta: FactorMeta,
    pub priors: Vec<ChannelPrior>,
    pub mask: Vec<usize>,
    pub calibration: Option<SessionCalibration>,
    /// The clip-aware pass's last predictions, for the next relight of this load (and its
    /// clones) at the same η.
    pub estimates: Arc<EstimateCache>,
}

impl Trained {
    pub fn load(session: &Session) -> Result<Self, SessionError> {
        let meta = factors::load_meta(&session.dir)?;
        let priors = factors::load_priors(&session.dir, &meta)?;
        let calibration = calib::load(session)?;
        Ok(Trained { meta, priors, mask: probe::mask_indices(), calibration, estimates: Arc::default() })
    }

    /// Per element of the channel probe vectors, whether it lies on the ball as the calibration
    /// sees it (the cells a synthetic probe is fitted on); all true without a calibration.
    pub fn ball_rows(&self, session: &Session) -> Vec<bool> {
        match &self.calibration {
            Some(cal) => calib::ball_rows(session, cal),
            None => vec![true; self.mask.len()],
        }
    }

    /// MAP solutions for a synthetic probe: fitted on the ball's cells only (a photo's rim shows
    /// background there, a rendered ball does not), at `eta_relative` if given. Otherwise η
    /// follows the discrepancy principle ([`crate::solver::masked::discrepancy_eta`]): a rendered probe is
    /// only as right as a typed light's render of a captured one, relative misfit
    /// `δ² =` [`SessionCalibration::probe_misfit`] (`typed_light`), so it is fitted no
    /// closer than that, and never with a smaller η than leave-one-out's (`floor`, [`FactorMeta::rendered_eta`]).
    ///
    /// `power` is the probe's light power relative to the captures' ([`solve_at_power`]).
    ///
    /// A probe off the model ball ([`crate::pipeline::typed_route`]) is fitted on the rows of
    /// its route: the learnt ball's cells, or every cell for interpolated captured probes.
    pub fn solve_synthetic(
        &self,
        session: &Session,
        source: &ProbeSource,
        grid: &[f32],
        eta_relative: Option<f64>,
        floor: f64,
        power: f64,
    ) -> Result<Vec<MapSolution>, RelightError> {
        let keep = match (&self.calibration, source_route(self, source)) {
            (Some(cal), Some(route)) => typed_route::rows(session, cal, route, cal.learnt.as_ref()),
            _ => self.ball_rows(session),
        };
        let delta2 = self.calibration.as_ref().map(SessionCalibration::probe_misfit);
        solve_at_power(grid, power, |unit| match delta2 {
            Some(d2) => solve_on_ball(&self.priors, &self.mask, &keep, unit, eta_relative, d2, floor),
            None => {
                solve_on_ball(&self.priors, &self.mask, &keep, unit, Some(eta_relative.unwrap_or(floor)), 0.0, floor)
            }
        })
    }

    /// Share of a probe's deviation from the mean probe `‖S − S̄‖²` that lies outside the span
    /// the prior keeps (`‖(I − U_kU_kᵀ)(S − S̄)‖²`), over all channels: near 0 for a light like
    /// the captured ones, near 1 for one the captures never saw.
    pub fn outside_span(&self, grid: &[f32]) -> f64 {
        let (mut out, mut total) = (0.0, 0.0);
        for (c, prior) in self.priors.iter().enumerate() {
            let s = probe::channel_vector(grid, &self.mask, c);
            let mut centred = vec![0.0; prior.m];
            let mut p = vec![0.0; prior.rank()];
            if let Ok(r0) = prior.project(&s, &mut centred, &mut p) {
                total += r0;
                out += (r0 - p.iter().map(|x| x * x).sum::<f64>()).max(0.0);
            }
        }
        if total > 0.0 {
            out / total
        } else {
            0.0
        }
    }

    /// MAP solutions for a probe photo's grid, one per channel, its values at or above `level`
    /// taken as lower bounds ([`crate::solver::bounded`]) when `censor` holds; with the count
    /// of rows (cells × channels) taken so and of those fitted above their clip.
    pub fn solve_photo(
        &self,
        grid: &[f32],
        opts: &MapOptions,
        level: f32,
        censor: bool,
    ) -> Result<(Vec<MapSolution>, Censored), RelightError> {
        if !censor {
            return Ok((self.solve(grid, opts)?, Censored::default()));
        }
        let mut censored = Censored::default();
        let solutions = (0..CHANNELS)
            .map(|c| {
                let s = probe::channel_vector(grid, &self.mask, c);
                let mut ws = MapWorkspace::new(&self.priors[c]);
                let b = bounded::solve_bounded(&self.priors[c], &s, f64::from(level), opts, &mut ws)
                    .map_err(|source| RelightError::Solver { channel: c, source })?;
                censored.bounds += b.bounded;
                censored.raised += b.raised;
                Ok(b.solution)
            })
            .collect::<Result<Vec<_>, RelightError>>()?;
        Ok((solutions, censored))
    }

    /// MAP solutions for a probe grid, one per channel.
    pub fn solve(&self, grid: &[f32], opts: &MapOptions) -> Result<Vec<MapSolution>, RelightError> {
        (0..CHANNELS)
            .map(|c| {
                let s = probe::channel_vector(grid, &self.mask, c);
                let mut ws = MapWorkspace::new(&self.priors[c]);
                map::solve(&self.priors[c], &s, opts, &mut ws)
                    .map_err(|source| RelightError::Solver { channel: c, source })
            })
            .collect()
    }
}

/// How a probe photo's clipped values entered its solve ([`Trained::solve_photo`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Censored {
    /// Values (cells × channels) at the clip, taken as lower bounds.
    pub bounds: usize,
    /// Of those, the values the fit puts above the clip: where the light was brighter than the
    /// photo shows.
    pub raised: usize,
}
