//! Which probe a typed light (`--light`) is solved on, chosen by leave-one-out at training.
//!
//! Three routes give the probe of a light from direction `l`:
//!
//! * **model**: the calibrated Phong + Fresnel ball rendered under it ([`super::relight::synthetic_grid`]);
//! * **learnt**: the ball learnt from the captures ([`crate::probe::learnt`]), a shading curve
//!   and an albedo map fitted to the captured probes at their estimated lights;
//! * **captured**: the captured probes themselves interpolated at `l` as RTI does with its
//!   images, `S(l) = Σ_i w_i(l) S_i` with PTM's weights ([`super::known_lights::ptm_weights`])
//!   over the [`LOCAL`] captures whose estimated lights lie nearest.
//!
//! A mirror or glossy ball shows each light as a highlight, which a rendered ball places right
//! and no combination of sparse captures can match (MAP then spends λ on the highlight); the
//! interpolated probe is a combination of the captures by construction. A real matte ball is
//! not the model's ball, which the learnt ball is fitted to.
//!
//! For [`HELD`] captures `j` spread over the sweep, the prior is learnt again without `j`, each
//! route's probe is formed at `j`'s estimated light from the other captures alone, solved by MAP
//! at each η of [`ETAS`] (the model at the session's rendered-probe η, as `relight --light`
//! solves it), and `Σ λ_i T_i` is scored against `j`'s own frame on the strided target Gram
//! (`known_lights::held_out_psnr`, after one best gain). The route and η of the best
//! mean score are kept in `calibration.json`; a tie keeps the model.

use crate::base::Vec3;
use crate::pipeline::calib::{self, SessionCalibration};
use crate::pipeline::known_lights::{held_out_psnr, ptm_weights};
use crate::pipeline::relight::{self, synthetic_grid, RelightError};
use crate::pipeline::train::{train_priors_serially, TrainError};
use crate::probe::calibrate::RENDER_DIRECTIONS;
use crate::probe::directions::DirectionSet;
use crate::probe::learnt::{self, LearntBall};
use crate::session::Session;
use crate::solver::PriorParams;
use serde::{Deserialize, Serialize};

/// Captures held out in turn.
pub const HELD: usize = 12;
/// The captured route interpolates from at most this many nearest captures.
pub const LOCAL: usize = 24;
/// How far (dB) below the captured route's score the learnt ball is still preferred.
pub const PREFER_LEARNT: f64 = 0.1;
/// The η (relative to `σ₁²`) tried for the learnt and the captured routes.
pub const ETAS: [f64; 5] = [1e-3, 3e-3, 1e-2, 3e-2, 1e-1];

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TypedRoute {
    Model,
    Learnt,
    Captured,
}

impl TypedRoute {
    pub fn describe(self) -> &'static str {
        match self {
            TypedRoute::Model => "the model ball",
            TypedRoute::Learnt => "the learnt ball",
            TypedRoute::Captured => "the captured probes interpolated",
        }
    }
}

/// One route at one η, its mean held-out PSNR (dB).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RouteScore {
    pub route: TypedRoute,
    pub eta: f64,
    pub psnr: f64,
}

/// The route typed lights take, its η, and every score it was chosen from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RouteChoice {
    pub route: TypedRoute,
    pub eta: f64,
    pub held_out: usize,
    pub scores: Vec<RouteScore>,
}

impl RouteChoice {
    /// The best score of `route` over its η.
    pub fn best_of(&self, route: TypedRoute) -> Option<RouteScore> {
        self.scores.iter().filter(|s| s.route == route).copied().max_by(|a, b| a.psnr.total_cmp(&b.psnr))
    }
}

/// The weights of the captured route at `at` for captures lit from `dirs` (see the module
/// docs): PTM over the [`LOCAL`] nearest, zero elsewhere; `None` where they do not fix PTM's
/// six coefficients.
pub fn captured_weights(dirs: &[Vec3], at: Vec3) -> Option<Vec<f64>> {
    let mut order: Vec<usize> = (0..dirs.len()).collect();
    order.sort_by(|&a, &b| dirs[b].dot(&at).total_cmp(&dirs[a].dot(&at)));
    order.truncate(LOCAL);
    let near: Vec<Vec3> = order.iter().map(|&i| dirs[i]).collect();
    let w = ptm_weights(&near, at)?;
    let mut all = vec![0.0; dirs.len()];
    for (&i, x) in order.iter().zip(w) {
        all[i] = x;
    }
    Some(all)
}

