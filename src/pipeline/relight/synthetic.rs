//! Synthetic probes: the calibrated ball rendered under a typed light or an environment map, as
//! the camera would have seen it through the session's crop, and their MAP solution on the
//! ball's own cells with η by the discrepancy principle.

use crate::base::LinearImage;
use crate::pipeline::calib::SessionCalibration;
use crate::pipeline::relight::{ProbeSource, RelightError, Trained};
use crate::pipeline::typed_route::{self, TypedRoute};
use crate::probe::calibrate::RENDER_DIRECTIONS;
use crate::probe::{self, ball, directions::DirectionSet, envmap};
use crate::session::Session;
use crate::solver::masked;
use crate::solver::{ChannelPrior, MapSolution};

/// MAP solutions for a synthetic probe fitted on the rows `keep` of the channel vectors, at
/// `eta_relative` if given, else by the discrepancy principle at relative error `delta2`, never
/// below `floor` (see [`crate::pipeline::relight::Trained::solve_synthetic`]); one η for all channels.
pub fn solve_on_ball(
    priors: &[ChannelPrior],
    mask: &[usize],
    keep: &[bool],
    grid: &[f32],
    eta_relative: Option<f64>,
    delta2: f64,
    floor: f64,
) -> Result<Vec<MapSolution>, RelightError> {
    let systems: Vec<masked::MaskedSystem> = priors.iter().map(|p| masked::MaskedSystem::new(p, keep)).collect();
    let probes: Vec<Vec<f64>> = (0..priors.len()).map(|c| probe::channel_vector(grid, mask, c)).collect();
    let eta = match eta_relative {
        Some(v) => v,
        None => masked::discrepancy_eta(&systems, &probes, delta2, floor, 1.0)
            .map_err(|source| RelightError::Solver { channel: 0, source })?,
    };
    systems
        .iter()
        .zip(&probes)
        .enumerate()
        .map(|(c, (sys, s))| sys.solve(s, eta).map_err(|source| RelightError::Solver { channel: c, source }))
        .collect()
}

/// Solves a rendered probe whose light carries `power` of the captures' (1 for a rendered
/// light or map; less for a typed light cut where no captured light reached,
/// [`crate::pipeline::relight::light_cut`]) by `solve` at unit power, with its `Σλ = 1`, and scales the
/// solution by `power`: `Σλ = power`, the object lit as much as the light that is left. A light
/// cut to nothing leaves the object dark, where `Σλ = 1` alone would bring back the mean image.
pub fn solve_at_power(
    grid: &[f32],
    power: f64,
    solve: impl FnOnce(&[f32]) -> Result<Vec<MapSolution>, RelightError>,
) -> Result<Vec<MapSolution>, RelightError> {
    let power = if power.is_finite() { power.clamp(0.0, 1.0) } else { 1.0 };
    if power >= 1.0 {
        return solve(grid);
    }
    let unit: Vec<f32> = grid.iter().map(|&x| if power > 0.0 { (f64::from(x) / power) as f32 } else { x }).collect();
    Ok(solve(&unit)?.iter().map(|s| s.scaled(power)).collect())
}

/// A synthetic probe: the calibrated ball under `radiance` (unit power, on `set`) as the camera
/// sees it. With `weigh`, the light is weighted by where the sweep lit the ball from (light from
/// elsewhere is blocked, by the table for one, or was never captured; the weight fades out past
/// the lit region, [`crate::probe::calibrate::Calibration::covered`]), and what remains is
/// brought to unit power, the median power the captures' lights brought the ball (by at most
/// 4×): what an environment map needs, whose light comes from everywhere. A typed light is
/// rendered as given: the caller cuts it to the wider region the captured lights reached
/// ([`crate::probe::calibrate::Calibration::reached`]; the lit region itself would remove a
/// light between a dome's sparse lights) and keeps its power. Values are clipped at sensor
/// white, as the camera clips.
pub fn synthetic_grid(
    session: &Session,
    cal: &SessionCalibration,
    set: &DirectionSet,
    radiance: &[[f32; 3]],
    weigh: bool,
) -> Vec<f32> {
    let (covered, kept) = if weigh { cal.ball.covered(set, radiance) } else { (radiance.to_vec(), 1.0) };
    let gain = (1.0 / kept.max(MIN_KEPT)) as f32;
    let covered: Vec<[f32; 3]> = covered.iter().map(|r| r.map(|x| x * gain)).collect();
    let mut grid = match (cal.route(), &cal.learnt) {
        (TypedRoute::Learnt, Some(learnt)) => learnt.render(set, &covered),
        _ => ball::render_view(&cal.ball.material(), &cal.view(session), set, &covered),
    };
    // The camera clips at white, and so did every captured probe: a rendered highlight above it
    // would lie far outside their span.
    grid.iter_mut().for_each(|x| *x = x.min(1.0));
    grid
}

/// The smallest share of a synthetic light's power that is brought back up to unit power.
const MIN_KEPT: f64 = 0.25;