/// `Σ_i w_i S_i` over the probe grids.
pub fn combine(grids: &[&[f32]], w: &[f64]) -> Vec<f32> {
    let mut out = vec![0.0f32; grids.first().map_or(0, |g| g.len())];
    for (g, &x) in grids.iter().zip(w).filter(|(_, &x)| x != 0.0) {
        for (o, v) in out.iter_mut().zip(g.iter()) {
            *o += x as f32 * v;
        }
    }
    out
}

/// The learnt ball fitted to `grids` at the lights `dirs` (at most [`learnt::FITTED`] of them,
/// spread over the sweep), and every capture's light direction: with `refine`, each refined
/// on the learnt ball ([`LearntBall::light_of`]), else `dirs` as given.
pub fn fit_learnt(
    session: &Session,
    cal: &SessionCalibration,
    grids: &[&[f32]],
    dirs: &[Vec3],
    refine: bool,
) -> Option<(LearntBall, Vec<Vec3>)> {
    let view = cal.view(session);
    let pick = crate::base::evenly(grids.len().min(dirs.len()), learnt::FITTED);
    let g: Vec<&[f32]> = pick.iter().map(|&i| grids[i]).collect();
    let lights: Vec<learnt::Light> =
        pick.iter().map(|&i| learnt::Light { direction: dirs[i], colour: [1.0; 3] }).collect();
    let (ball, _) = LearntBall::fit(&view, &learnt::cells_of(&view), &g, &lights, refine)?;
    let all = if refine { ball.lights_of(grids, dirs) } else { dirs.to_vec() };
    Some((ball, all))
}

/// Per element of the channel probe vectors, the rows a route's probe is solved on: the model
/// ball's cells, the learnt ball's, or (for captured probes, which are photos) all.
pub fn rows(session: &Session, cal: &SessionCalibration, route: TypedRoute, learnt: Option<&LearntBall>) -> Vec<bool> {
    let mask = crate::probe::mask_indices();
    match (route, learnt) {
        (TypedRoute::Learnt, Some(b)) => {
            let cells: std::collections::HashSet<usize> = b.cells.iter().copied().collect();
            mask.iter().map(|c| cells.contains(c)).collect()
        }
        (TypedRoute::Captured, _) => vec![true; mask.len()],
        _ => calib::ball_rows(session, cal),
    }
}

/// The model ball's probe of a small light from `direction` at the captures' exposure, cut to
/// where the captured lights reached, and the share of its power kept.
pub fn model_probe(
    session: &Session,
    cal: &SessionCalibration,
    set: &DirectionSet,
    direction: Vec3,
) -> (Vec<f32>, f64) {
    let (radiance, kept) = cal.ball.reached(set, &set.disc_light(direction, 0.0, [1.0; 3], cal.exposure()));
    (synthetic_grid(session, cal, set, &radiance, false), kept)
}

/// What [`choose`] needs of the trained session.
pub struct Inputs<'a> {
    pub session: &'a Session,
    pub cal: &'a SessionCalibration,
    /// The captured probe grids.
    pub grids: &'a [Vec<f32>],
    /// The strided target Gram per channel, and how many values it sums.
    pub raw: &'a [Vec<f64>],
    pub values: f64,
    /// The prior's rank and the η of rendered probes.
    pub rank: usize,
    pub model_eta: f64,
}

/// One held-out fold of [`choose`]: what it needs of the session and the candidates scored.
struct Fold<'a> {
    inp: &'a Inputs<'a>,
    dirs: &'a [Vec3],
    set: &'a DirectionSet,
    params: &'a PriorParams,
    mask: &'a [usize],
    candidates: &'a [(TypedRoute, f64)],
    learnt_ok: bool,
}