/// The calibrated ball under an environment map scaled to unit power.
pub fn envmap_grid(session: &Session, cal: &SessionCalibration, map: &LinearImage, yaw: f64) -> Vec<f32> {
    let set = DirectionSet::fibonacci(RENDER_DIRECTIONS);
    let raw = envmap::to_directions(map, &set, yaw, 1.0);
    let (radiance, _) = envmap::scale_to_power(&raw, &set, 1.0);
    synthetic_grid(session, cal, &set, &radiance, true)
}

/// A typed light's radiance at the captured probes' exposure on the render set, cut to where
/// the captured lights reached ([`Calibration::reached`](crate::probe::calibrate::Calibration::reached)), and the
/// share of its power kept.
pub(super) fn typed_light(
    cal: &SessionCalibration,
    direction: [f64; 3],
    spread_deg: f64,
) -> Result<(DirectionSet, Vec<[f32; 3]>, f64), RelightError> {
    let len = direction.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(len.is_finite() && len > 0.0 && spread_deg.is_finite() && (0.0..=90.0).contains(&spread_deg)) {
        return Err(RelightError::BadLight);
    }
    let set = DirectionSet::fibonacci(RENDER_DIRECTIONS);
    // The learnt ball is fitted at the captures' median power; the model ball at its exposure.
    let power = if cal.route() == TypedRoute::Learnt { 1.0 } else { cal.exposure() };
    let radiance = set.disc_light(crate::base::Vec3::from(direction), spread_deg.to_radians(), [1.0; 3], power);
    let (reached, kept) = cal.ball.reached(&set, &radiance);
    Ok((set, reached, kept))
}

/// The route a source's probe takes ([`crate::pipeline::typed_route`]): a typed light the
/// session's, except that a light cut where no captured light reached takes the model ball
/// (interpolating the captured probes there would extrapolate them); a map the learnt ball
/// when typed lights take it, else the model ball; `None` for photos and pictures.
pub fn source_route(trained: &Trained, source: &ProbeSource) -> Option<TypedRoute> {
    let cal = trained.calibration.as_ref()?;
    match source {
        ProbeSource::Light { .. } => Some(match cal.route() {
            TypedRoute::Captured if light_cut(trained, source) > 1e-3 => TypedRoute::Model,
            route => route,
        }),
        ProbeSource::Envmap { .. } | ProbeSource::BuiltinEnvmap { .. } => {
            Some(if cal.route() == TypedRoute::Learnt { TypedRoute::Learnt } else { TypedRoute::Model })
        }
        _ => None,
    }
}

/// The probe of a typed light along its route ([`source_route`]): the learnt or the model
/// ball rendered, or the captured probes interpolated at its direction (its spread ignored).
pub fn typed_light_grid(
    session: &Session,
    trained: &Trained,
    direction: [f64; 3],
    spread_deg: f64,
) -> Result<Vec<f32>, RelightError> {
    let cal = trained.calibration.as_ref().ok_or_else(|| RelightError::NotCalibrated { path: session.dir.clone() })?;
    let (set, radiance, _) = typed_light(cal, direction, spread_deg)?;
    let source = ProbeSource::Light { direction, spread_deg };
    if source_route(trained, &source) == Some(TypedRoute::Captured) {
        let dirs: Vec<crate::base::Vec3> = match &cal.learnt {
            Some(b) if b.lights.len() == cal.ball.lights.len() => b.lights.clone(),
            _ => cal.ball.lights.iter().map(|l| l.direction).collect(),
        };
        let at = crate::base::Vec3::from(direction).normalize();
        if let Some(w) = typed_route::captured_weights(&dirs, at) {
            let grids = (0..session.captures.len()).map(|i| session.probe(i)).collect::<Result<Vec<_>, _>>()?;
            let refs: Vec<&[f32]> = grids.iter().map(Vec::as_slice).collect();
            // Radiance is not negative (PTM's weights may be), and the probe is its mask.
            let mut grid = typed_route::combine(&refs, &w);
            let mask: std::collections::HashSet<usize> = probe::mask_indices().into_iter().collect();
            for (cell, px) in grid.chunks_exact_mut(3).enumerate() {
                let keep = mask.contains(&cell);
                px.iter_mut().for_each(|x| *x = if keep { x.max(0.0) } else { 0.0 });
            }
            return Ok(grid);
        }
    }
    Ok(synthetic_grid(session, cal, &set, &radiance, false))
}

/// The share of a typed light's power left out because no captured light reached the ball
/// from there (`typed_light`); 0 for every other source, and for a session without a
/// calibration.
pub fn light_cut(trained: &Trained, source: &ProbeSource) -> f64 {
    match (source, &trained.calibration) {
        (ProbeSource::Light { direction, spread_deg }, Some(cal)) => {
            typed_light(cal, *direction, *spread_deg).map_or(0.0, |(_, _, kept)| 1.0 - kept)
        }
        _ => 0.0,
    }
}