impl Fold<'_> {
    /// Each candidate's held-out PSNR at capture `j` (the prior and the learnt ball learnt
    /// from the other captures); `-∞` where the route gives no probe.
    fn scores(&self, j: usize) -> Result<Vec<f64>, TrainError> {
        let (inp, dirs) = (self.inp, self.dirs);
        let n = inp.grids.len();
        let rest: Vec<usize> = (0..n).filter(|&i| i != j).collect();
        let refs: Vec<&[f32]> = rest.iter().map(|&i| inp.grids[i].as_slice()).collect();
        let rest_dirs: Vec<Vec3> = rest.iter().map(|&i| dirs[i]).collect();
        // A channel at a time: the folds run on two threads already.
        let priors = train_priors_serially(&refs, self.params)?;
        let fitted = self.learnt_ok.then(|| fit_learnt(inp.session, inp.cal, &refs, &rest_dirs, true)).flatten();
        let ball = fitted.as_ref().map(|(b, _)| b);
        // The learnt ball's view of the lights, where it describes the ball better than the model.
        let sees = ball.filter(|b| b.misfit < inp.cal.probe_misfit());
        // The held-out light as the calibration estimated it, and as the others' learnt ball
        // sees it (what a user's typed light would be after `train`).
        let (model, kept) = model_probe(inp.session, inp.cal, self.set, dirs[j]);
        let at = sees.map_or(dirs[j], |b| b.light_of(&inp.grids[j], dirs[j]));
        let learnt = ball.map(|b| b.render(self.set, &self.set.disc_light(at, 0.0, [1.0; 3], 1.0)));
        let seen = fitted.as_ref().filter(|_| sees.is_some()).map_or(&rest_dirs, |(_, d)| d);
        let captured = captured_weights(seen, at).map(|w| combine(&refs, &w));
        let route_rows = [TypedRoute::Model, TypedRoute::Learnt, TypedRoute::Captured]
            .map(|r| (r, rows(inp.session, inp.cal, r, ball)));
        let mut out = Vec::with_capacity(self.candidates.len());
        for &(route, eta) in self.candidates {
            let grid = match route {
                TypedRoute::Model => Some(&model),
                TypedRoute::Learnt => learnt.as_ref(),
                TypedRoute::Captured => captured.as_ref(),
            };
            let Some(grid) = grid else {
                out.push(f64::NEG_INFINITY);
                continue;
            };
            let keep = route_rows.iter().find(|(r, _)| *r == route).map_or(&[][..], |(_, k)| k.as_slice());
            let power = if route == TypedRoute::Model { kept } else { 1.0 };
            let sols = relight::solve_at_power(grid, power, |unit| {
                relight::solve_on_ball(&priors, self.mask, keep, unit, Some(eta), 0.0, eta)
            })
            .map_err(|e: RelightError| TrainError::Route(Box::new(e)))?;
            let lambdas: Vec<Vec<f64>> = sols.iter().zip(&priors).map(|(s, p)| s.lambda(p)).collect();
            out.push(held_out_psnr(inp.raw, &rest, j, inp.values, &lambdas));
        }
        Ok(out)
    }
}

/// Chooses the route (module docs); `None` below 8 captures.
pub fn choose(inp: &Inputs) -> Result<Option<RouteChoice>, TrainError> {
    let n = inp.grids.len();
    if n < 8 || inp.cal.ball.lights.len() != n {
        return Ok(None);
    }
    let dirs: Vec<Vec3> = inp.cal.ball.lights.iter().map(|l| l.direction).collect();
    let set = DirectionSet::fibonacci(RENDER_DIRECTIONS);
    let params = PriorParams { max_rank: inp.rank.max(1), ..PriorParams::default() };
    let mask = crate::probe::mask_indices();
    let mut candidates: Vec<(TypedRoute, f64)> = vec![(TypedRoute::Model, inp.model_eta)];
    for route in [TypedRoute::Learnt, TypedRoute::Captured] {
        candidates.extend(ETAS.iter().map(|&e| (route, e)));
    }
    // The learnt ball is tried where, fitted to every capture, it describes the ball better
    // than the model (a glossy ball's highlights it cannot render).
    let learnt_ok = inp.cal.learnt.as_ref().is_some_and(|b| b.misfit < inp.cal.probe_misfit());
    let held = crate::base::evenly(n, HELD);
    // The folds on two threads, every other one each; their scores summed in the folds' order.
    let mut scores_of: Vec<Result<Vec<f64>, TrainError>> = held.iter().map(|_| Ok(Vec::new())).collect();
    let (evens, odds): (Vec<_>, Vec<_>) =
        held.iter().copied().zip(scores_of.iter_mut()).enumerate().partition(|(f, _)| f % 2 == 0);
    let fold = Fold { inp, dirs: &dirs, set: &set, params: &params, mask: &mask, candidates: &candidates, learnt_ok };
    crate::base::bands::on_two_threads((evens, odds), |folds| {
        for (_, (j, out)) in folds {
            *out = fold.scores(j);
        }
    });
    let mut sums = vec![0.0; candidates.len()];
    for fold_scores in scores_of {
        for (sum, x) in sums.iter_mut().zip(fold_scores?) {
            *sum += x;
        }
    }
    let scores: Vec<RouteScore> = candidates
        .iter()
        .zip(&sums)
        .filter(|(_, s)| s.is_finite())
        .map(|(&(route, eta), &s)| RouteScore { route, eta, psnr: s / held.len() as f64 })
        .collect();
    let best = scores.iter().copied().fold(None::<RouteScore>, |b, s| match b {
        Some(b) if b.psnr >= s.psnr => Some(b),
        _ => Some(s),
    });
    // Within `PREFER_LEARNT` of the best, the learnt ball: it renders maps too, which the
    // captured probes cannot.
    let learnt =
        scores.iter().copied().filter(|s| s.route == TypedRoute::Learnt).max_by(|a, b| a.psnr.total_cmp(&b.psnr));
    let best = match (best, learnt) {
        (Some(b), Some(l)) if b.route == TypedRoute::Captured && l.psnr >= b.psnr - PREFER_LEARNT => Some(l),
        (b, _) => b,
    };
    Ok(best.map(|b| RouteChoice { route: b.route, eta: b.eta, held_out: held.len(), scores }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn captured_weights_interpolate_from_the_nearest_captures_only() {
        let dirs = crate::synth::rig::dome_directions(60);
        let at = Vec3::new(0.2, 0.5, 0.8).normalize();
        let w = captured_weights(&dirs, at).unwrap();
        assert_eq!(w.len(), 60);
        assert_eq!(w.iter().filter(|&&x| x != 0.0).count(), LOCAL);
        // The weights reproduce a constant and a biquadratic of the nearest lights exactly.
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let f = |d: Vec3| 0.4 + 0.3 * d[0] - 0.6 * d[1] * d[1] + 0.2 * d[0] * d[1];
        let got: f64 = w.iter().zip(&dirs).map(|(w, &d)| w * f(d)).sum();
        assert!((got - f(at)).abs() < 1e-9);
        // The farthest light carries no weight.
        let far = (0..60).min_by(|&a, &b| dirs[a].dot(&at).total_cmp(&dirs[b].dot(&at))).unwrap();
        assert_eq!(w[far], 0.0);
        // Five captures cannot fix PTM's six coefficients.
        assert!(captured_weights(&dirs[..5], at).is_none());
    }

    #[test]
    fn combine_sums_the_weighted_grids() {
        let a = [1.0f32, 2.0, 3.0];
        let b = [0.5f32, 0.0, -1.0];
        assert_eq!(combine(&[&a, &b], &[2.0, -1.0]), vec![1.5, 4.0, 7.0]);
    }

    #[test]
    fn a_route_choice_reports_each_routes_best() {
        let s = |route, eta, psnr| RouteScore { route, eta, psnr };
        let c = RouteChoice {
            route: TypedRoute::Captured,
            eta: 1e-2,
            held_out: 12,
            scores: vec![
                s(TypedRoute::Model, 3e-3, 26.8),
                s(TypedRoute::Captured, 1e-3, 30.4),
                s(TypedRoute::Captured, 1e-2, 30.7),
            ],
        };
        assert_eq!(c.best_of(TypedRoute::Captured).map(|s| s.eta), Some(1e-2));
        assert_eq!(c.best_of(TypedRoute::Learnt), None);
    }
}
